"""Data collection: HDF5 round trip, determinism, interruption and resume, bad input."""

from __future__ import annotations

import importlib
from pathlib import Path

import h5py
import numpy as np
import pytest

from slipmpc.data import CollectError, DatasetError, collect, load, plan_trials, slip_statistics
from slipmpc.data.dataset import (
    FORMAT_VERSION,
    STEP_DATASETS,
    file_attrs,
    iter_trials,
    sliding_label,
)
from slipmpc.sim.env import EnvConfig, EnvError, SlipEnv
from slipmpc.sim.gripper import ConstantForceGripper
from slipmpc.sim.objects import get_object
from slipmpc.sim.tactile import TactileConfig

# the module (the package re-exports a function of the same name)
collect_mod = importlib.import_module("slipmpc.data.collect")
OBJS = [get_object("Kleenex"), get_object("Cheezeit")]


def _contents(path: Path) -> dict[str, dict[str, object]]:
    out: dict[str, dict[str, object]] = {}
    for t in load(path):
        d: dict[str, object] = {k: getattr(t, k) for k in STEP_DATASETS}
        d["attrs"] = t.attrs
        out[t.name] = d
    return out


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for name in a:
        for k in STEP_DATASETS:
            np.testing.assert_array_equal(a[name][k], b[name][k], err_msg=f"{name}/{k}")
        ka, kb = a[name]["attrs"], b[name]["attrs"]
        assert ka.keys() == kb.keys()
        for k in ka:
            np.testing.assert_array_equal(ka[k], kb[k])


@pytest.fixture(scope="module")
def reference_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "ref.h5"
    res = collect(4, out, OBJS, seed=11, workers=1, progress=False)
    assert res.n_trials == 4
    assert res.n_new == 4
    return out


def test_round_trip_layout_and_attributes(reference_file: Path) -> None:
    trials = load(reference_file)
    assert [t.name for t in trials] == [f"trial_{i:05d}" for i in range(4)]
    assert [t.object for t in trials] == ["Kleenex", "Cheezeit", "Kleenex", "Cheezeit"]
    for t in trials:
        n = len(t)
        assert n > 10
        assert t.tactile.shape == (n, 2, 48)
        assert t.tactile.dtype == np.float32
        assert t.twist.shape == (n, 6)
        assert t.command.shape == (n, 6)
        assert t.hand_pose.shape == (n, 7)
        assert t.slip.dtype == np.bool_
        np.testing.assert_array_equal(t.slip, np.abs(t.rotation_deg) > 6.0)
        np.testing.assert_array_equal(t.command[-1], 0.0)
        assert np.all(np.diff(t.time) > 0)
        np.testing.assert_allclose(np.linalg.norm(t.hand_pose[:, 3:], axis=1), 1.0, atol=1e-5)
        assert t.attrs["complete"]
        obj = get_object(t.object)
        assert t.attrs["object_mass"] == obj.mass
        assert t.attrs["object_safe_force"] == obj.max_grip_force
        assert t.attrs["motion_kind"] in ("trapezoid", "smooth")
        # 0.8–2 × the object's gentle grasp, never below what the Franka hand holds
        lo = max(ConstantForceGripper.min_force, 0.8 * obj.gentle_grip_force)
        assert lo <= t.attrs["grip_force"] <= 2.0 * obj.gentle_grip_force
        np.testing.assert_allclose(t.grip_force, t.attrs["grip_force"], rtol=1e-6)
        assert int(t.attrs["redraws"]) >= 0
        assert t.finger(0).shape == (n, 48)
        # the models' label, from the slide over the skin
        assert t.slide_deg.dtype == np.float32
        assert t.slide_deg[0] == pytest.approx(0.0, abs=1e-4)
        assert t.sliding.dtype == np.bool_
        np.testing.assert_array_equal(t.sliding, sliding_label(t.slide_deg, t.attrs["dropped"]))
    fa = file_attrs(reference_file)
    assert fa["format_version"] == FORMAT_VERSION == 2
    assert fa["seed"] == 11
    assert fa["n_trials"] == 4
    assert list(fa["objects"]) == ["Kleenex", "Cheezeit"]
    assert fa["control_period"] == 0.05
    assert "mujoco_version" in fa
    assert "slipmpc_version" in fa
    assert [t.object for t in iter_trials(reference_file, objects=["Cheezeit"])] == ["Cheezeit"] * 2
    stats = slip_statistics(trials)
    assert stats["ALL"]["trials"] == 4
    assert 0.0 <= stats["ALL"]["slip_step_share"] <= 1.0
    steps = sum(len(t) for t in trials)
    sliding = sum(int(t.sliding.sum()) for t in trials)
    assert stats["ALL"]["sliding_step_share"] == pytest.approx(sliding / steps)
    assert stats["ALL"]["sliding_trial_share"] == np.mean([t.sliding.any() for t in trials])
    assert not (reference_file.parent / "ref.h5.parts").exists()


