"""What reduced precision ONNX Runtime offers on this CPU, at the rollout's GEMM shapes.

A chain of ``--layers`` pairs of MatMuls ``[M, K] × [K, N]`` then ``[M, N] × [N, K]`` with a
Tanh between pairs (the shape of one LSTM step's GEMM for a population of M candidates,
paper-size: K = 448 = input + hidden, N = 800 = four gates), run on one thread as

* fp32, fp16 and bf16 graphs (the CPU's AVX512-FP16 / AMX-BF16 units are only of use if ONNX
  Runtime has kernels for them);
* int8: the fp32 graph through ``quantize_dynamic`` (int8 weights per output channel, uint8
  activations quantised per call), as ``slipmpc quantize`` does.

Per precision: median ms per run, GFLOP/s and the ratio to fp32, measured round-robin in the
same run; a precision the runtime cannot run is reported with its error instead.

    python benches/bench_gemm_precision.py [--m 48] [--layers 20] [--repeats 30] [--json F]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

from bench_controller import machine

DTYPES = {"fp32": TensorProto.FLOAT, "fp16": TensorProto.FLOAT16, "bf16": TensorProto.BFLOAT16}


def chain(dtype: int, m: int, k: int, n: int, layers: int, seed: int = 0) -> onnx.ModelProto:
    rng = np.random.default_rng(seed)
    inits = []
    for name, shape in (("w1", (k, n)), ("w2", (n, k))):
        w = numpy_helper.from_array((rng.standard_normal(shape) * 0.02).astype(np.float32), name)
        if dtype != TensorProto.FLOAT:  # cast the float initialiser into the graph's type
            w = helper.make_tensor(name, dtype, shape, numpy_helper.to_array(w).flatten().tolist())
        inits.append(w)
    nodes, x = [], "x"
    for i in range(layers):
        nodes += [
            helper.make_node("MatMul", [x, "w1"], [f"g{i}"]),
            helper.make_node("MatMul", [f"g{i}", "w2"], [f"h{i}"]),
            helper.make_node("Tanh", [f"h{i}"], [f"x{i}"]),
        ]
        x = f"x{i}"
    graph = helper.make_graph(
        nodes,
        "gemm_chain",
        [helper.make_tensor_value_info("x", dtype, [m, k])],
        [helper.make_tensor_value_info(x, dtype, [m, k])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    return model


def session(model: onnx.ModelProto | str) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    data = model if isinstance(model, str) else model.SerializeToString()
    return ort.InferenceSession(data, so, providers=["CPUExecutionProvider"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--m", type=int, default=48, help="rows (candidates)")
    ap.add_argument("--k", type=int, default=448)
    ap.add_argument("--n", type=int, default=800)
    ap.add_argument("--layers", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    from onnxruntime.quantization import QuantType, quantize_dynamic

    sessions: dict[str, ort.InferenceSession] = {}
    results: dict[str, Any] = {
        "machine": machine(),
        "shape": {"m": args.m, "k": args.k, "n": args.n, "matmuls": 2 * args.layers},
    }
    for name, dtype in DTYPES.items():
        try:
            sessions[name] = session(chain(dtype, args.m, args.k, args.n, args.layers))
        except Exception as exc:  # the runtime has no kernel for it: that is the finding
            results[name] = {"unsupported": str(exc).splitlines()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "fp32.onnx", Path(tmp) / "int8.onnx"
        onnx.save(chain(TensorProto.FLOAT, args.m, args.k, args.n, args.layers), str(src))
        quantize_dynamic(str(src), str(dst), weight_type=QuantType.QInt8, per_channel=True)
        sessions["int8"] = session(str(dst))
    x = np.random.default_rng(1).standard_normal((args.m, args.k)).astype(np.float32)
    feeds = {
        name: {"x": x.astype(np.float16) if name == "fp16" else x}
        for name in sessions
        if name != "bf16"
    }
    if "bf16" in sessions:  # numpy has no bfloat16: feed through ORT's own type
        feeds["bf16"] = {
            "x": ort.OrtValue.ortvalue_from_numpy(
                (x.view(np.uint32) >> 16).astype(np.uint16), "cpu"
            )
        }
    times: dict[str, list[float]] = {name: [] for name in sessions}
    for name, s in sessions.items():  # warm up
        s.run(None, feeds[name])
    for _ in range(args.repeats):  # round-robin: host drift falls on all alike
        for name, s in sessions.items():
            t0 = time.perf_counter()
            s.run(None, feeds[name])
            times[name].append((time.perf_counter() - t0) * 1e3)
    flop = 2 * args.layers * 2 * args.m * args.k * args.n
    base = float(np.median(times["fp32"])) if "fp32" in times else None
    for name, t in times.items():
        ms = float(np.median(t))
        results[name] = {
            "median_ms": ms,
            "gflop_per_s": flop / ms / 1e6,
            "speedup_vs_fp32": base / ms if base else None,
        }
    print(json.dumps(results, indent=1))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
