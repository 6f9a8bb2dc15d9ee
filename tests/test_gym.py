"""The Gymnasium environments: Gymnasium's own checker, the reward as documented, the rate
limiter, the grip-force action, seeding and bad input."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import slipmpc.gym  # registers the environments
from slipmpc.control.factory import make_controller
from slipmpc.gym import ACTION_ANGULAR, ACTION_LINEAR, CarryEnv, RateLimiter, RewardWeights
from slipmpc.sim.env import cartesian_fault
from slipmpc.sim.objects import TEST_OBJECTS

START, GOAL = (0.4, -0.3, 0.3), (0.35, -0.19, 0.3)  # a short motion (0.12 m)
SHORT = {"object": "Domino", "motion": "TM-1", "profile": "trapezoid", "start": START, "goal": GOAL}


@pytest.mark.parametrize("env_id", ["slipmpc/Carry-v0", "slipmpc/CarryGrip-v0"])
def test_gymnasium_check_env_passes(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # The one warning left is Gymnasium's advice to normalise the action box to [-1, 1]: the
    # action is a twist in m/s and rad/s on purpose.
    assert [str(w.message) for w in caught if "normalized" not in str(w.message)] == []
    env.close()


def test_the_module_registers_every_variant() -> None:
    assert {"slipmpc/Carry-v0", "slipmpc/CarryTest-v0", "slipmpc/CarryGrip-v0"} <= set(gym.registry)
    assert slipmpc.gym.CarryEnv is CarryEnv
    test_env = gym.make("slipmpc/CarryTest-v0").unwrapped
    assert isinstance(test_env, CarryEnv)
    assert {o.name for o in test_env.objects} == set(TEST_OBJECTS)


def _episode(
    env: CarryEnv, options: dict[str, object], seed: int = 0
) -> tuple[list[float], list[dict[str, object]], bool, bool]:
    obs, info = env.reset(seed=seed, options=options)
    rewards, infos = [], [info]
    while True:
        obs, reward, terminated, truncated, info = env.step(obs["reference"][0])
        rewards.append(float(reward))
        infos.append(info)
        if terminated or truncated:
            return rewards, infos, terminated, truncated


def test_following_the_reference_reaches_the_goal_and_the_reward_is_as_documented() -> None:
    weights = RewardWeights(progress=1.0, rotation=0.1, over_threshold=0.05)
    env = CarryEnv(reward=weights)
    rewards, infos, terminated, truncated = _episode(env, SHORT)
    last = infos[-1]
    assert terminated  # at the goal, at rest
    assert not truncated
    assert float(last["distance_m"]) < 0.005  # type: ignore[arg-type]
    d0 = float(infos[0]["distance_m"])  # type: ignore[arg-type]
    rotation = np.array([float(i["rotation_deg"]) for i in infos])  # type: ignore[arg-type]
    mor = np.abs(rotation).max()
    rts = int((np.abs(rotation[1:]) > 6.0).sum())
    progress = (d0 - float(last["distance_m"])) / d0  # type: ignore[arg-type]
    expected = progress - 0.1 * (mor - abs(rotation[0])) - 0.05 * rts
    assert sum(rewards) == pytest.approx(expected, abs=1e-9)
    assert 0.0 < sum(rewards) < 1.0  # progress near 1, less the rotation
    assert last["is_success"] == (mor <= 6.0)  # this fast short motion swings Domino past 6°


def test_a_slipping_packet_earns_less_than_a_held_one() -> None:
    env = CarryEnv(objects="all")
    held, infos, _, _ = _episode(env, {"object": "Domino", "motion": "TM-2", "profile": "cubic"})
    assert infos[-1]["is_success"]
    slipped, infos, _, _ = _episode(
        env, {"object": "Grissini", "motion": "TM-1", "profile": "trapezoid"}
    )
    assert max(abs(float(i["rotation_deg"])) for i in infos) > 6.0  # type: ignore[arg-type]
    assert sum(slipped) < sum(held)


def test_reset_with_a_seed_is_deterministic_and_options_choose_the_task() -> None:
    env = CarryEnv(objects="test")
    a, info_a = env.reset(seed=3)
    b, info_b = env.reset(seed=3)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert info_a["object"] == info_b["object"]
    assert info_a["object"] in TEST_OBJECTS
    draws = {
        tuple(env.reset(seed=s)[1][k] for k in ("object", "motion", "profile")) for s in range(8)
    }
    assert len(draws) > 1  # the seed draws the task
    obs, info = env.reset(seed=0, options={"object": "Rice", "motion": "tm3", "profile": "cubic"})
    assert (info["object"], info["motion"], info["profile"]) == ("Rice", "tm3", "cubic")
    assert obs["tactile"].shape == (10, 48)
    assert obs["reference"].shape == (10, 6)
    np.testing.assert_allclose(
        obs["goal"], np.subtract((0.1, 0.25, 0.3), obs["pose"][:3]), atol=1e-3
    )
    assert env.observation_space.contains(obs)


def test_the_rate_limiter_keeps_a_random_policy_within_the_pandas_limits() -> None:
    env = CarryEnv()
    env.reset(seed=1, options=SHORT)
    rng = np.random.default_rng(0)
    prev_cmd, prev_acc = np.zeros(6), np.zeros(6)
    for _ in range(30):
        action = env.action_space.sample() if rng.random() < 0.5 else -env.action_space.high
        _, _, terminated, truncated, info = env.step(action)
        cmd = info["command"]
        acc = (cmd - prev_cmd) / env.dt
        assert cartesian_fault(acc, prev_acc) == ""
        assert info["fault"] == "" or "joint" in info["fault"]  # no Cartesian fault
        prev_cmd, prev_acc = cmd, acc
        if terminated or truncated:
            break
    # Without it, a jump to full speed is a velocity discontinuity: the motion is aborted.
    raw = CarryEnv(rate_limit=False)
    raw.reset(seed=1, options=SHORT)
    _, reward, terminated, _, info = raw.step(raw.action_space.high)
    assert terminated
    assert "discontinuity" in info["fault"]
    assert float(reward) <= -1.0
    with pytest.raises(gym.error.ResetNeeded):
        raw.step(np.zeros(6, dtype=np.float32))


def test_rate_limiter_braking_and_bounds() -> None:
    lim = RateLimiter(0.05)
    target = np.array([ACTION_LINEAR, 0, 0, 0, 0, ACTION_ANGULAR])
    out = [lim(target) for _ in range(40)]
    np.testing.assert_allclose(out[-1], target)  # it gets there ...
    steps = np.diff(np.vstack([np.zeros(6), *out]), axis=0) / 0.05
    assert np.abs(steps[:, :3]).max() <= 13.0 / np.sqrt(3) + 1e-9  # ... within the bounds
    assert np.abs(np.diff(steps, axis=0)[:, :3]).max() <= 6.5 / np.sqrt(3) + 1e-9


def test_the_grip_force_action_commands_the_mhz2() -> None:
    env = gym.make("slipmpc/CarryGrip-v0").unwrapped
    assert isinstance(env, CarryEnv)
    assert env.action_space.shape == (7,)
    _, info = env.reset(seed=0, options=SHORT)
    assert info["grip_force"] >= 6.8  # the MHZ2's least force
    action = np.zeros(7, dtype=np.float32)
    action[6] = 20.0
    for _ in range(12):
        *_, info = env.step(action)
    assert info["grip_force"] > 15.0


def test_bad_input_is_refused_with_a_message() -> None:
    env = CarryEnv()
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(6, dtype=np.float32))
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"objekt": "Domino"})
    with pytest.raises(ValueError, match="unknown motion"):
        env.reset(options={"motion": "TM-9"})
    with pytest.raises(ValueError, match="start"):
        env.reset(options={"start": (0.4, 0.3)})
    env.reset(seed=0, options=SHORT)
    with pytest.raises(ValueError, match="6 finite numbers"):
        env.step(np.zeros(5))
    with pytest.raises(ValueError, match="6 finite numbers"):
        env.step(np.full(6, np.nan))
    with pytest.raises(ValueError, match="render_mode"):
        CarryEnv(render_mode="human")


def test_the_projects_controllers_act_on_the_episodes_history() -> None:
    env = CarryEnv()
    with pytest.raises(gym.error.ResetNeeded):
        _ = env.history
    with pytest.raises(gym.error.ResetNeeded):
        _ = env.trial_info
    obs, info = env.reset(seed=0, options=SHORT)
    trial = env.trial_info
    assert (trial.object_name, trial.motion, trial.profile) == ("Domino", "tm1", "trapezoid")
    assert trial.reference is env.history.reference
    # Open loop through the history is the observation's reference, step by step.
    ol = make_controller("open-loop")
    ol.reset(trial)
    for _ in range(5):
        twist = ol.act(env.history).twist
        np.testing.assert_allclose(twist, obs["reference"][0], atol=1e-6)
        obs, *_ = env.step(twist.astype(np.float32))
    # The proactive controller follows the plan by its own clock and brings the packet home.
    env.reset(seed=0, options=SHORT)
    pro = make_controller("proactive")
    pro.reset(env.trial_info)
    terminated = truncated = False
    while not (terminated or truncated):
        action = pro.act(env.history)
        obs, _, terminated, truncated, info = env.step(action.twist.astype(np.float32))
    assert terminated
    assert not info["dropped"]
    assert info["distance_m"] < 0.01
    # by its own clock, the whole plan was executed
    assert pro.clock.phase >= env.history.path.motion_steps  # type: ignore[attr-defined]


def test_render_draws_the_grasp() -> None:
    env = CarryEnv(render_mode="rgb_array")
    env.reset(seed=0, options=SHORT)
    frame = env.render()
    assert frame is not None
    assert frame.shape == (480, 640, 3)
    assert frame.dtype == np.uint8
    assert frame.std() > 10.0
    env.close()
    env.close()  # twice is fine
    assert CarryEnv().render() is None  # no render mode, no picture


def test_the_docs_policy_loop_example_runs() -> None:
    script = Path(__file__).resolve().parents[1] / "docs" / "examples" / "gym_policy_loop.py"
    r = subprocess.run(
        [sys.executable, str(script), "--episodes", "1"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 2
    assert "reference:" in lines[0]
    assert "proactive:" in lines[1]


def test_a_failed_reset_ends_the_episode_it_would_have_replaced() -> None:
    env = CarryEnv()
    env.reset(seed=0)
    env.step(np.zeros(6, np.float32))
    for bad, says in (
        ({"goal": [10.0, 0.0, 0.0]}, "beyond the arm's reach"),
        ({"motion": "TM-9"}, "TM-9"),
        ({"object": "nope"}, "unknown object 'nope'"),
    ):
        with pytest.raises(ValueError, match=says):
            env.reset(seed=1, options=bad)
        with pytest.raises(gym.error.ResetNeeded):  # not a step of the old episode
            env.step(np.zeros(6, np.float32))
    env.reset(seed=1)
    env.step(np.zeros(6, np.float32))


def test_bytes_and_dicts_are_not_lists_of_names() -> None:
    for value in (b"Domino", bytearray(b"Domino"), {"Domino": 1}):
        with pytest.raises(TypeError, match="objects must be a name or a list of names"):
            CarryEnv(objects=value)