def test_same_seed_same_contents_with_more_workers(reference_file: Path, tmp_path: Path) -> None:
    again = tmp_path / "again.h5"
    collect(4, again, OBJS, seed=11, workers=2, progress=False)
    _assert_same(_contents(reference_file), _contents(again))
    other = tmp_path / "other.h5"
    collect(2, other, OBJS, seed=12, workers=1, progress=False)
    a, b = load(reference_file)[0], load(other)[0]
    assert a.tactile.shape != b.tactile.shape or not np.array_equal(a.tactile, b.tactile)


def test_interrupted_collection_resumes_to_identical_contents(
    reference_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "resume.h5"
    real_work = collect_mod._work
    calls = {"n": 0}

    def flaky(plan: collect_mod.TrialPlan) -> int:
        if calls["n"] == 2:
            raise KeyboardInterrupt
        calls["n"] += 1
        return real_work(plan)

    monkeypatch.setattr(collect_mod, "_work", flaky)
    with pytest.raises(KeyboardInterrupt):
        collect(4, out, OBJS, seed=11, workers=1, progress=False)
    parts = tmp_path / "resume.h5.parts"
    assert not out.exists()
    assert len(list(parts.glob("trial_*.h5"))) == 2
    # a half-written part file from the crash is ignored and removed
    (parts / "trial_00002.h5.tmp999").write_bytes(b"garbage")
    monkeypatch.setattr(collect_mod, "_work", real_work)
    res = collect(4, out, OBJS, seed=11, workers=1, progress=False)
    assert res.n_new == 2
    assert not parts.exists()
    _assert_same(_contents(reference_file), _contents(out))
    # a finished file is extended, not rewritten
    res = collect(5, out, OBJS, seed=11, workers=1, progress=False)
    assert res.n_new == 1
    assert res.n_trials == 5
    res = collect(5, out, OBJS, seed=11, workers=1, progress=False)
    assert res.n_new == 0


def test_resume_with_other_settings_is_refused(reference_file: Path) -> None:
    # The message names what differs, not both manifests whole.
    with pytest.raises(CollectError, match="other settings: seed 11 then, 99 now; resume"):
        collect(4, reference_file, OBJS, seed=99, workers=1, progress=False)
    with pytest.raises(CollectError, match="other settings: objects"):
        collect(4, reference_file, OBJS[:1], seed=11, workers=1, progress=False)
    # Sensor noise (any environment setting, not only the rates) is part of the check.
    noisy = EnvConfig(tactile=TactileConfig(noise_std=1.0))
    with pytest.raises(CollectError, match=r"other settings: env_config\.tactile\.noise_std"):
        collect(4, reference_file, OBJS, seed=11, workers=1, config=noisy, progress=False)


def test_asking_for_fewer_trials_than_the_file_holds_is_an_error(reference_file: Path) -> None:
    # It reported "4 trials (0 new)" for --trials 2: the file is never trimmed.
    with pytest.raises(CollectError, match=r"already holds 4 trials, more than trials=2"):
        collect(2, reference_file, OBJS, seed=11, workers=1, progress=False)
    assert not reference_file.with_name(reference_file.name + ".parts").exists()


def test_a_file_without_recorded_environment_is_not_resumed(
    reference_file: Path, tmp_path: Path
) -> None:
    old = _copy_with(
        reference_file, tmp_path / "old.h5", lambda f: f.attrs.__delitem__("env_config_json")
    )
    before = old.read_bytes()
    with pytest.raises(CollectError, match="before data sets recorded their environment"):
        collect(5, old, OBJS, seed=11, workers=1, progress=False)
    assert old.read_bytes() == before


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"trials": 0}, r"trials must be an integer in \[1, 1,000,000\]"),
        ({"trials": 2.5}, "trials must be an integer in"),
        # refused at once, not after minutes of planning trials that would take years
        ({"trials": 10**12}, "trials must be an integer in .*, got 1000000000000"),
        ({"seed": -3}, r"seed must be an integer in \[0, 2\*\*64\)"),
        ({"seed": 2**64}, r"seed must be an integer in \[0, 2\*\*64\), got 18446744073709551616"),
        ({"workers": 0}, "workers must be a positive integer"),
        ({"objects": []}, "at least one object"),
        ({"out": "data.csv"}, r"must end in \.h5"),
    ],
)
def test_bad_collect_arguments(tmp_path: Path, kwargs: dict, message: str) -> None:
    args: dict = {"trials": 1, "out": tmp_path / "x.h5", "objects": OBJS, "seed": 0, "workers": 1}
    args.update(kwargs)
    if isinstance(args["out"], str):
        args["out"] = tmp_path / args["out"]
    with pytest.raises(CollectError, match=message):
        collect(**args, progress=False)


