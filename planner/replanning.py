"""Keeping the reference safe while the map changes: re-validate, replan or stop and hold.

:class:`SafeMotion` owns the current trajectory towards a goal. Every call of
:meth:`SafeMotion.update` (the mission loop's rate, with the current time) looks at
the collision world's ``version``; when it changed, the remaining part of the
trajectory is re-checked with the planner's rules (margin, bounds, depth limits). If
it now collides, a new path is planned from the current reference state and turned
into a trajectory that starts with the reference's velocity and acceleration
(continuity for the controller). If that fails, the vehicle is braked to a stop and holds there; the next map change
while holding triggers another attempt to reach the goal.

Every stop (a failed replan, or :meth:`SafeMotion.emergency_stop` when the runtime
monitor finds the estimate in trouble) is chosen among candidates: the jerk-limited
brake at full and reduced decelerations, and stops that retreat along the way the
vehicle came. The first whose check passes is flown; when none does, the one that
enters the margin least, and the update says so (``safe`` False).

With a :class:`merrow.planner.lookahead.Lookahead`, every path is turned to face its
direction of travel where it leaves known-free water, and every trajectory segment's
speed is capped to what the vehicle can stop from within the free distance ahead.
Capped trajectories are rebuilt (same path) at every map change, as the camera clears
the water ahead.

Planning uses wall-clock budgets (the planner's); the time argument ``t`` is the
mission clock, used only to pick the reference state and stamp the trajectories.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike

from merrow import checks
from merrow.control.checked_trajectory import CheckedTrajectory, build_checked_trajectory, check_trajectory
from merrow.control.trajectory import (
    MotionLimits,
    RuckigTrajectory,
    TrajectoryError,
    TrajectorySettings,
    VehicleLimits,
    brake_trajectory,
)
from merrow.frames import FloatArray
from merrow.planner.lookahead import Lookahead
from merrow.planner.path_types import PathResult
from merrow.planner.paths import PathPlanner, split_long_turns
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
        brake_decelerations: Fractions of the acceleration and jerk limits of the brake
            candidates of a stop, tried in this order (1 = the fastest stop).
        retreat_distances: Distances (m) back along the way the vehicle came of the
            retreating stop candidates, tried after the brakes.
    """

    time_budget: float | None = None
    trajectory: TrajectorySettings = TrajectorySettings()
    brake_decelerations: tuple[float, ...] = (1.0, 0.5, 0.25)
    retreat_distances: tuple[float, ...] = (0.5, 1.0, 2.0)

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "time_budget", "retreat_distances")
        checks.in_range(self, "brake_decelerations", 0.0, 1.0, low_open=True)
        checks.require(len(self.brake_decelerations) > 0, "brake_decelerations", "expected at least one fraction")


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
        safe: False when a stop was made on a trajectory that enters the margin
            (no candidate stayed out of it).
    """

    t: float
    mode: MotionMode
    trajectory: RuckigTrajectory | None
    replanned: bool = False
    reason: str = ""
    path: PathResult | None = None
    safe: bool = True


class SafeMotion:
    """Goal -> validated trajectory, kept valid as the collision world changes.

    Args:
        planner: The path planner (its world is the one watched for changes).
        limits: Vehicle motion limits (velocity, acceleration, jerk per x, y, z, yaw).
        settings: Replanning settings.
        lookahead: Facing and speed-cap rules near unseen space; None flies the
            planner's headings at full speed.
    """

    def __init__(
        self,
        planner: PathPlanner,
        limits: VehicleLimits | MotionLimits,
        settings: ReplanSettings = ReplanSettings(),
        lookahead: Lookahead | None = None,
    ) -> None:
        self.planner = planner
        self.limits = MotionLimits.from_config(limits)
        self.settings = settings
        self.lookahead = lookahead
        self.mode = MotionMode.IDLE
        self.goal: FloatArray | None = None
        self.trajectory: RuckigTrajectory | None = None
        self._capped = False
        self._version = self._world_version()

    def _world_version(self) -> tuple[int, float]:
        # A new margin (it follows the navigation error) re-checks like a new map.
        world = self.planner.world
        settings = getattr(world, "settings", None)
        return int(getattr(world, "version", 0)), float(getattr(settings, "margin", 0.0))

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

    def update(self, t: float, start: ReferenceSample | None = None) -> MotionUpdate:
        """Check the trajectory at mission time ``t``; replan or stop when the map changed.

        Args:
            t: Mission time (s).
            start: State a replan starts from (e.g. built from the estimate when the
                vehicle is far from its reference); the reference at ``t`` when None.

        Returns:
            The update (``trajectory`` is what to follow from ``t`` on).
        """
        if self.trajectory is None or self.goal is None:
            return MotionUpdate(t, self.mode, None)
        version = self._world_version()
        if version != self._version:
            self._version = version
            origin = start if start is not None else self.trajectory.sample(t)
            label = f"map v{version[0]} margin {version[1]:.2f} m"
            if self.mode is MotionMode.HOLDING:
                # The map changed while holding: the goal may be reachable now.
                return self._plan_from(origin, f"{label} while holding")
            check = check_trajectory(self.trajectory, self.planner, self.settings.trajectory, t_from=t)
            if not check.valid:
                reason = f"{label}: trajectory invalid at t={check.first_invalid_time:.2f} s"
                logger.info("%s, replanning", reason)
                return self._plan_from(origin, reason)
            if self._capped and self.mode is MotionMode.FOLLOWING and t < self.trajectory.end_time:
                self._recap(t)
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
        stop, safe, detail = self.choose_stop(ref)
        self.trajectory = stop
        self._capped = False
        self.mode = MotionMode.HOLDING
        return MotionUpdate(t, self.mode, self.trajectory, True, f"hold requested ({detail})", safe=safe)

    def emergency_stop(self, start: ReferenceSample, came_from: Sequence[FloatArray] = ()) -> MotionUpdate:
        """Stop at once from ``start`` (e.g. the estimated state) on the safest stop candidate; keep the goal.

        Args:
            start: The state to stop from; the stop starts at ``start.t``.
            came_from: Poses ``[x, y, z, yaw]`` the vehicle was at, newest first (the way
                it came, for the retreating candidates).

        Returns:
            The update (HOLDING; ``safe`` False when the stop enters the margin).
        """
        stop, safe, detail = self.choose_stop(start, came_from)
        self.trajectory = stop
        self._capped = False
        self.mode = MotionMode.HOLDING
        self._version = self._world_version()
        return MotionUpdate(start.t, self.mode, stop, True, f"emergency stop: {detail}", safe=safe)

    def stop_candidates(
        self, start: ReferenceSample, came_from: Sequence[FloatArray] = ()
    ) -> list[tuple[str, RuckigTrajectory]]:
        """The stops from ``start`` in order of preference: brakes, then retreats along ``came_from``."""
        out: list[tuple[str, RuckigTrajectory]] = []
        for f in self.settings.brake_decelerations:
            lim = MotionLimits(self.limits.velocity, f * self.limits.acceleration, f * self.limits.jerk)
            out.append((f"brake at {f:g} of the deceleration", brake_trajectory(start, lim)))
        back = _way_back(np.asarray(start.position, dtype=float), came_from, self.settings.retreat_distances)
        for distance, pose in back:
            try:
                traj = RuckigTrajectory.from_waypoints(pose[None, :], self.limits, start=start)
            except TrajectoryError:
                continue
            out.append((f"retreat {distance:g} m the way it came", traj))
        return out

    def choose_stop(
        self, start: ReferenceSample, came_from: Sequence[FloatArray] = ()
    ) -> tuple[RuckigTrajectory, bool, str]:
        """The first stop candidate whose check passes, else the one entering the margin least.

        Returns:
            The stop, whether it stays out of the margin, and which one it is.
        """
        candidates = self.stop_candidates(start, came_from)
        for name, traj in candidates:
            if self._stays_out(traj):
                return traj, True, name
        depths = [self._penetration(traj) for _, traj in candidates]
        best = int(np.argmin(depths))
        name, traj = candidates[best]
        return traj, False, f"{name}, entering the margin by {depths[best]:.2f} m (no stop stays out of it)"

    def _stays_out(self, trajectory: RuckigTrajectory) -> bool:
        """True when the stop never enters the margin.

        A stop that starts inside it (the vehicle was pushed there) passes when it only
        leaves it: its invalid samples are a leading run and it ends outside.
        """
        times = trajectory.check_times(self.settings.trajectory)
        pos, _, _ = trajectory.sample_many(times)
        bad = np.asarray(self.planner.in_collision_batch(pos[:, :3], pos[:, 3]), dtype=bool)
        if not bad.any():
            return True
        return bool(bad[0] and not bad[-1] and np.all(np.diff(bad.astype(np.int8)) <= 0))

    def _penetration(self, trajectory: RuckigTrajectory) -> float:
        """How deep (m) the bare vehicle box gets into the margin along a trajectory (0 if it stays out)."""
        world = self.planner.world
        margin = float(getattr(getattr(world, "settings", None), "margin", 0.0))
        times = trajectory.check_times(self.settings.trajectory)
        times = times[:: max(1, len(times) // 40)]
        pos, _, _ = trajectory.sample_many(np.append(times, trajectory.end_time))
        clearance = min(world.clearance(p[:3], float(p[3])) for p in pos)
        outside = np.any(pos[:, :3] < self.planner.bounds_min, axis=1) | np.any(
            pos[:, :3] > self.planner.bounds_max, axis=1
        )
        return max(0.0, margin - clearance) + (1.0 if np.any(outside) else 0.0)

    def _build(
        self, waypoints: FloatArray, ref: ReferenceSample, unchecked_lead: int
    ) -> tuple[CheckedTrajectory, bool]:
        """Checked trajectory from ``ref`` through the waypoints, speed-capped by the lookahead."""
        cap = self.lookahead.speed_cap if self.lookahead is not None and self.lookahead.settings.enabled else None
        capped = [False]

        def capper(a: FloatArray, b: FloatArray, lim: MotionLimits) -> float:
            assert cap is not None
            value = cap(a, b, lim)
            if math.isfinite(value):
                capped[0] = True
            return value

        checked = build_checked_trajectory(
            waypoints,
            self.limits,
            self.planner,
            start=ref,
            start_time=ref.t,
            settings=self.settings.trajectory,
            unchecked_lead=unchecked_lead,
            speed_cap=capper if cap is not None else None,
        )
        return checked, capped[0]

    def _recap(self, t: float) -> None:
        """Rebuild the capped trajectory from its reference at ``t`` along the same nodes (the map has grown)."""
        assert self.trajectory is not None
        traj = self.trajectory
        k = traj.segment_index(t) - int(traj.braked)
        remaining = traj.nodes[max(k, 0) + 1 :] if k >= 0 else traj.nodes
        if len(remaining) == 0:
            return
        try:
            checked, capped = self._build(remaining, traj.sample(t), 0)
        except TrajectoryError:
            return
        if checked.valid:
            self.trajectory = checked.trajectory
            self._capped = capped

    def _plan_from(self, ref: ReferenceSample, why: str) -> MotionUpdate:
        assert self.goal is not None
        t = ref.t
        result = self.planner.plan(ref.position, self.goal, self.settings.time_budget)
        if result.solved:
            waypoints = result.waypoints
            if self.lookahead is not None and not result.backed_out:
                turned = self.lookahead.face_travel(waypoints)
                if turned is not waypoints:
                    turned = split_long_turns(turned)
                    if self.planner.path_valid(turned):
                        waypoints = turned
                        result = replace(
                            result, waypoints=turned, message=f"{result.message}; facing into unseen water"
                        )
            checked, capped = self._build(waypoints, ref, int(result.backed_out))
            if checked.valid:
                self.trajectory = checked.trajectory
                self._capped = capped
                self.mode = MotionMode.FOLLOWING
                return MotionUpdate(t, self.mode, self.trajectory, True, f"{why}: planned ({result.message})", result)
            detail = f"no collision-free trajectory along the path (invalid at t={checked.check.first_invalid_time})"
        else:
            detail = f"{result.status.value}: {result.message}"
        return self._stop(ref, f"{why}: {detail}; stopping", result)

    def _stop(self, ref: ReferenceSample, reason: str, result: PathResult | None) -> MotionUpdate:
        stop, safe, detail = self.choose_stop(ref)
        reason += f" ({detail})"
        logger.info(reason)  # expected while exploring; the engine logs it as an event
        self.trajectory = stop
        self._capped = False
        self.mode = MotionMode.HOLDING
        return MotionUpdate(ref.t, self.mode, stop, True, reason, result, safe=safe)


def _way_back(
    position: FloatArray, came_from: Sequence[FloatArray], distances: Sequence[float]
) -> list[tuple[float, FloatArray]]:
    """Poses at the given distances (m) back along ``came_from`` (newest first) from ``position``, keeping its yaw."""
    out: list[tuple[float, FloatArray]] = []
    if not came_from:
        return out
    points = [position[:3]] + [np.asarray(p, dtype=float)[:3] for p in came_from]
    steps = [float(np.linalg.norm(b - a)) for a, b in zip(points, points[1:], strict=False)]
    along = np.concatenate([[0.0], np.cumsum(steps)])
    for d in distances:
        if d > along[-1] + 1e-9:
            break
        i = int(np.searchsorted(along, d) - 1)
        i = max(0, min(i, len(steps) - 1))
        f = 0.0 if steps[i] == 0 else (d - along[i]) / steps[i]
        p = points[i] + f * (points[i + 1] - points[i])
        out.append((float(d), np.array([p[0], p[1], p[2], position[3]])))
    return out
