"""The mission tree's behaviours that wait for the operator, plan, replan and fly.

See :mod:`merrow.planner.behaviour` for the tree. Every behaviour sets its
``feedback_message`` to why it returned what it did.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from py_trees.common import Status

from merrow.frames import FloatArray, wrap_angle
from merrow.planner.arbitration import DecisionKind, Mode
from merrow.planner.candidates import unseen_goal_steps, viewpoint_for
from merrow.planner.mission_loop import MissionBehaviour
from merrow.planner.path_types import PathStatus
from merrow.planner.replanning import MotionMode
from merrow.types import ReferenceSample

if TYPE_CHECKING:
    from merrow.planner.engine import AutonomyEngine

__all__ = ["ExecuteAndMonitor", "Plan", "ReplanOnFailure", "WaitForOperator", "fly_to", "goal_failed"]


def goal_failed(engine: AutonomyEngine, reason: str) -> None:
    """The active goal cannot be flown: remember it as failed and tell the arbiter."""
    assert engine.state.active_goal is not None
    engine.loop.failed_goals.append(engine.state.active_goal)
    engine.arbiter.goal_failed(engine.time, reason)
    engine.state.active_goal = None


def replan_to_active(engine: AutonomyEngine, start: ReferenceSample, why: str) -> str | None:
    """Plan again to the active goal from ``start``; the goal fails when no way is found.

    Returns:
        Why no way was found, or None when the vehicle flies to the goal again.
    """
    assert engine.state.active_goal is not None
    update = engine.motion.set_goal(engine.time, engine.state.active_goal, start)
    engine.log("replan", f"{why}: {update.reason}")
    engine.note_safety(update.safe, update.reason)
    if update.mode is not MotionMode.FOLLOWING:
        goal_failed(engine, update.reason)
        return update.reason or "no path"
    return None


def _start_reference(engine: AutonomyEngine) -> ReferenceSample | FloatArray:
    """Where a new plan starts: the reference (continuity), or the estimate when it is far from it."""
    ref = engine.motion.reference(engine.time)
    if ref is None:
        eta = engine.estimate.eta
        return np.array([eta[0], eta[1], eta[2], eta[5]])
    from_estimate = engine.replan_start(engine.time)
    return from_estimate if from_estimate is not None else ref


def fly_to(engine: AutonomyEngine, goal: FloatArray, origin: str, suggestion_id: str | None) -> str | None:
    """Plan to ``goal`` ``[x, y, z, yaw]`` chosen by ``origin`` and fly it.

    An operator's goal in water no sensor has cleared is flown as far as the cleared
    water reaches, facing it (or, failing that, turned towards on the spot).

    Returns:
        Why the goal was refused (the vehicle then holds), or None when it is flown.
    """
    loop, state, t = engine.loop, engine.state, engine.time
    loop.replan_at = None
    loop.retries = 0
    start = _start_reference(engine)
    update = engine.motion.set_goal(t, goal, start)
    label = suggestion_id or "operator goal"
    path = update.path
    look_at = viewpoint_for(loop.flown, goal) if origin == "autonomous" else None
    if origin == "operator_inject" and path is not None and path.status is PathStatus.GOAL_IN_UNKNOWN:
        eta = engine.estimate.eta
        here = np.array([eta[0], eta[1], eta[2], eta[5]])
        for step, what in unseen_goal_steps(goal, here, path.alternative_goal):
            attempt = engine.motion.set_goal(t, step, start)
            if attempt.mode is MotionMode.FOLLOWING:
                engine.log("edge", f"{label} {np.round(goal, 2).tolist()} lies in unseen water: {what}")
                look_at, goal, update = goal[:3].copy(), step, attempt
                break
    if update.mode is MotionMode.FOLLOWING:
        loop.look_at = look_at
        state.active_goal = np.asarray(goal, dtype=float).copy()
        state.active_origin = origin
        state.goals.append((t, state.active_goal, origin))
        loop.arrived_at = None
        if origin != "autonomous":
            loop.low_information = 0  # the operator wants more: judge afresh from there
        if origin == "operator_inject":
            state.last_rejection = None
        engine.log("goal", f"{origin}: {label} -> {np.round(goal, 2).tolist()}")
        return None
    reason = update.reason or "no path"
    engine.motion.hold(t)  # refused: do not keep replanning towards it
    loop.failed_goals.append(np.asarray(goal, dtype=float))
    state.suggestions = [s for s in state.suggestions if not engine.failed_mask(s.goal[None, :])[0]]
    state.active_goal = None
    if origin == "operator_inject":
        state.last_rejection = reason
    engine.arbiter.goal_failed(t, reason)
    engine.log("refused", f"{origin}: {label}: {reason}")
    return reason


class WaitForOperator(MissionBehaviour):
    """Poll the operator and let the arbiter decide: an operator choice, the timeout to autonomy, hold, finish.

    SUCCESS when there is a goal to plan (or one is flown, or the operator finished);
    RUNNING while waiting for the operator (with the countdown to autonomy) or holding;
    FAILURE when idle with nothing to choose from.
    """

    def __init__(self, name: str = "wait for operator or timeout") -> None:
        super().__init__(name)
        self._last_mode = Mode.SHARED
        self._waiting_since: float | None = None

    def setup(self, *, engine: AutonomyEngine) -> None:  # type: ignore[override]
        """Take the engine; its arbiter's mode is the starting mode."""
        super().setup(engine=engine)
        self._last_mode = self.engine.arbiter.mode

    def initialise(self) -> None:
        """Start the wait."""
        self._waiting_since = self.engine.time

    def terminate(self, new_status: Status) -> None:
        """End the wait."""
        self._waiting_since = None

    def update(self) -> Status:
        """Poll, decide, act on hold and finish; hand a goal to the planning."""
        engine, loop = self.engine, self.loop
        t = engine.time
        commands = engine.operator.poll(t)
        self._drop_claimed_suggestions()
        presented = [s.presented(rank) for rank, s in enumerate(engine.state.suggestions)]
        busy = engine.motion.mode is MotionMode.FOLLOWING
        arbiter = engine.arbiter
        decision = arbiter.step(t, commands, presented, busy, engine.goal_problem)
        if arbiter.mode is not self._last_mode:
            if {arbiter.mode, self._last_mode} == {Mode.SHARED, Mode.AUTONOMOUS}:
                engine.state.mode_switches += 1
            engine.log("mode", f"{self._last_mode.value} -> {arbiter.mode.value}")
            self._last_mode = arbiter.mode
        loop.decision = None
        if decision.kind is DecisionKind.GO:
            if decision.goal is None:
                raise RuntimeError("the arbiter decided GO without a goal")
            loop.decision = decision
            label = decision.suggestion_id or "operator goal"
            return self.done(Status.SUCCESS, f"{decision.origin or 'autonomous'}: {label}")
        if decision.kind is DecisionKind.HOLD:
            engine.hold()
            return self.done(Status.RUNNING, "operator hold: holding station until resumed")
        if decision.kind is DecisionKind.FINISH:
            engine.finish("operator finished the mission")
            return self.done(Status.SUCCESS, "operator finished the mission")
        if arbiter.mode is Mode.HOLD:
            return self.done(Status.RUNNING, "operator hold: holding station until resumed")
        if arbiter.mode is Mode.FINISHED:
            return self.done(Status.SUCCESS, "operator finished the mission")
        if busy:
            origin = engine.state.active_origin
            return self.done(Status.SUCCESS, f"flying the {origin} goal (an operator choice overrides)")
        if not presented:
            return self.done(Status.FAILURE, "idle with nothing to choose from: no suggestion is presented")
        waited = t - self._waiting_since if self._waiting_since is not None else 0.0
        left = arbiter.seconds_to_autonomy(t)
        countdown = f"{left:.1f} s to autonomy" if left is not None else "no countdown"
        return self.done(Status.RUNNING, f"waiting for operator: {countdown} (waited {waited:.1f} s)")

    def _drop_claimed_suggestions(self) -> None:
        # Another vehicle may have chosen a goal since this engine's cycle (earlier in
        # the same tick): suggestions near it must not be flown, nor offered.
        engine = self.engine
        state = engine.state
        if engine.claimed_goals is None or engine.claim_radius <= 0 or not state.suggestions:
            return
        claimed = engine.claimed(np.array([s.goal for s in state.suggestions]))
        if claimed.any():
            dropped = [s.id for s, c in zip(state.suggestions, claimed, strict=True) if c]
            state.suggestions = [s for s, c in zip(state.suggestions, claimed, strict=True) if not c]
            engine.log("claimed", f"dropped {dropped}: another vehicle chose a goal within {engine.claim_radius:g} m")


