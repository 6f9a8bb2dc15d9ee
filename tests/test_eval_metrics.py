"""Metrics on hand-made series with known answers; history padding; name normalisation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slipmpc.contract import MAX_ANGULAR_SPEED, MAX_LINEAR_SPEED, Observation
from slipmpc.control.interface import History, TrialInfo, reference_window
from slipmpc.eval.metrics import aggregate, drt, mor, reduction, rts, stat, trial_metrics
from slipmpc.eval.runner import TrialSpec, motion_label, normalise_motion, saturate
from slipmpc.sim.objects import ObjectSpec, get_object


def test_rts_counts_steps_strictly_over_six_degrees() -> None:
    rot = [0.0, 5.9, 6.0, 6.01, -7.5, 12.0, -6.0, 3.0]
    assert rts(rot) == 3  # 6.01, -7.5, 12.0; exactly ±6 is not slip
    assert rts([]) == 0
    assert rts(rot, threshold_deg=3.0) == 6


def test_mor_is_max_absolute_rotation() -> None:
    assert mor([1.0, -9.25, 4.0]) == pytest.approx(9.25)
    assert mor([]) == 0.0


def test_drt_sums_euclidean_distances() -> None:
    ref = np.zeros((3, 6))
    exe = np.zeros((3, 6))
    exe[0, :2] = [3.0, 4.0]  # 5
    exe[1, 3] = -2.0  # 2
    exe[2] = 1.0  # sqrt(6)
    assert drt(ref, exe) == pytest.approx(7.0 + math.sqrt(6.0))
    assert drt(ref, ref) == 0.0
    with pytest.raises(ValueError, match=r"\[T, 6\]"):
        drt(np.zeros((3, 6)), np.zeros((2, 6)))


def test_trial_metrics_rov_et_means_and_drop_penalty() -> None:
    rot = np.array([1.0, 7.0, 8.0])
    ref = np.zeros((3, 6))
    exe = np.zeros((3, 6))
    exe[1, 0] = 0.5
    m = trial_metrics(rot, ref, exe, [0.0, 0.3, 0.9], [1.0, 2.0, 6.0], steps=10, dropped=True)
    assert m.rts == 2 + 7  # two slipping steps + seven steps never executed after the drop
    assert m.mor_deg == pytest.approx(8.0)
    assert m.drt == pytest.approx(0.5)
    assert m.rov == pytest.approx(0.4)
    assert m.et_ms == pytest.approx(3.0)
    assert m.dropped
    kept = trial_metrics(rot, ref, exe, [0, 0, 0], [0, 0, 0], steps=10, dropped=False)
    assert kept.rts == 2
    assert set(m.to_dict()) >= {"rts", "mor_deg", "drt", "rov", "et_ms"}
    with pytest.raises(ValueError, match="steps"):
        trial_metrics(rot, ref, exe, [0, 0, 0], [0, 0, 0], steps=2)


def test_aggregate_and_reduction() -> None:
    rows = [
        {"rts": 2, "mor_deg": 4.0, "drt": 1.0, "rov": 0.0, "et_ms": 1.0},
        {"rts": 4, "mor_deg": 8.0, "drt": 3.0, "rov": 1.0, "et_ms": 3.0},
    ]
    s = aggregate(rows)
    assert s["rts"].mean == 3.0
    assert s["rts"].std == 1.0
    assert s["mor_deg"].fmt(1) == "6.0±2.0"
    assert stat([]).fmt() == "-"
    assert reduction(10.0, 2.0) == pytest.approx(0.8)
    assert math.isnan(reduction(0.0, 1.0))


def _obs(k: float) -> Observation:
    return Observation(
        tactile=np.full((2, 48), k),
        twist=np.full(6, k),
        hand_pos=np.zeros(3),
        hand_quat=np.array([1.0, 0, 0, 0]),
        rotation_deg=0.0,
        slip=False,
        time=0.0,
        step=int(k),
        done=False,
        dropped=False,
        grip_force=6.0,
    )


def test_history_pads_context_and_follows_the_plan_back_to_its_path() -> None:
    ref = np.arange(12 * 6, dtype=float).reshape(12, 6) * 1e-3
    h = History(ref, [_obs(0.0), _obs(1.0), _obs(2.0)])
    tc = h.tactile_context()
    assert tc.shape == (10, 48)
    assert tc.dtype == np.float32
    assert np.all(tc[:8] == 0.0)
    assert np.all(tc[8] == 1.0)
    assert np.all(tc[9] == 2.0)
    assert np.all(h.robot_context()[-1] == 2.0)
    # t = 2: the plan's rows 2..11 plus the pull from the measured pose back to the path's
    # pose after two periods (the hand has not moved: the pull is the plan's lead, × gain)
    w = h.reference_window()
    o = h.current
    pull = h.path.correction(2, o.hand_pos, o.hand_quat)
    np.testing.assert_allclose(w, (ref[2:12] + pull).astype(np.float32), rtol=1e-6)
    lead = h.path.pos[2] - o.hand_pos
    np.testing.assert_allclose(pull[:3], h.tracking.gain * lead)
    np.testing.assert_allclose(h.reference_now(), ref[2] + pull, rtol=1e-6)
    # past the plan's end only the pull remains, towards the goal
    late = History(ref, [_obs(0.0)] * 13)
    np.testing.assert_allclose(
        late.reference_window(3),
        np.tile(late.path.correction(12, o.hand_pos, o.hand_quat), (3, 1)),
        rtol=1e-6,
    )
    w = reference_window(ref, 8)  # rows 8..11, then row 11 repeated
    np.testing.assert_array_equal(w[:4], ref[8:12].astype(np.float32))
    np.testing.assert_array_equal(w[4:], np.repeat(ref[11:12], 6, axis=0).astype(np.float32))
    assert np.all(reference_window(ref, 12) == 0.0)


def test_motion_names_are_case_insensitive_and_errors_list_choices() -> None:
    for text in ("TM-1", "tm1", "Tm_1", " tm-1 "):
        assert normalise_motion(text) == "tm1"
    assert motion_label("tm3") == "TM-3"
    with pytest.raises(ValueError, match="valid motions: TM-1, TM-2, TM-3"):
        normalise_motion("TM-4")
    with pytest.raises(ValueError, match="valid profiles"):
        TrialSpec("Domino", "tm1", "septic")


def test_saturate_scales_into_panda_limits() -> None:
    tw, scaled = saturate(np.array([3.0, 0, 0, 0, 0, 5.0]))
    assert scaled
    assert np.linalg.norm(tw[:3]) <= MAX_LINEAR_SPEED
    assert np.linalg.norm(tw[3:]) <= MAX_ANGULAR_SPEED
    small = np.array([0.1, 0.2, 0, 0, 0, 0.3])
    tw, scaled = saturate(small)
    assert not scaled
    np.testing.assert_array_equal(tw, small)


def test_observations_default_to_a_running_intact_motion() -> None:
    o = _obs(0.0)
    assert o.fault == ""
    assert not o.crushed
    assert math.isnan(o.slide_deg)  # nothing measures the slide on a real arm


def test_trial_grip_force_is_the_gentle_grasp_unless_given() -> None:
    spec = TrialSpec("Domino", "tm1")
    assert spec.grip_force is None
    assert spec.trial_grip_force == get_object("Domino").gentle_grip_force
    assert spec.to_dict()["grip_force"] == spec.trial_grip_force
    assert TrialSpec("Domino", "tm1", grip_force=9).trial_grip_force == 9.0
    mine = ObjectSpec("Tea", (0.08, 0.05, 0.15), 0.25, friction=0.5)
    assert TrialSpec(mine, "tm2").trial_grip_force == pytest.approx(1.4 * 0.25 * 9.81 / 1.0)
    assert TrialSpec(mine, "tm2").object_spec is mine
    # what a controller is told when nobody knows the packet's limits
    info = TrialInfo("Tea", "tm1", "cubic", np.zeros((3, 6)))
    assert info.safe_force == float("inf")
    assert info.grip_force == 0.0


def test_condition_means_pair_the_repeats_of_a_condition() -> None:
    """Tuning's worse/better counts: mean RTS per condition over its repeats (seeds)."""
    from slipmpc.eval.experiments import _condition_means
    from slipmpc.eval.parallel import Job, TrialResult

    def result(obj: str, seed: int, rts: int) -> TrialResult:
        spec = TrialSpec(obj, "tm1", "quintic", seed=seed)
        return TrialResult(Job("proactive", spec), {"rts": rts})

    trials = [result("Grissini", 100, 2), result("Grissini", 101, 1), result("Rice", 100, 0)]
    means = _condition_means(trials)
    assert {k[0]: v for k, v in means.items()} == {"Grissini": 1.5, "Rice": 0.0}