def test_plan_is_balanced_and_deterministic() -> None:
    p1 = plan_trials(9, OBJS, 5)
    assert [p.object.name for p in p1].count("Kleenex") == 5
    assert [p.seed for p in p1] == [p.seed for p in plan_trials(9, OBJS, 5)]
    assert len({p.seed for p in p1}) == 9


def test_reader_errors(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="does not exist"):
        load(tmp_path / "missing.h5")
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not hdf5")
    with pytest.raises(DatasetError, match="not a readable HDF5"):
        load(bad)
    partial = tmp_path / "partial.h5"
    with h5py.File(partial, "w") as f:
        g = f.create_group("trial_00000")
        g["tactile"] = np.zeros((3, 2, 48))
    with pytest.raises(DatasetError, match="missing dataset"):
        load(partial)
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = 1
    with pytest.raises(CollectError, match="not a slipmpc data set"):
        collect(1, foreign, OBJS, seed=0, workers=1, progress=False)


def _copy_with(src: Path, dst: Path, edit) -> Path:
    import shutil

    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        edit(f)
    return dst


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda f: f.attrs.__setitem__("format_version", 99), "format 99; this slipmpc reads"),
        (lambda f: f.attrs.__setitem__("n_trials", 600), "says it holds 600 trials but has 4"),
        (lambda f: f["trial_00001"].attrs.__setitem__("complete", False), "not marked complete"),
        (
            lambda f: (
                f["trial_00002"].__delitem__("twist"),
                f["trial_00002"].create_dataset(
                    "twist", data=np.zeros((len(f["trial_00002/time"]), 3), np.float32)
                ),
            ),
            r"trial_00002: twist must be \[T, 6\], got \[\d+, 3\]",
        ),
        (lambda f: f["trial_00000/rotation_deg"].__setitem__(3, np.nan), "not finite"),
    ],
)
def test_the_reader_checks_what_it_reads(reference_file: Path, tmp_path: Path, edit, message):
    # Each of these loaded silently before.
    bad = _copy_with(reference_file, tmp_path / "bad.h5", edit)
    with pytest.raises(DatasetError, match=message):
        load(bad)


def test_a_file_without_trials_is_not_a_data_set(tmp_path: Path) -> None:
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(DatasetError, match="holds no trial groups"):
        load(other)  # it returned [] before


def test_object_filter_ignores_case_and_punctuation(reference_file: Path) -> None:
    assert len(load(reference_file, ["kleenex"])) == len(load(reference_file, ["Kleenex"])) == 2


def _replay_draws(plan: collect_mod.TrialPlan, n: int, period: float) -> list[np.ndarray]:
    """The start poses of the first ``n`` draws of ``plan``'s generator, drawn as run_trial
    draws them (start, yaw, grip scale, motion)."""
    rng = np.random.default_rng(plan.seed)
    starts = []
    for _ in range(n):
        start = np.array([rng.uniform(*r) for r in collect_mod.START_BOX])
        rng.uniform(*collect_mod.YAW_RANGE)
        rng.uniform(*collect_mod.GRIP_SCALE_RANGE)
        if rng.uniform() < collect_mod.P_TRAPEZOID:
            collect_mod.random_trapezoid_motion(rng, start, period)
        else:
            collect_mod.random_smooth_motion(rng, start, period)
        starts.append(start)
    return starts


