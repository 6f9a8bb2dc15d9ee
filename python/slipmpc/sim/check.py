"""Validation of the simulated world: ``slipmpc sim-check --out DIR``.

Writes ``sim_check.json`` and four figures into ``DIR``:

* **incipient slip** (``incipient_slip.png``): a held box under a growing torque about the grip
  axis at several loading rates: rotation, the skin's elastic turn, the share of taxels sliding
  and the shear field when the first taxels slide and at 6°; the lead time from the first
  sliding taxels to 6°;
* **lead times in the built-in motions** (``lead_times.png``): every catalogue object on every
  built-in motion × profile at both pose sets, observed every 10 ms: for each trial that turns
  past 6°, the time from the first sliding taxels to 6°;
* **tracking** (``tracking.png``): every built-in motion × profile at the default and the novel
  poses: the largest distance between the hand and the path its commands integrate to, and the
  largest joint speed as a share of the Panda's limit;
* **gripper step response** (``gripper_step.png``): the pneumatic gripper's force after a step in
  its command;
* **speed**: physics steps per second with an object grasped, and control steps per second of
  :meth:`SlipEnv.step` (one core).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from slipmpc.contract import MAX_JOINT_SPEED, SLIP_THRESHOLD_DEG
from slipmpc.result_files import save_figure, write_json
from slipmpc.sim.env import EnvConfig, EnvError, SlipEnv, check_clearance
from slipmpc.sim.gripper import GripperParams, LaggedForceGripper
from slipmpc.sim.objects import ALL_OBJECTS, ObjectSpec, check_holdable, get_object
from slipmpc.sim.tactile import split_frame
from slipmpc.sim.trajectories import MOTIONS, POSE_SETS, PROFILES

LOAD_RATES: tuple[float, ...] = (0.05, 0.1, 0.2, 0.4)
"""N m/s, torque ramps of the incipient-slip test."""
HELD_OBJECT = "Domino"
"""The box of the incipient-slip test (0.5 kg, 12 × 5 × 18 cm)."""
FINE_PERIOD = 0.01
"""s, the observation period of the lead-time runs (the motions are the same as at 20 Hz)."""


def _first(times: NDArray[np.floating[Any]], cond: NDArray[np.bool_]) -> float | None:
    return float(times[np.argmax(cond)]) if cond.any() else None


def incipient_slip(rate: float, obj: str = HELD_OBJECT, seconds: float = 3.0) -> dict[str, Any]:
    """A held box under a torque about the grip axis growing at ``rate`` (N m/s).

    Returns per 2 ms step the time, rotation, elastic turn and number of sliding taxels, the
    lead time (s) from the first sliding taxel to 6° and from 8 sliding taxels to 6°, and the
    shear fields (both pads, [2, 16, 2] N) when the first taxel slides and at 6°.
    """
    cfg = EnvConfig(control_period=0.002)
    env = SlipEnv(cfg)
    env.reset(obj, reference=np.zeros((int(seconds / 0.002), 6)), check_reference=False)
    m, d = env.model, env.data
    assert m is not None
    assert d is not None
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
    rows: list[tuple[float, float, float, int]] = []
    fields: dict[str, list[list[list[float]]]] = {}
    t = 0.0
    for _ in range(int(seconds / 0.002)):
        axis = d.site_xmat[env._site].reshape(3, 3)[:, 1]  # the grip axis, world frame
        d.xfrc_applied[body, 3:] = rate * t * axis
        obs = env.step(np.zeros(6))
        t = obs.time
        sliding = env.sliding_taxels()
        rows.append(
            (t, obs.rotation_deg, env.elastic_turn_deg() - env._elastic0, int(sliding.sum()))
        )
        shear, _ = split_frame(obs.tactile)
        if "first_sliding" not in fields and sliding.any():
            fields["first_sliding"] = shear.tolist()
        if abs(obs.rotation_deg) > SLIP_THRESHOLD_DEG:
            fields.setdefault("at_6deg", shear.tolist())
        if abs(obs.rotation_deg) > 15.0 or obs.done:
            break
    a = np.array(rows, dtype=np.float64)
    time_s, rot, sliding_n = a[:, 0], np.abs(a[:, 1]), a[:, 3]
    t6 = _first(time_s, rot > SLIP_THRESHOLD_DEG)
    t1 = _first(time_s, sliding_n >= 1)
    t8 = _first(time_s, sliding_n >= 8)
    return {
        "rate_nm_per_s": rate,
        "object": obj,
        "first_sliding_s": t1,
        "eight_sliding_s": t8,
        "six_deg_s": t6,
        "lead_first_s": None if t1 is None or t6 is None else t6 - t1,
        "lead_eight_s": None if t8 is None or t6 is None else t6 - t8,
        "elastic_turn_at_first_sliding_deg": None
        if t1 is None
        else float(a[np.argmax(sliding_n >= 1), 2]),
        "series": {
            "time_s": time_s.tolist(),
            "rotation_deg": a[:, 1].tolist(),
            "elastic_deg": a[:, 2].tolist(),
            "sliding_taxels": sliding_n.astype(int).tolist(),
        },
        "shear_fields_n": fields,
    }


def motion_lead_times(objects: Sequence[ObjectSpec], progress: bool = True) -> dict[str, Any]:
    """Lead time from the first sliding taxels to 6° in every built-in trial that turns past 6°
    (10 ms observations), and the share of trials that do."""
    env = SlipEnv(EnvConfig(control_period=FINE_PERIOD))  # run() checks its poses with this
    rows: list[dict[str, Any]] = []
    conds = [
        (o, mo, p, pose) for pose in POSE_SETS for o in objects for mo in MOTIONS for p in PROFILES
    ]
    for o, mo, p, pose in tqdm(conds, desc="lead times", disable=not progress):
        start, goal = POSE_SETS[pose]
        obs = env.reset(o, mo, p, start=start, goal=goal)
        first: float | None = None
        t6: float | None = None
        peak = 0.0
        while not obs.done:
            obs = env.step(env.reference[obs.step])
            if first is None and env.sliding_taxels().any():
                first = obs.time
            peak = max(peak, abs(obs.rotation_deg))
            if t6 is None and abs(obs.rotation_deg) > SLIP_THRESHOLD_DEG:
                t6 = obs.time
        lead = None if t6 is None or first is None else t6 - first
        rows.append(
            {
                "object": o.name,
                "motion": mo,
                "profile": p,
                "poses": pose,
                "max_rotation_deg": peak,
                "dropped": obs.dropped,
                "lead_s": lead,
            }
        )
    leads = [float(r["lead_s"]) for r in rows if r["lead_s"] is not None]
    return {
        "trials": len(rows),
        "past_6deg": sum(r["max_rotation_deg"] > SLIP_THRESHOLD_DEG for r in rows),
        "median_lead_s": float(np.median(leads)) if leads else None,
        "lead_s_percentiles_10_50_90": [float(v) for v in np.percentile(leads, [10, 50, 90])]
        if leads
        else None,
        "rows": rows,
    }


def tracking(obj: str = HELD_OBJECT) -> list[dict[str, Any]]:
    """Every built-in motion × profile at both pose sets: the largest distance (mm) between the
    hand and the path its commands integrate to, and each joint's peak speed / its limit."""
    env = SlipEnv()
    out = []
    limits = np.array(MAX_JOINT_SPEED)
    for pose, (start, goal) in POSE_SETS.items():
        for mo in MOTIONS:
            for p in PROFILES:
                obs = env.reset(obj, mo, p, start=start, goal=goal)
                path = obs.hand_pos.copy()
                prev = np.zeros(6)
                err, peak = [0.0], np.zeros(7)
                dt = env.config.control_period
                while not obs.done:
                    tw = env.reference[obs.step]
                    path = path + 0.5 * (prev[:3] + tw[:3]) * dt  # the ramp's integral
                    prev = tw
                    obs = env.step(tw)
                    err.append(float(np.linalg.norm(obs.hand_pos - path)) * 1e3)
                peak = env._ctrl.peak_joint_speed / limits
                out.append(
                    {
                        "poses": pose,
                        "motion": mo,
                        "profile": p,
                        "max_path_error_mm": max(err),
                        "final_error_mm": err[-1],
                        "peak_joint_speed_share": peak.tolist(),
                        "fault": obs.fault,
                    }
                )
    return out


