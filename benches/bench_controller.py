"""Rust `ProactiveController.step` against two Python peers, same models, inputs and run.

Peers:

* **trust-constr**: the public code's optimiser re-implemented — scipy ``trust-constr``
  (``maxiter`` 20 and scipy's default tolerances, which end most runs earlier: the iterations
  run are reported) on ``mean(ζ²) + 20·mean(round(p_slip))`` over the 18 basis weights, one
  batch-1 onnxruntime call of the fused ``actp_slip`` graph per evaluation, no acceleration
  constraint (the public code had none). It runs on the first ``--peer-steps`` cases only;
  ``on_trust_constr_cases`` gives every method's figures on those cases;
* **numpy CEM**: a batched cross-entropy method in numpy with the Rust optimiser's
  evaluation budget (same populations and iterations), every iteration's candidates in one
  onnxruntime call — once with the split graphs (context encoded once per step, as the Rust
  controller does) and once with the fused contract graph ``actp_slip`` (context re-encoded
  for every candidate, as a straightforward implementation would).

Per method: latency percentiles (ms), the objective ‖ζ‖² of the returned plan, and how often
the returned plan satisfies the constraints (predicted slip-free by the same model at the
controller's threshold *and* inside the acceleration bounds; the slip constraint alone is
reported too). ``objective_paired`` compares the
Rust step with each peer on the same cases: the objective where both plans satisfy the
constraints, the mean predicted slip where neither does (there the feasibility-first ranking
prefers less slip to a smaller bend, so an all-steps mean objective mixes the two). The methods
take the cases in turn, case by case, so that drift in the host's speed falls on all of them
alike. Results are printed and written as JSON. With ``--precision int8`` the Rust step and
the split-graph CEM roll candidates out with the int8 graph; satisfaction is still judged by
the float model.

    python benches/bench_controller.py [--models DIR] [--data test.h5] [--steps 200]
        [--variant small] [--precision int8] [--samples 48 --elites 6] [--json F] [--plot F]
        [--threshold 0.22 --judge-threshold 0.23]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
from scipy.optimize import minimize

import slipmpc
from slipmpc import model_files as mf
from slipmpc.result_files import to_json, write_json

STATE = ("lstm1_h", "lstm1_c", "lstm2_h", "lstm2_c", "last_tactile", "robot_state")


def session(path: Path) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def cases(data: Path | None, steps: int, seed: int) -> list[tuple[np.ndarray, ...]]:
    """``steps`` (tactile [10,48], robot [10,6], reference [10,6], observed [6]) tuples."""
    rng = np.random.default_rng(seed)
    out = []
    if data is not None:
        from slipmpc.data import load

        trials = [t for t in load(data) if len(t.twist) >= 30]
        while len(out) < steps:
            t = trials[rng.integers(len(trials))]
            # Prefer moments shortly before and during slip: that is where the optimiser works.
            slip_at = np.flatnonzero(t.slip)
            i = int(slip_at[0]) - int(rng.integers(0, 8)) if slip_at.size else 0
            i = (
                int(np.clip(i, 10, len(t.twist) - 11))
                if slip_at.size
                else int(rng.integers(10, len(t.twist) - 10))
            )
            tactile = t.tactile[i - 9 : i + 1, 0].astype(np.float32)
            robot = t.twist[i - 9 : i + 1].astype(np.float32)
            reference = t.command[i : i + 10].astype(np.float32)
            out.append((tactile, robot, reference, robot[-1].copy()))
        return out
    for _ in range(steps):
        tactile = rng.normal(scale=0.3, size=(10, 48)).astype(np.float32)
        robot = np.tile([0.2, 0.1, 0.0, 0.0, 0.0, 0.0], (10, 1)).astype(np.float32)
        reference = np.tile([0.35, 0.15, 0.0, 0.0, 0.0, 0.2], (10, 1)).astype(np.float32)
        out.append((tactile, robot, reference, robot[-1].copy()))
    return out


class Peers:
    """The two Python optimisers over the same models."""

    def __init__(
        self,
        models: Path,
        config: dict[str, Any],
        variant: str = mf.DEFAULT_VARIANT,
        precision: str = "fp32",
    ) -> None:
        self.fused = session(models / mf.file_name(mf.FUSED_KIND, variant))
        self.encode = session(models / mf.file_name("actp_encode", variant))
        # The candidates go through the rollout graph the Rust controller uses; so does the
        # fast-path check with int8 (encode + rollout at batch 1), as in the Rust controller.
        rollout = mf.INT8_KIND if precision == "int8" else mf.SPLIT_KINDS[1]
        self.rollout = session(models / mf.file_name(rollout, variant))
        self.int8 = precision == "int8"
        self.basis = slipmpc.GaussianBasis(config["n_basis"], config["horizon"], config["width"])
        self.phi = self.basis.matrix
        self.cfg = config
        self.lower = np.asarray(config["lower"], np.float32)
        self.upper = np.asarray(config["upper"], np.float32)
        self.rng = np.random.default_rng(config["seed"])
        self.iterations: list[int] = []  # trust-constr's, per run

    def objective(self, w: np.ndarray) -> float:
        """‖ζ‖², each coordinate squared and summed."""
        return float(np.sum((w.reshape(-1, 6).T @ self.phi) ** 2))

    def encoded(self, tactile, robot) -> dict[str, np.ndarray]:
        """The context encoded once (batch 1), as the rollout graph's state inputs."""
        state = self.encode.run(
            list(STATE), {"tactile_context": tactile[None], "robot_context": robot[None]}
        )
        return dict(zip(STATE, state, strict=True))

    def slip_fused(self, tactile, robot, plan: np.ndarray) -> np.ndarray:
        return self.fused.run(
            ["slip_prob"],
            {
                "tactile_context": tactile[None],
                "robot_context": robot[None],
                "actions": plan[None].astype(np.float32),
            },
        )[0][0]

    def trust_constr(
        self, tactile, robot, reference, observed
    ) -> tuple[np.ndarray, int, float, None]:
        evaluations = 0

        def f(w: np.ndarray) -> float:
            nonlocal evaluations
            evaluations += 1
            plan = slipmpc.modulate(reference, w.reshape(3, 6), self.basis)
            p = self.slip_fused(tactile, robot, plan)
            zeta = w.reshape(3, 6).T @ self.phi
            return float(np.mean(zeta**2) + 20.0 * np.mean(np.round(p)))

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # From w = 0 the objective's gradient is exactly zero (round() is flat and ζ² has
            # its minimum there), so trust-constr would stop at once; start from a small
            # seeded perturbation instead. maxiter 20 (the public code's 20 iterations) with
            # scipy's default tolerances, which end most runs before the 20th iteration (the
            # issue's ≈220 evaluations per step saw the same): the iterations run are recorded
            # (trust_constr_iterations).
            w0 = self.rng.normal(scale=0.01, size=18)
            res = minimize(f, w0, method="trust-constr", options={"maxiter": 20})
        self.iterations.append(int(res.nit))
        w = res.x.reshape(3, 6)
        # No feasibility notion of its own (a penalty): None.
        return slipmpc.modulate(reference, w, self.basis), evaluations, self.objective(w), None

    def cem(
        self, tactile, robot, reference, observed, split: bool = True
    ) -> tuple[np.ndarray, int, float, bool]:
        cfg = self.cfg
        feeds = self.encoded(tactile, robot)

        def slip(plans: np.ndarray) -> np.ndarray:
            if split:
                return self.rollout.run(["slip_prob"], feeds | {"actions": plans})[0]
            n = len(plans)
            return self.fused.run(
                ["slip_prob"],
                {
                    "tactile_context": np.repeat(tactile[None], n, 0),
                    "robot_context": np.repeat(robot[None], n, 0),
                    "actions": plans,
                },
            )[0]

        mean = np.zeros((3, 6))
        std = np.tile(np.asarray(cfg["initial_std"]), (3, 1))
        best, best_w, best_key, evaluations = reference, np.zeros((3, 6)), (2, np.inf), 0
        for it in range(cfg["iterations"]):
            n = max(cfg["elites"], round(cfg["samples"] / cfg["shrink"] ** it))
            w = mean + std * self.rng.standard_normal((n, 3, 6))
            w[0] = mean
            plans = slipmpc.modulate(reference, w.astype(np.float32), self.basis)
            plans = slipmpc.project_acceleration(plans, observed, self.lower, self.upper)
            p = slip(plans)
            evaluations += n
            feasible = np.all(p < cfg["threshold"], axis=1)
            cost = np.sum(np.einsum("nkj,kt->ntj", w, self.phi) ** 2, axis=(1, 2))
            key = np.where(feasible, cost, 1e6 + p.mean(axis=1))
            order = np.argsort(key)
            if (0 if feasible[order[0]] else 1, key[order[0]]) < best_key:
                best_key = (0 if feasible[order[0]] else 1, key[order[0]])
                best, best_w = plans[order[0]], w[order[0]]
            elites = w[order[: cfg["elites"]]]
            mean = 0.1 * mean + 0.9 * elites.mean(axis=0)
            std = np.maximum(
                0.1 * std + 0.9 * elites.std(axis=0), 0.05 * np.asarray(cfg["initial_std"])
            )
        return best, evaluations, self.objective(best_w), best_key[0] == 0

    def fast_path(self, tactile, robot, reference, observed) -> np.ndarray | None:
        """The reference (projected) when it is predicted slip-free, as the paper executes."""
        plan = slipmpc.project_acceleration(reference, observed, self.lower, self.upper)
        if self.int8:
            feeds = self.encoded(tactile, robot) | {"actions": plan[None]}
            p = self.rollout.run(["slip_prob"], feeds)[0][0]
        else:
            p = self.slip_fused(tactile, robot, plan)
        return plan if np.all(p < self.cfg["threshold"]) else None