def test_a_draw_the_arm_cannot_run_is_drawn_again(monkeypatch: pytest.MonkeyPatch) -> None:
    env = SlipEnv()
    real_reset = env.reset
    refused = {"n": 0}

    def reset(*args: object, **kwargs: object):  # type: ignore[no-untyped-def]
        if refused["n"] < 2:  # the first two draws: beyond the arm's joint limits
            refused["n"] += 1
            raise EnvError("the arm cannot execute this reference: joint 2 speed")
        return real_reset(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(env, "reset", reset)
    (plan,) = plan_trials(1, OBJS, 4)
    arrays, attrs = collect_mod.run_trial(env, plan)
    assert attrs["redraws"] == 2
    # the third draw of the trial's own generator, not a fresh one
    np.testing.assert_array_equal(attrs["start"], _replay_draws(plan, 3, 0.05)[2])
    assert len(arrays["time"]) > 10


def test_a_trial_no_draw_can_run_is_an_error(monkeypatch: pytest.MonkeyPatch) -> None:
    env = SlipEnv()

    def reset(*args: object, **kwargs: object):  # type: ignore[no-untyped-def]
        raise EnvError("the arm cannot execute this reference: joint 4 at its range")

    monkeypatch.setattr(env, "reset", reset)
    (plan,) = plan_trials(1, OBJS, 4)
    with pytest.raises(CollectError, match=r"trial 0 \(Kleenex\): no draw in 40 could be run") as e:
        collect_mod.run_trial(env, plan)
    assert "joint 4 at its range" in str(e.value)
    assert collect_mod.MAX_DRAWS == 40


def test_an_interrupted_larger_collection_is_not_merged_into_a_smaller_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Interrupted after 3 of 4 trials, then asked for 2: it wrote a 3-trial file.
    out = tmp_path / "d.h5"
    real, done = collect_mod._work, []

    def stop_after_three(plan: object) -> None:
        if len(done) == 3:
            raise KeyboardInterrupt
        real(plan)
        done.append(plan)

    monkeypatch.setattr(collect_mod, "_work", stop_after_three)
    with pytest.raises(KeyboardInterrupt):
        collect(4, out, OBJS, seed=3, workers=1, progress=False)
    monkeypatch.setattr(collect_mod, "_work", real)
    with pytest.raises(CollectError, match=r"holds 1 finished trials .* beyond trials=2: resume "):
        collect(2, out, OBJS, seed=3, workers=1, progress=False)
    assert not out.exists()
    res = collect(4, out, OBJS, seed=3, workers=1, progress=False)  # the resume keeps them
    assert (res.n_trials, res.n_new) == (4, 1)


def test_a_run_that_failed_before_its_first_trial_does_not_block_another(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "d.h5"
    real, done = collect_mod._work, []

    def stop_after(n: int):  # type: ignore[no-untyped-def]
        def work(plan: object) -> None:
            if len(done) == n:
                raise KeyboardInterrupt
            real(plan)
            done.append(plan)

        return work

    monkeypatch.setattr(collect_mod, "_work", stop_after(0))
    with pytest.raises(KeyboardInterrupt):
        collect(2, out, OBJS, seed=5, workers=1, progress=False)
    monkeypatch.setattr(collect_mod, "_work", stop_after(1))
    with pytest.raises(KeyboardInterrupt):  # another seed: nothing of the first run to keep
        collect(2, out, OBJS, seed=6, workers=1, progress=False)
    monkeypatch.setattr(collect_mod, "_work", real)
    # Now a finished trial of seed 6 is there: another seed is refused, saying which setting.
    with pytest.raises(CollectError, match=r"different collection: seed 6 then, 7 now; resume"):
        collect(2, out, OBJS, seed=7, workers=1, progress=False)


@pytest.mark.parametrize(
    "edit",
    [
        lambda f: f.attrs.__setitem__("objects_json", "not json"),  # ValueError was a traceback
        lambda f: f.attrs.__setitem__("seed", np.arange(3)),  # TypeError was a traceback
    ],
)
def test_an_existing_file_with_malformed_attributes_is_refused(
    reference_file: Path, tmp_path: Path, edit
) -> None:
    bad = _copy_with(reference_file, tmp_path / "bad.h5", edit)
    before = bad.read_bytes()
    with pytest.raises(CollectError, match=r"exists but is not a slipmpc data set \((\w+Error)"):
        collect(5, bad, OBJS, seed=11, workers=1, progress=False)
    assert bad.read_bytes() == before


def test_the_merge_never_touches_a_file_of_the_users_beside_the_output(tmp_path: Path) -> None:
    # The merge wrote to the fixed name <out>.tmp, deleting a user's file of that name first
    # (and failing after every trial when a directory had it).
    out = tmp_path / "d.h5"
    mine = tmp_path / "d.h5.tmp"
    mine.write_text("my notes")
    folder = tmp_path / "d.h5.tmp.d"
    folder.mkdir()
    res = collect(1, out, OBJS[:1], seed=3, workers=1, progress=False)
    assert res.n_trials == 1
    assert mine.read_text() == "my notes"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5", "d.h5.tmp", "d.h5.tmp.d"]
