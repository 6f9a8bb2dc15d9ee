"""Loading the exported ONNX models with onnxruntime (no torch needed).

The I/O contract (docs/DESIGN.md §4), batch ``B`` (and ``T``) dynamic, float32 throughout:

==========================  ================================================  ==================
file                        inputs                                            outputs
==========================  ================================================  ==================
``actp.onnx``               ``tactile_context`` [B,10,48],                    ``tactile_pred``
                            ``robot_context`` [B,10,6], ``actions`` [B,10,6]  [B,10,48]
``slip_classifier.onnx``    ``tactile`` [B,T,48]                              ``slip_prob`` [B,T]
``actp_slip.onnx`` (extra)  as ``actp.onnx``                                  ``tactile_pred``,
                                                                              ``slip_prob`` [B,10]
``actp_encode.onnx``        ``tactile_context``, ``robot_context``            the six state
                                                                              tensors below
``actp_rollout.onnx``       the six state tensors (batch 1 or N),             ``tactile_pred``
                            ``actions`` [N,10,6]                              [N,10,48]
``actp_rollout_slip.onnx``  as ``actp_rollout.onnx``                          ``tactile_pred``,
                                                                              ``slip_prob`` [N,10]
==========================  ================================================  ==================

State tensors (opaque, normalised units): ``lstm1_h``, ``lstm1_c``, ``lstm2_h``, ``lstm2_c``
[B, hidden], ``last_tactile`` [B, 48], ``robot_state`` [B, 6].
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from slipmpc import InputError, ShapeError

STATE_NAMES: tuple[str, ...] = (
    "lstm1_h",
    "lstm1_c",
    "lstm2_h",
    "lstm2_c",
    "last_tactile",
    "robot_state",
)

CONTRACT: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "actp": (("tactile_context", "robot_context", "actions"), ("tactile_pred",)),
    "slip_classifier": (("tactile",), ("slip_prob",)),
    "actp_slip": (("tactile_context", "robot_context", "actions"), ("tactile_pred", "slip_prob")),
    "actp_encode": (("tactile_context", "robot_context"), STATE_NAMES),
    "actp_rollout": ((*STATE_NAMES, "actions"), ("tactile_pred",)),
    "actp_rollout_slip": ((*STATE_NAMES, "actions"), ("tactile_pred", "slip_prob")),
}
"""Input and output names of each exported graph kind."""


class ModelFileError(InputError):
    """A model file is missing, unreadable, malformed or does not honour the I/O contract."""


def load_session(path: str | Path, kind: str, threads: int = 1) -> Any:
    """Open an ONNX model with onnxruntime and check its I/O names against :data:`CONTRACT`.

    Args:
        path: the ``.onnx`` file.
        kind: a key of :data:`CONTRACT` (``"actp"``, ``"slip_classifier"``, ...).
        threads: intra-op threads (inter-op is 1, spinning off).

    Raises:
        ModelFileError: the file is missing, is not a valid ONNX model, or its inputs/outputs
            are not the expected ones.
    """
    import onnxruntime as ort

    if kind not in CONTRACT:
        raise InputError(f"unknown model kind {kind!r}; expected one of {sorted(CONTRACT)}")
    p = Path(path)
    if not p.is_file():
        raise ModelFileError(
            f"{kind} model file {str(p)!r} does not exist; expected an ONNX file written by "
            "`slipmpc export` (or slipmpc.models.export_random for untrained models)"
        )
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    try:
        sess = ort.InferenceSession(str(p), opts, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own exception types
        raise ModelFileError(
            f"{kind} model file {str(p)!r} is not a valid ONNX model ({type(e).__name__}: {e})"
        ) from e
    want_in, want_out = CONTRACT[kind]
    got_in = tuple(i.name for i in sess.get_inputs())
    got_out = tuple(o.name for o in sess.get_outputs())
    if got_in != want_in or got_out != want_out:
        raise ModelFileError(
            f"{kind} model file {str(p)!r} has inputs {list(got_in)} and outputs "
            f"{list(got_out)}; expected inputs {list(want_in)} and outputs {list(want_out)}"
        )
    return sess


def run(sess: Any, feeds: Mapping[str, npt.ArrayLike]) -> list[npt.NDArray[np.float32]]:
    """Run a session on float32 feeds, checking ranks and static dims first."""
    arrays: dict[str, np.ndarray] = {}
    for inp in sess.get_inputs():
        if inp.name not in feeds:
            raise InputError(f"missing input {inp.name!r}")
        a = np.ascontiguousarray(feeds[inp.name], dtype=np.float32)
        shape = inp.shape
        ok = a.ndim == len(shape) and all(
            not isinstance(s, int) or s == d for s, d in zip(shape, a.shape, strict=True)
        )
        if not ok:
            want = "[" + ", ".join(str(s) if isinstance(s, int) else "*" for s in shape) + "]"
            raise ShapeError(f"input {inp.name!r} must have shape {want}, got {list(a.shape)}")
        arrays[inp.name] = a
    return list(sess.run(None, arrays))


def metadata(sess: Any) -> dict[str, str]:
    """The ``metadata_props`` the exporter wrote (hidden size, training data hash, ...)."""
    return dict(sess.get_modelmeta().custom_metadata_map)


def run_batched(
    sess: Any, feeds: Mapping[str, npt.NDArray[np.float32]], batch: int = 1024
) -> list[npt.NDArray[np.float32]]:
    """:func:`run` over the leading axis in chunks of ``batch`` rows, concatenated."""
    n = len(next(iter(feeds.values())))
    if n == 0:
        raise InputError("no rows to run")
    outs: list[list[np.ndarray]] = []
    for i in range(0, n, batch):
        outs.append(run(sess, {k: v[i : i + batch] for k, v in feeds.items()}))
    return [np.concatenate([o[j] for o in outs]) for j in range(len(outs[0]))]
