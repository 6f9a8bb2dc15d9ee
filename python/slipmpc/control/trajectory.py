"""Trajectory-modulation controllers (the Rust core) behind the :class:`Controller` interface.

* ``proactive``: :class:`slipmpc.ProactiveController` — the forward model (ACTP) predicts the
  tactile frames over the horizon for candidate plans, the classifier predicts slip on them,
  and the optimiser bends the reference by the least amount that keeps predicted slip below
  the threshold.
* ``reactive-traj``: :class:`slipmpc.ReactiveTrajectoryController` — slip from the current
  frames only (classifier), the same optimiser bends the reference after onset.

Both hold the object with the Franka-like gripper at the trial's constant force. Both keep the
plan's path and change its timing: they follow the plan by their own
:class:`~slipmpc.control.reference.PlanClock`, which advances by the share of the planned
motion each command executes and returns to the plan's pace gradually, so a bend that slows
the hand delays the rest of the plan rather than being caught up at the acceleration bounds.
Their bends only slow the plan: every candidate's linear speed is capped at the reference's,
step by step (the core's ``hasten`` off), for a hand ahead of its clock reaches the plan's end
with speed to spare and must brake at the bounds or be pulled back to the goal there.
A plan that accelerates harder than the controller's bounds allow is followed on its path at
the fastest uniform pace the bounds can follow (:func:`~slipmpc.control.reference.feasible_pace`),
so that no part of the motion falls behind the rest.
And both bend only while the plan moves: once it has come to rest, the reference is the pull
that brings the hand to the goal pose and holds it there (at most 0.1 m/s), there is no planned
motion left whose accelerations a bend could soften, and a bend would only move the object
away from the goal, so the reference is followed (projected onto the acceleration bounds).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from slipmpc.contract import HORIZON

from .interface import Action, History, StepInfo, TrialInfo
from .proactive import ProactiveController, ReactiveTrajectoryController
from .reference import PlanClock, feasible_pace, plan_progress


class TrajectoryModulationController:
    """Receding-horizon trajectory modulation with a Rust controller core.

    Args:
        core: a loaded :class:`ProactiveController` or :class:`ReactiveTrajectoryController`.
        name: registry name (``proactive`` or ``reactive-traj``).

    Attributes:
        clock: where along the plan the controller is (:class:`PlanClock`, restarted with
            every trial at the plan's :func:`feasible_pace` for the core's bounds).
    """

    gripper = "franka"

    def __init__(
        self,
        core: ProactiveController | ReactiveTrajectoryController,
        name: str,
    ) -> None:
        self.core = core
        self.name = name
        self.clock = PlanClock()

    def start_force(self, trial_force: float) -> float:
        """The trial's grip force."""
        return trial_force

    def reset(self, info: TrialInfo) -> None:
        """Forget the warm start, re-seed the sampler and restart the plan's clock."""
        self.core.reset()
        self.clock.reset()

    def act(self, history: History) -> Action:
        """One receding-horizon step: the first twist of the optimised plan, or of the
        projected reference once the plan has come to rest.

        The reference is the plan replayed from the clock's phase at the clock's schedule of
        rates, plus the pull back to the path's pose at that phase; the clock then advances by
        the share of the planned twist the command executed."""
        path = history.path
        if history.step == 0:  # a new trial, whether or not reset() was called
            config = self.core.config
            self.clock.reset(feasible_pace(path.plan, config.lower, config.upper))
        o = history.current
        phases, rates = self.clock.schedule(HORIZON)
        planned = path.planned_twists(phases)
        pull = path.correction(self.clock.phase, o.hand_pos, o.hand_quat)
        settling = self.clock.phase >= path.motion_steps
        step = self.core.follow if settling else self.core.step
        res = step(
            history.tactile_context(),
            history.robot_context(),
            (rates[:, None] * planned + pull[None, :]).astype(np.float32),
            o.twist.astype(np.float32),
        )
        command = np.asarray(res.command, dtype=np.float64)
        self.clock.advance(plan_progress(command, pull, planned[0]))
        slip = np.asarray(res.slip_prob, dtype=np.float32)
        info = StepInfo(
            slip_pred=slip,
            detected=bool(res.optimised),
            rov=float(res.rov),
            iterations=int(res.iterations),
            evaluations=int(res.evaluations),
            feasible=bool(res.feasible),
            optimised=bool(res.optimised),
            accepted=bool(res.accepted),
            elapsed_ms=float(res.elapsed_ms),
            plan=np.asarray(res.plan, dtype=np.float32),
        )
        return Action(command, None, info)

    def describe(self) -> dict[str, Any]:
        """The optimiser settings and the model files in use, for result files."""
        models = [p.name for p in self.core.models]
        return {"models": models, **self.core.config.to_dict()}


__all__ = ["TrajectoryModulationController"]