def judge(
    peers: Peers, threshold: float, tactile, robot, plan, observed
) -> tuple[bool, bool, float]:
    """Whether ``plan`` satisfies the constraints (slip and bounds), whether it satisfies the
    slip constraint alone, and its mean predicted slip (float model)."""
    p = peers.slip_fused(tactile, robot, plan)
    steps = np.diff(np.vstack([observed, plan]), axis=0)
    in_bounds = np.all(steps >= peers.lower - 1e-5) and np.all(steps <= peers.upper + 1e-5)
    slip_free = bool(np.all(p < threshold))
    return slip_free and bool(in_bounds), slip_free, float(p.mean())


def summary(
    times: list[float],
    objectives: list[float],
    ok: list[bool],
    evals: list[int],
    slip: list[float],
    own: list[bool | None],
    slip_ok: list[bool],
) -> dict:
    t = np.asarray(times)
    known = [(f, k) for f, k in zip(own, ok, strict=True) if f is not None]
    return {
        # How many steps the percentiles come from: a p99 of a dozen is their maximum.
        "n": len(times),
        "p50_ms": float(np.percentile(t, 50)),
        "p90_ms": float(np.percentile(t, 90)),
        "p99_ms": float(np.percentile(t, 99)),
        # Over all steps: where no plan satisfies the constraints, a method that bends more
        # to predict less slip scores a larger objective; see objective_paired.
        "mean_objective": float(np.mean(objectives)),
        "constraints_satisfied": float(np.mean(ok)),
        # The slip constraint alone (trust-constr's plans are not projected onto the bounds).
        "slip_constraint_satisfied": float(np.mean(slip_ok)),
        "mean_evaluations": float(np.mean(evals)),
        "mean_predicted_slip": float(np.mean(slip)),
        # Slip-free by the model the method searched with (the int8 graph with --precision
        # int8), and of those, how many the float model that judges does not call slip-free.
        "feasible_by_search_model": sum(f for f, _ in known) if known else None,
        "of_which_rejected_by_judge": sum(f and not k for f, k in known) if known else None,
    }