def test_condition_difference_pairs_conditions_and_brackets_the_mean() -> None:
    """Tuning's 'RTS − open loop': per-condition differences, their mean and a bootstrap
    interval over conditions that holds the mean (and is a point when they all agree)."""
    from slipmpc.eval.experiments import condition_difference

    base = {("a",): 1.0, ("b",): 2.0, ("c",): 0.0, ("d",): 4.0}
    same = condition_difference({("a",): 0.0, ("b",): 1.0, ("c",): -1.0}, base)
    assert same["conditions"] == 3  # ("d",) is not in both
    assert same["mean_difference"] == pytest.approx(-1.0)
    assert same["ci95_conditions"] == pytest.approx([-1.0, -1.0])
    mixed = condition_difference({("a",): 3.0, ("b",): 2.0, ("c",): 0.0, ("d",): 0.0}, base)
    lo, hi = mixed["ci95_conditions"]
    assert mixed["mean_difference"] == pytest.approx(-0.5)
    assert -4.0 <= lo < -0.5 < hi <= 2.0  # within the smallest and largest difference
    assert condition_difference({("x",): 1.0}, base) == {"conditions": 0}


def test_tuning_chooses_the_best_setting_that_keeps_the_overrun_target() -> None:
    from slipmpc.eval.experiments import MAX_TUNED_OVERRUN, choose_setting

    slow = {"overrides": {"m": 0.05}, "overrun": MAX_TUNED_OVERRUN + 0.01}
    ablation = {"overrides": {"t": 1.0}, "overrun": 0.0}
    quick = {"overrides": {"m": 0.3}, "overrun": MAX_TUNED_OVERRUN}
    ranked = [slow, ablation, quick]
    assert choose_setting(ranked, ['{"t": 1.0}']) == {"m": 0.3}
    assert choose_setting([slow], []) == {"m": 0.05}  # none is quick enough: the best
    never = {"overrides": {"m": 0.01}, "overrun": float("nan")}  # its trials never arrived
    assert choose_setting([never, quick], []) == {"m": 0.3}
    assert choose_setting([ablation, quick], []) == {"t": 1.0}
    with pytest.raises(ValueError, match="every entry is an ablation"):
        choose_setting([ablation], ['{"t": 1.0}'])
