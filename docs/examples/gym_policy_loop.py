"""Policy loops in the Gymnasium environment: the reference as is, and the proactive controller.

    python docs/examples/gym_policy_loop.py [--episodes 2] [--object Domino] [--video run.mp4]

Needs ``pip install 'slipmpc[gym]'`` (and ``slipmpc[video]`` for an MP4). Each episode carries
the same packet along the same plan with both policies and prints their returns, largest
in-hand rotation (MOR) and whether they reached the goal without passing 6°.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

import slipmpc.gym  # registers slipmpc/Carry-v0 and its variants
from slipmpc.control.factory import make_controller
from slipmpc.video import VideoWriter

Obs = dict[str, NDArray[np.float32]]


def follow_reference(obs: Obs) -> NDArray[np.float32]:
    """The open-loop policy: the plan's twist now (with the pull back to its path)."""
    return obs["reference"][0]


class ProactivePolicy:
    """The project's proactive controller as a policy, as the closed loop runs it: it predicts
    slip over the horizon from the tactile context and bends the plan by the least amount that
    avoids it, following the plan by its own clock (a hand it slows finds the rest of the plan
    waiting). It acts on the environment's history (the plan and every observation), not on
    the observation's time-indexed reference."""

    def __init__(self, env: gym.Env[Obs, Any]) -> None:
        carry = env.unwrapped
        assert isinstance(carry, slipmpc.gym.CarryEnv)
        self.env = carry
        self.controller = make_controller("proactive")

    def reset(self, obs: Obs) -> None:
        self.controller.reset(self.env.trial_info)

    def __call__(self, obs: Obs) -> NDArray[np.float32]:
        action = self.controller.act(self.env.history)
        return np.asarray(action.twist, dtype=np.float32)


def episode(
    env: gym.Env[Obs, Any], policy: Any, seed: int, options: dict[str, Any], video: Path | None
) -> dict[str, Any]:
    obs, info = env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):
        policy.reset(obs)
    writer = None
    if video is not None:
        frame = env.render()
        writer = VideoWriter(video, env.metadata["render_fps"], (frame.shape[1], frame.shape[0]))
        writer.write(frame)
    total, mor = 0.0, abs(info["rotation_deg"])
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += float(reward)
        mor = max(mor, abs(info["rotation_deg"]))
        if writer is not None:
            writer.write(env.render())
        if terminated or truncated:
            break
    if writer is not None:
        writer.close()
    return {"return": total, "mor_deg": mor, "success": info["is_success"], "steps": info["step"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--object", default="Domino")
    ap.add_argument(
        "--video",
        type=Path,
        default=None,
        help="render each policy's last episode: RUN_reference.mp4 and RUN_proactive.mp4",
    )
    args = ap.parse_args()
    env = gym.make("slipmpc/CarryTest-v0", render_mode="rgb_array" if args.video else None)
    rng = np.random.default_rng(0)
    for k in range(args.episodes):
        motion, profile = rng.choice(["TM-1", "TM-2", "TM-3"]), rng.choice(["trapezoid", "cubic"])
        options = {"object": args.object, "motion": str(motion), "profile": str(profile)}
        last = k == args.episodes - 1
        for name, policy in (
            ("reference", follow_reference),
            ("proactive", ProactivePolicy(env)),
        ):
            video = (
                args.video.with_stem(f"{args.video.stem}_{name}") if args.video and last else None
            )
            r = episode(env, policy, seed=k, options=options, video=video)
            print(
                f"{args.object} {motion} {profile}, {name:9s}: return {r['return']:+.3f}, "
                f"MOR {r['mor_deg']:.2f} deg, success {r['success']}, {r['steps']} steps"
            )
    env.close()


if __name__ == "__main__":
    main()