def paired(rows: dict[str, tuple[list, ...]], peer: str) -> dict[str, Any]:
    """The Rust step against ``peer`` on the same cases that optimised (the fast path returns
    the same plan for all): mean objective where both plans satisfy the constraints, mean
    predicted slip where neither does."""
    r, q = rows["rust_step"], rows[peer]
    cases = [i for i in range(len(q[0])) if r[3][i] > 1 or q[3][i] > 1]
    both = [i for i in cases if r[2][i] and q[2][i]]
    neither = [i for i in cases if not r[2][i] and not q[2][i]]

    def mean(xs: list[float], idx: list[int]) -> float | None:
        return float(np.mean([xs[i] for i in idx])) if idx else None

    return {
        "steps_optimised": len(cases),
        "steps_both_satisfied": len(both),
        "objective_rust_step": mean(r[1], both),
        f"objective_{peer}": mean(q[1], both),
        "steps_neither_satisfied": len(neither),
        "predicted_slip_rust_step": mean(r[4], neither),
        f"predicted_slip_{peer}": mean(q[4], neither),
    }


def machine() -> dict[str, Any]:
    """What the figures were measured on: they move with the CPU's vector units."""
    model, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
                break
    except OSError:
        pass
    vector = [f for f in ("avx2", "fma", "avx512f", "avx512_vnni", "amx_int8") if f in flags]
    return {
        "cpu": model,
        "vector_flags": vector,
        "cores": os.cpu_count(),
        "onnxruntime": ort.__version__,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", type=Path, default=None, help="models dir (default: shipped)")
    ap.add_argument("--variant", choices=mf.VARIANTS, default=mf.DEFAULT_VARIANT)
    ap.add_argument(
        "--precision",
        choices=("fp32", "int8"),
        default="fp32",
        help="rollout graph of the Rust step and the split-graph CEM peer",
    )
    ap.add_argument("--data", type=Path, default=None, help="HDF5 data set for real contexts")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--peer-steps", type=int, default=20, help="steps for the slow trust-constr")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="slip threshold (default: the controller's); set it low to force the full search",
    )
    ap.add_argument(
        "--judge-threshold",
        type=float,
        default=None,
        help="threshold the float model judges plans at (default: the search's)",
    )
    ap.add_argument("--samples", type=int, default=None, help="optimiser samples (default 64)")
    ap.add_argument("--elites", type=int, default=None, help="optimiser elites (default 8)")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--plot", type=Path, default=None, help="write a latency/satisfaction PNG")
    args = ap.parse_args()
    models = mf.models_dir_or_default(args.models)
    given = {"threshold": args.threshold, "samples": args.samples, "elites": args.elites}
    overrides = {k: v for k, v in given.items() if v is not None}
    # The single classifier, whose graphs the peers call (the ensemble, the controller's
    # default where shipped, has no peer here), and plans bounded as the peers bound them:
    # no gentle caps, no cap at the reference's speed.
    ctl = slipmpc.ProactiveController.from_pretrained(
        models,
        variant=args.variant,
        precision=args.precision,
        ensemble=False,
        gentle_bends=False,
        hasten=True,
        **overrides,
    )
    cfg = ctl.config.to_dict()

    # Every method and the judge get their own sessions (the Rust controller's graphs): a
    # session shared with the judge would find its weights in cache after judging the
    # previous method's plan, which made the peers' fast path look 1.5x faster.
    def own_peers() -> Peers:
        return Peers(models, cfg, args.variant, args.precision)

    judge_peers, cem_peers, fused_peers, tc_peers = (own_peers() for _ in range(4))
    judge_threshold = cfg["threshold"] if args.judge_threshold is None else args.judge_threshold
    data = cases(args.data, args.steps, args.seed)
    results: dict[str, Any] = {
        "machine": machine(),
        "models": str(models),
        "variant": args.variant,
        "precision": args.precision,
        "config": cfg,
        "judge_threshold": judge_threshold,
        "steps": args.steps,
    }

    # Per method, per case: time (ms), objective, satisfied, evaluations, mean predicted slip,
    # and whether the plan was slip-free by the model the method searched with (None: no
    # such notion).
    rows: dict[str, tuple[list, list, list, list, list, list, list]] = {}

    def record(name: str, fn, case) -> None:
        tactile, robot, reference, observed = case
        t0 = time.perf_counter()
        plan, n, objective, own = fn(tactile, robot, reference, observed)
        elapsed = (time.perf_counter() - t0) * 1e3
        t, o, s, e, p, f, sl = rows.setdefault(name, ([], [], [], [], [], [], []))
        ok, slip_ok, slip = judge(judge_peers, judge_threshold, tactile, robot, plan, observed)
        t.append(elapsed)
        o.append(objective)
        s.append(ok)
        e.append(n)
        p.append(slip)
        f.append(own)
        sl.append(slip_ok)

    outside: dict[bool, list[float]] = {True: [], False: []}  # by r.optimised

    def rust(tactile, robot, reference, observed):
        r = ctl.step(tactile, robot, reference, observed)
        outside[r.optimised].append((r.elapsed_ms - r.inference_ms) / r.elapsed_ms)
        return r.plan, r.evaluations, r.rov, r.feasible

    def with_fast_path(peers: Peers, optimiser):
        def run(tactile, robot, reference, observed):
            plan = peers.fast_path(tactile, robot, reference, observed)
            if plan is not None:
                return plan, 1, 0.0, True
            plan, n, objective, feasible = optimiser(tactile, robot, reference, observed)
            return plan, n + 1, objective, feasible

        return run

    methods = [
        ("rust_step", rust, len(data)),
        ("numpy_cem", with_fast_path(cem_peers, cem_peers.cem), len(data)),
        (
            "numpy_cem_fused_graph",
            with_fast_path(fused_peers, lambda *a: fused_peers.cem(*a, split=False)),
            len(data),
        ),
        ("trust_constr", with_fast_path(tc_peers, tc_peers.trust_constr), args.peer_steps),
    ]
    # Case by case, every method in turn: the host's speed drifts by tens of per cent within
    # minutes, and interleaving puts the same drift on every method. The order rotates from
    # case to case: a step that follows another method's batched rollouts finds its weights
    # evicted from cache (paper-size fast path 2.3 -> 3.3 ms), so no method always goes first.
    for i, case in enumerate(data):
        k = i % len(methods)
        for name, fn, count in methods[k:] + methods[:k]:
            if i < count:
                record(name, fn, case)
    for name, row in rows.items():
        results[name] = summary(*row)
        # The steps that optimised and those that took the fast path (one evaluation).
        for key, steps in (
            ("optimised_steps", [i for i, n in enumerate(row[3]) if n > 1]),
            ("fast_path_steps", [i for i, n in enumerate(row[3]) if n == 1]),
        ):
            if steps:
                results[name][key] = summary(*([x[i] for i in steps] for x in row))
    results["objective_paired"] = {peer: paired(rows, peer) for peer in rows if peer != "rust_step"}
    # Per kind of step: on the fast path nearly all of the step is the one inference call, so
    # pooled over all steps the median mostly says that.
    pooled = outside[True] + outside[False]
    results["rust_share_outside_inference_median"] = float(np.median(pooled))
    for optimised, key in ((True, "optimised_steps"), (False, "fast_path_steps")):
        if outside[optimised]:
            share = float(np.median(outside[optimised]))
            results[f"rust_share_outside_inference_median_{key}"] = share
    results["trust_constr_iterations"] = {
        "median": float(np.median(tc_peers.iterations)) if tc_peers.iterations else None,
        "min": min(tc_peers.iterations, default=None),
        "max": max(tc_peers.iterations, default=None),
        "maxiter": 20,
    }
    # trust-constr runs on the first --peer-steps cases only: every method on those cases,
    # for a like-for-like comparison with it.
    same = range(args.peer_steps)
    results["on_trust_constr_cases"] = {
        name: {
            "constraints_satisfied": float(np.mean([row[2][i] for i in same if i < len(row[2])])),
            "slip_constraint_satisfied": float(
                np.mean([row[6][i] for i in same if i < len(row[6])])
            ),
            "optimised_p50_ms": (
                float(np.median(opt))
                if (opt := [row[0][i] for i in same if i < len(row[0]) and row[3][i] > 1])
                else None
            ),
        }
        for name, row in rows.items()
    }
    results["optimised_share"] = float(np.mean([n > 1 for n in rows["rust_step"][3]]))
    # Ratios of the optimised steps' p50 (over all steps the p50 falls among fast-path steps
    # or optimised ones depending on the share that optimised, and says little).
    rust_full = results["rust_step"].get("optimised_steps")
    for peer in rows:
        peer_full = results[peer].get("optimised_steps")
        if peer != "rust_step" and rust_full and peer_full:
            results[f"speedup_optimised_p50_vs_{peer}"] = peer_full["p50_ms"] / rust_full["p50_ms"]
    for name, (t, o, s, e, p, f, sl) in rows.items():
        results[name]["cases"] = {
            "ms": t,
            "evaluations": e,
            "satisfied": s,
            "slip_constraint_satisfied": sl,
            "objective": o,
            "predicted_slip": p,
            "feasible_by_search_model": f,
        }
    summary_only = {
        k: ({kk: vv for kk, vv in v.items() if kk != "cases"} if isinstance(v, dict) else v)
        for k, v in results.items()
    }
    print(to_json(summary_only))
    if args.json:
        write_json(args.json, results)
    if args.plot:
        plot(results, args.plot)
    return 0


def plot(results: dict[str, Any], path: Path) -> None:
    """Latency CDF of the optimised steps per method, and how often each satisfied the
    constraints; the targets and the 50 ms control period drawn in."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = {
        "rust_step": "Rust step",
        "numpy_cem": "numpy CEM, same graphs",
        "numpy_cem_fused_graph": "numpy CEM, fused fp32 graph",
        "trust_constr": "trust-constr (public code)",
    }
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4), width_ratios=(2.2, 1))
    for name, label in labels.items():
        c = results[name]["cases"]
        ms = np.sort([t for t, n in zip(c["ms"], c["evaluations"], strict=True) if n > 1])
        if ms.size:
            ax.step(ms, np.arange(1, ms.size + 1) / ms.size, where="post", label=label)
    for x, text in ((10, "p50 target"), (20, "p99 target"), (50, "control period")):
        ax.axvline(x, color="grey", lw=0.8, ls="--")
        ax.text(x, 0.5, f" {text}", rotation=90, va="center", fontsize=8, color="grey")
    ax.set(xscale="log", xlabel="optimised step (ms, one thread)", ylabel="fraction of steps")
    ax.set_ylim(0, 1.02)
    ticks = [t for t in (2, 5, 10, 20, 50, 100, 200, 500, 1000) if t <= ax.get_xlim()[1]]
    ax.set_xticks(ticks, [str(t) for t in ticks])
    ax.legend(loc="lower right", fontsize=8)
    # Satisfaction on all cases and on the cases trust-constr ran (the first --peer-steps),
    # so that it is compared on the same cases as the others.
    names = list(labels)
    y = np.arange(len(names))
    same = results["on_trust_constr_cases"]
    everything = [
        100 * results[n]["constraints_satisfied"] if n != "trust_constr" else np.nan for n in names
    ]
    colours = [f"C{i}" for i in range(len(names))]
    bx.barh(y - 0.2, everything, 0.4, color=colours, label=f"all {results['steps']} cases")
    bx.barh(
        y + 0.2,
        [100 * same[n]["constraints_satisfied"] for n in names],
        0.4,
        color=colours,
        alpha=0.45,
        hatch="//",
        label=f"trust-constr's {results['trust_constr']['n']}",
    )
    bx.set_yticks(y, [labels[n] for n in names])
    bx.invert_yaxis()
    bx.legend(loc="lower right", fontsize=7)
    bx.set(xlabel="plans slip-free and inside the bounds (%)", xlim=(0, 100))
    bx.tick_params(axis="y", labelsize=8)
    cfg = results["config"]
    fig.suptitle(
        f"{results['variant']} models, {results['precision']}, {cfg['samples']} samples × "
        f"{cfg['iterations']} iterations; {results['machine']['cpu']}",
        fontsize=10,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
