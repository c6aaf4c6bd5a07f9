"""Keeping the reference safe while the map changes: re-validate, replan or stop and hold.

:class:`SafeMotion` owns the current trajectory towards a goal. Every call of
:meth:`SafeMotion.update` (the mission loop's rate, with the current time) looks at
the collision world's ``version``; when it changed, the remaining part of the
trajectory is re-checked with the planner's rules (margin, bounds, depth limits). If
it now collides, a new path is planned from the current reference state and turned
into a trajectory that starts with the reference's velocity and acceleration
(continuity for the controller). If that fails, the vehicle is braked to a stop with
a jerk-limited brake trajectory and holds there; the next map change while holding
triggers another attempt to reach the goal.

Planning uses wall-clock budgets (the planner's); the time argument ``t`` is the
mission clock, used only to pick the reference state and stamp the trajectories.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike

from merrow import checks
from merrow.control.trajectory import (
    MotionLimits,
    RuckigTrajectory,
    TrajectorySettings,
    VehicleLimits,
    brake_trajectory,
    build_checked_trajectory,
    check_trajectory,
)
from merrow.frames import FloatArray
from merrow.planner.paths import PathPlanner, PathResult
from merrow.types import ReferenceSample

logger = logging.getLogger(__name__)

__all__ = ["MotionMode", "MotionUpdate", "ReplanSettings", "SafeMotion"]


class MotionMode(Enum):
    """What the motion layer is doing."""

    def __init__(self, value: str) -> None:
        """A member with its string ``value`` (no other arguments are accepted)."""
        self.label = value

    IDLE = "idle"
    """No goal yet."""
    FOLLOWING = "following"
    """Following a validated trajectory to the goal."""
    ARRIVED = "arrived"
    """The trajectory ended at the goal; the reference holds there."""
    HOLDING = "holding"
    """No safe way to the goal: braked to a stop (or stopping) and holding."""


@dataclass(frozen=True)
class ReplanSettings:
    """Settings of :class:`SafeMotion`.

    Attributes:
        time_budget: Planning budget (s) of a plan or replan; None uses the planner's
            (whose iteration caps then bound it reproducibly).
        trajectory: Blending and re-check settings of the trajectories.
    """

    time_budget: float | None = None
    trajectory: TrajectorySettings = TrajectorySettings()

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "time_budget")


@dataclass(frozen=True)
class MotionUpdate:
    """What happened in one call of :class:`SafeMotion`.

    Attributes:
        t: Mission time (s) of the call.
        mode: The mode after the call.
        trajectory: The trajectory to follow from now on (None while idle).
        replanned: True when a new trajectory was made in this call.
        reason: Why (empty when nothing changed).
        path: The planning result of this call, if a plan was made.
    """

    t: float
    mode: MotionMode
    trajectory: RuckigTrajectory | None
    replanned: bool = False
    reason: str = ""
    path: PathResult | None = None


class SafeMotion:
    """Goal -> validated trajectory, kept valid as the collision world changes.

    Args:
        planner: The path planner (its world is the one watched for changes).
        limits: Vehicle motion limits (velocity, acceleration, jerk per x, y, z, yaw).
        settings: Replanning settings.
    """

    def __init__(
        self, planner: PathPlanner, limits: VehicleLimits | MotionLimits, settings: ReplanSettings = ReplanSettings()
    ) -> None:
        self.planner = planner
        self.limits = MotionLimits.from_config(limits)
        self.settings = settings
        self.mode = MotionMode.IDLE
        self.goal: FloatArray | None = None
        self.trajectory: RuckigTrajectory | None = None
        self._version = self._world_version()

    def _world_version(self) -> int:
        return int(getattr(self.planner.world, "version", 0))

    def reference(self, t: float) -> ReferenceSample | None:
        """The current reference at mission time ``t`` (None while idle)."""
        return None if self.trajectory is None else self.trajectory.sample(t)

    def set_goal(self, t: float, goal: ArrayLike, start: ReferenceSample | ArrayLike) -> MotionUpdate:
        """Plan to a new goal from a start state.

        Args:
            t: Mission time (s); the new trajectory starts here.
            goal: ``[x, y, z, yaw]`` NED (m, rad).
            start: The current reference state (velocity continuity), or a pose
                ``[x, y, z, yaw]`` at rest.

        Returns:
            The update; ``mode`` is FOLLOWING on success, HOLDING when no safe
            trajectory was found.
        """
        g = np.asarray(goal, dtype=float).ravel()
        if isinstance(start, ReferenceSample):
            ref = ReferenceSample(
                float(t),
                np.asarray(start.position, float),
                np.asarray(start.velocity, float),
                np.asarray(start.acceleration, float),
            )
        else:
            ref = ReferenceSample(float(t), np.asarray(start, dtype=float).ravel(), np.zeros(4), np.zeros(4))
        self.goal = g
        self._version = self._world_version()
        return self._plan_from(ref, "new goal")

    def update(self, t: float) -> MotionUpdate:
        """Check the trajectory at mission time ``t``; replan or stop when the map changed.

        Args:
            t: Mission time (s).

        Returns:
            The update (``trajectory`` is what to follow from ``t`` on).
        """
        if self.trajectory is None or self.goal is None:
            return MotionUpdate(t, self.mode, None)
        version = self._world_version()
        if version != self._version:
            self._version = version
            if self.mode is MotionMode.HOLDING:
                # The map changed while holding: the goal may be reachable now.
                return self._plan_from(self.trajectory.sample(t), f"map v{version} while holding")
            check = check_trajectory(self.trajectory, self.planner, self.settings.trajectory, t_from=t)
            if not check.valid:
                reason = f"map v{version}: trajectory invalid at t={check.first_invalid_time:.2f} s"
                logger.info("%s, replanning", reason)
                return self._plan_from(self.trajectory.sample(t), reason)
        if self.mode is MotionMode.FOLLOWING and t >= self.trajectory.end_time:
            self.mode = MotionMode.ARRIVED
            return MotionUpdate(t, self.mode, self.trajectory, reason="arrived")
        return MotionUpdate(t, self.mode, self.trajectory)

    def hold(self, t: float) -> MotionUpdate:
        """Drop the goal and brake from the current reference to a stop, then hold there."""
        ref = self.reference(t)
        self.goal = None
        if ref is None:
            return MotionUpdate(t, self.mode, None)
        self.trajectory = brake_trajectory(ref, self.limits)
        self.mode = MotionMode.HOLDING
        return MotionUpdate(t, self.mode, self.trajectory, True, "hold requested")

    def _plan_from(self, ref: ReferenceSample, why: str) -> MotionUpdate:
        assert self.goal is not None
        t = ref.t
        result = self.planner.plan(ref.position, self.goal, self.settings.time_budget)
        if result.solved:
            checked = build_checked_trajectory(
                result.waypoints,
                self.limits,
                self.planner,
                start=ref,
                start_time=t,
                settings=self.settings.trajectory,
                unchecked_lead=int(result.backed_out),
            )
            if checked.valid:
                self.trajectory = checked.trajectory
                self.mode = MotionMode.FOLLOWING
                return MotionUpdate(t, self.mode, self.trajectory, True, f"{why}: planned ({result.message})", result)
            detail = f"no collision-free trajectory along the path (invalid at t={checked.check.first_invalid_time})"
        else:
            detail = f"{result.status.value}: {result.message}"
        return self._stop(ref, f"{why}: {detail}; stopping", result)

    def _stop(self, ref: ReferenceSample, reason: str, result: PathResult | None) -> MotionUpdate:
        brake = brake_trajectory(ref, self.limits)
        check = check_trajectory(brake, self.planner, self.settings.trajectory)
        if not check.valid:
            reason += " (the stop itself enters the margin)"
        logger.info(reason)  # expected while exploring; the engine logs it as an event
        self.trajectory = brake
        self.mode = MotionMode.HOLDING
        return MotionUpdate(ref.t, self.mode, brake, True, reason, result)