def gripper_step(
    low: float | None = None, high: float = 20.0, params: GripperParams | None = None
) -> dict[str, Any]:
    """The pneumatic gripper's applied force after its command steps from ``low`` (default:
    its least force) to ``high`` N at t = 0: times to 10 %, 50 % and 90 % of the step."""
    prm = params or GripperParams()
    lo = prm.min_force if low is None else low
    dt = 0.002
    g = LaggedForceGripper(lo, prm, dt)
    g.command(high)
    t = np.arange(1, 501) * dt
    f = np.array([g.update(dt) for _ in t])
    share = (f - lo) / (high - lo)
    return {
        "from_n": lo,
        "to_n": high,
        "dead_time_s": prm.dead_time,
        "time_constant_s": prm.time_constant,
        "max_rate_n_per_s": prm.max_rate,
        "t10_s": _first(t, share >= 0.1),
        "t50_s": _first(t, share >= 0.5),
        "t90_s": _first(t, share >= 0.9),
        "series": {"time_s": t.tolist(), "force_n": f.tolist()},
    }


def speed(repeats: int = 3, steps: int = 2500) -> dict[str, float]:
    """Physics steps/s with an object grasped (the arm servoed, one core), and control steps/s
    of :meth:`SlipEnv.step`; medians of ``repeats``."""
    env = SlipEnv()
    rates, ctrl_rates = [], []
    for _ in range(repeats):
        env.reset(HELD_OBJECT, reference=np.zeros((steps // 25 + 1, 6)), check_reference=False)
        m, d = env.model, env.data
        t0 = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(m, d)
        rates.append(steps / (time.perf_counter() - t0))
        obs = env.reset(HELD_OBJECT, "tm1", "trapezoid")
        t0 = time.perf_counter()
        k = 0
        while not obs.done:
            obs = env.step(env.reference[obs.step])
            k += 1
        ctrl_rates.append(k / (time.perf_counter() - t0))
    r, c = float(np.median(rates)), float(np.median(ctrl_rates))
    return {
        "physics_steps_per_s": r,
        "physics_real_time_factor": r * env.config.timestep,
        "control_steps_per_s": c,
        "control_real_time_factor": c * env.config.control_period,
    }


def _figures(out: Path, result: dict[str, Any]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    # incipient slip
    tests = result["incipient_slip"]
    fig, axes = plt.subplots(2, len(tests), figsize=(3.6 * len(tests), 5.6), sharex="col")
    for j, r in enumerate(tests):
        s = r["series"]
        ax = axes[0, j]
        ax.plot(s["time_s"], s["rotation_deg"], label="rotation")
        ax.plot(s["time_s"], s["elastic_deg"], label="skin's elastic turn")
        ax.axhline(SLIP_THRESHOLD_DEG, color="k", ls="--", lw=0.8)
        for key, ls in (("first_sliding_s", ":"), ("six_deg_s", "-.")):
            if r[key] is not None:
                ax.axvline(r[key], color="grey", ls=ls, lw=0.8)
        lead = r["lead_first_s"]
        ax.set_title(
            f"{r['rate_nm_per_s']:g} N·m/s"
            + ("" if lead is None else f": lead {lead * 1e3:.0f} ms")
        )
        ax.set_ylabel("degrees")
        if j == 0:
            ax.legend(fontsize=7)
        ax2 = axes[1, j]
        ax2.plot(s["time_s"], np.array(s["sliding_taxels"]) / 32.0 * 100.0, color="C3")
        ax2.set_ylabel("taxels sliding (%)")
        ax2.set_xlabel("time (s)")
    fig.suptitle(f"Incipient slip: {tests[0]['object']} held, torque about the grip axis")
    fig.tight_layout()
    p = out / "incipient_slip.png"
    save_figure(fig, p, dpi=110)
    plt.close(fig)
    paths.append(p)
    # shear fields of the slowest ramp
    r = tests[0]
    if "first_sliding" in r["shear_fields_n"]:
        fig, axes = plt.subplots(1, 2, figsize=(7, 3.6))
        from slipmpc.sim.tactile import PadConfig, taxel_grid

        grid = taxel_grid(PadConfig().pitch) * 1e3
        for ax, key in zip(axes, ("first_sliding", "at_6deg"), strict=True):
            f = r["shear_fields_n"].get(key)
            if f is None:
                continue
            sh = np.asarray(f)[0]
            ax.quiver(grid[:, 0], grid[:, 1], sh[:, 0], sh[:, 1], angles="xy")
            ax.set_aspect("equal")
            ax.set_title(f"finger 0 shear, {key.replace('_', ' ')}")
            ax.set_xlabel("sensor x (mm)")
        axes[0].set_ylabel("sensor y (mm)")
        fig.tight_layout()
        p = out / "shear_field.png"
        save_figure(fig, p, dpi=110)
        plt.close(fig)
        paths.append(p)
    # lead times
    leads = [x["lead_s"] * 1e3 for x in result["motion_lead_times"]["rows"] if x["lead_s"]]
    fig, ax = plt.subplots(figsize=(5, 3.2))
    if leads:
        ax.hist(leads, bins=20)
        ax.axvline(float(np.median(leads)), color="k", ls="--", label="median")
        ax.legend()
    ax.set_xlabel("lead from the first sliding taxels to 6° (ms)")
    ax.set_ylabel("trials")
    ax.set_title("Built-in motions, catalogue objects")
    fig.tight_layout()
    p = out / "lead_times.png"
    save_figure(fig, p, dpi=110)
    plt.close(fig)
    paths.append(p)
    # tracking
    rows = result["tracking"]
    fig, ax = plt.subplots(figsize=(8, 3.4))
    labels = [f"{x['poses'][:3]} {x['motion']} {x['profile'][:4]}" for x in rows]
    ax.bar(range(len(rows)), [x["max_path_error_mm"] for x in rows])
    ax.axhline(5.0, color="k", ls="--", lw=0.8, label="5 mm")
    ax.set_xticks(range(len(rows)), labels, rotation=70, fontsize=7)
    ax.set_ylabel("largest path error (mm)")
    ax.legend()
    fig.tight_layout()
    p = out / "tracking.png"
    save_figure(fig, p, dpi=110)
    plt.close(fig)
    paths.append(p)
    # gripper
    g = result["gripper_step"]
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(np.array(g["series"]["time_s"]) * 1e3, g["series"]["force_n"])
    ax.set_xlabel("time after the command step (ms)")
    ax.set_ylabel("grip force per finger (N)")
    ax.set_title(
        f"MHZ2-16D + regulator: {g['from_n']:g} → {g['to_n']:g} N, "
        f"50 % at {g['t50_s'] * 1e3:.0f} ms, 90 % at {g['t90_s'] * 1e3:.0f} ms",
        fontsize=8,
    )
    fig.tight_layout()
    p = out / "gripper_step.png"
    save_figure(fig, p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths


def run(
    out: Path,
    objects: Sequence[str | ObjectSpec] = tuple(ALL_OBJECTS),
    progress: bool = True,
) -> dict[str, Any]:
    """Every check; writes ``sim_check.json`` and the figures into ``out``. ``objects``:
    catalogue names or specs (user objects) of the lead-time runs."""
    specs = [o if isinstance(o, ObjectSpec) else get_object(o) for o in objects]  # fail now
    check_holdable(specs)  # an object no grasp holds would drop, and count as never slipping
    lead_config = EnvConfig(control_period=FINE_PERIOD)
    for spec in specs:  # now, not after the checks that come before the lead times
        for pose, (start, goal) in POSE_SETS.items():
            try:
                check_clearance(spec, start, goal, lead_config)
            except EnvError as exc:
                raise EnvError(
                    f"{spec.name} does not fit the lead times' {pose} poses: {exc}"
                ) from None
    out.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {
        "mujoco_version": mujoco.__version__,
        "pad": {
            k: getattr(EnvConfig().tactile.pad, k)
            for k in (
                "kind",
                "pitch",
                "shear_stiffness",
                "loss_factor",
                "sway_frequency",
                "taxel_mass",
            )
        },
    }
    result["incipient_slip"] = [
        incipient_slip(r) for r in tqdm(LOAD_RATES, desc="incipient slip", disable=not progress)
    ]
    result["tracking"] = tracking()
    result["gripper_step"] = gripper_step()
    result["speed"] = speed()
    result["motion_lead_times"] = motion_lead_times(specs, progress)
    track = result["tracking"]
    result["summary"] = {
        "incipient_lead_first_s": {
            f"{r['rate_nm_per_s']:g}": r["lead_first_s"] for r in result["incipient_slip"]
        },
        "motion_median_lead_s": result["motion_lead_times"]["median_lead_s"],
        "motion_trials_past_6deg": result["motion_lead_times"]["past_6deg"],
        "tracking_max_error_mm": max(x["max_path_error_mm"] for x in track),
        "tracking_faults": sum(bool(x["fault"]) for x in track),
        "peak_joint_speed_share": max(max(x["peak_joint_speed_share"]) for x in track),
        "gripper_t50_t90_s": [result["gripper_step"]["t50_s"], result["gripper_step"]["t90_s"]],
        "physics_steps_per_s": result["speed"]["physics_steps_per_s"],
        "control_steps_per_s": result["speed"]["control_steps_per_s"],
    }
    write_json(out / "sim_check.json", result)
    result["figures"] = [str(p) for p in _figures(out, result)]
    return result


__all__ = [
    "gripper_step",
    "incipient_slip",
    "motion_lead_times",
    "run",
    "speed",
    "tracking",
]