class Plan(MissionBehaviour):
    """Plan a safe trajectory to the goal the arbiter chose this tick.

    SUCCESS when it is flown (or there is no new goal); FAILURE with the planner's
    reason when it is refused (the vehicle holds and the arbiter is told).
    """

    def __init__(self, name: str = "plan") -> None:
        super().__init__(name)

    def update(self) -> Status:
        """Plan to this tick's goal, if any."""
        engine, loop = self.engine, self.loop
        decision = loop.decision
        if decision is None or decision.goal is None:
            goal = engine.state.active_goal
            if goal is None:
                return self.done(Status.SUCCESS, "no goal to plan")
            return self.done(Status.SUCCESS, f"planned: {np.round(goal, 2).tolist()}")
        loop.decision = None
        label = decision.suggestion_id or "operator goal"
        reason = fly_to(engine, decision.goal, decision.origin or "autonomous", decision.suggestion_id)
        if reason is not None:
            return self.done(Status.FAILURE, f"no path to {label}: {reason}")
        goal = engine.state.active_goal
        assert goal is not None
        return self.done(Status.SUCCESS, f"planned {label}: {np.round(goal, 2).tolist()}")


class ReplanOnFailure(MissionBehaviour):
    """After a runtime monitor stop: wait for the stop to be flown, then plan to the goal again from the estimate.

    RUNNING while braking; SUCCESS when replanned (or nothing to recover from); FAILURE
    when no way to the goal was found (the goal is dropped).
    """

    def __init__(self, name: str = "replan on failure") -> None:
        super().__init__(name)

    def update(self) -> Status:
        """Recover from a monitor stop, if one was made."""
        engine, loop = self.engine, self.loop
        t = engine.time
        loop.braking = False
        if loop.replan_at is None or engine.motion.mode is not MotionMode.HOLDING:
            return self.done(Status.SUCCESS, "no monitor stop to recover from")
        if t < loop.replan_at:
            loop.braking = True
            return self.done(Status.RUNNING, f"monitor stop: braking, replanning in {loop.replan_at - t:.1f} s")
        loop.replan_at = None
        if engine.state.active_goal is None:
            return self.done(Status.SUCCESS, "stopped after a monitor stop; no goal to replan to")
        reason = replan_to_active(engine, engine.estimate_start(t), "after a monitor stop")
        if reason is not None:
            return self.done(Status.FAILURE, f"goal dropped after a monitor stop: {reason}")
        return self.done(Status.SUCCESS, "replanned to the goal from the estimate after a monitor stop")


class ExecuteAndMonitor(MissionBehaviour):
    """Follow the trajectory, keep it safe (replan when the map changed), judge the arrival.

    RUNNING while flying, settling at the end of the trajectory or retrying; SUCCESS on
    arrival within both tolerances (or when idle); FAILURE when the goal failed on a
    replan or was dropped after its retries.
    """

    def __init__(self, name: str = "execute and monitor") -> None:
        super().__init__(name)
        self._flying_since: float | None = None

    def initialise(self) -> None:
        """Start timing the flight."""
        self._flying_since = self.engine.time

    def terminate(self, new_status: Status) -> None:
        """Stop timing the flight."""
        self._flying_since = None

    def update(self) -> Status:
        """Update the motion layer and check the arrival."""
        engine, loop = self.engine, self.loop
        t = engine.time
        if loop.braking:
            return self.done(Status.RUNNING, "the monitor's stop is being flown")
        update = engine.motion.update(t, engine.replan_start(t))
        note = ""
        if update.replanned:
            engine.log("replan", update.reason)
            engine.note_safety(update.safe, update.reason)
            if update.mode is MotionMode.HOLDING and engine.state.active_goal is not None:
                goal_failed(engine, update.reason)
                return self.done(Status.FAILURE, f"goal failed on a replan: {update.reason}")
            note = f" (replanned: {update.reason})"
        goal = engine.state.active_goal
        if engine.motion.mode is MotionMode.FOLLOWING:
            since = t - self._flying_since if self._flying_since is not None else 0.0
            to_go = f"{np.linalg.norm(engine.estimate.eta[:3] - goal[:3]):.1f} m to go" if goal is not None else "stop"
            return self.done(Status.RUNNING, f"flying for {since:.1f} s: {to_go}{note}")
        if engine.motion.mode is MotionMode.ARRIVED and goal is not None:
            return self._arrival(t, goal)
        return self.done(Status.SUCCESS, "idle: no goal is flown")

    def _arrival(self, t: float, goal: FloatArray) -> Status:
        """At the end of the trajectory: arrived within both tolerances, or wait, retry or drop."""
        engine, loop = self.engine, self.loop
        if loop.arrived_at is None:
            loop.arrived_at = t
        m = engine.motion_settings
        distance = float(np.linalg.norm(engine.estimate.eta[:3] - goal[:3]))
        heading = abs(float(wrap_angle(engine.estimate.eta[5] - goal[3])))
        if distance <= m.goal_tolerance and heading <= m.heading_tolerance:
            engine.log("arrived", f"{engine.state.active_origin} goal {np.round(goal, 2).tolist()}")
            engine.state.visited.append(engine.estimate.eta[:3].copy())
            self._examine(goal)
            # A viewpoint is flown once: if arriving did not clear what drew the
            # vehicle there, going again would not either (Yamauchi's rule too).
            loop.failed_goals.append(goal)
            engine.state.active_goal = None
            loop.last_cycle = -math.inf  # fresh suggestions from the new viewpoint
            return self.done(Status.SUCCESS, f"arrived at {np.round(goal, 2).tolist()}")
        off = f"{distance:.2f} m and {math.degrees(heading):.0f} deg off"
        if t - loop.arrived_at <= m.arrival_timeout:
            left = m.arrival_timeout - (t - loop.arrived_at)
            return self.done(Status.RUNNING, f"settling at the goal: {off}, {left:.1f} s left")
        reason = (
            f"goal {np.round(goal, 2).tolist()} not reached: {distance:.2f} m (tolerance {m.goal_tolerance:g}) "
            f"and {math.degrees(heading):.0f} deg (tolerance {math.degrees(m.heading_tolerance):.0f}) off "
            f"{m.arrival_timeout:g} s after the trajectory ended"
        )
        loop.arrived_at = None
        if loop.retries < m.arrival_retries:
            loop.retries += 1
            engine.log("retry", f"{reason}; retry {loop.retries} of {m.arrival_retries} from the estimate")
            failed = replan_to_active(engine, engine.estimate_start(t), "retry")
            if failed is not None:
                return self.done(Status.FAILURE, f"retry {loop.retries} found no way: {failed}")
            return self.done(Status.RUNNING, f"retry {loop.retries} of {m.arrival_retries}: {off}")
        engine.state.goals_dropped += 1
        engine.log("dropped", reason)
        goal_failed(engine, reason)
        engine.motion.hold(t)
        loop.last_cycle = -math.inf
        return self.done(Status.FAILURE, f"dropped: {reason}")

    def _examine(self, pose: FloatArray) -> None:
        """Count the frontier voxels in view from a reached viewpoint as examined once more."""
        engine = self.engine
        hits = engine.sensor.frontier_hits(engine.map.view, pose)
        flat = engine.examined.reshape(-1)
        flat[hits] = np.minimum(flat[hits], 254) + 1
