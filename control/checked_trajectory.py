"""Collision re-check of sampled trajectories, with stop-at-waypoint and brake fallbacks.

:func:`build_checked_trajectory` re-checks a blended trajectory (see
:mod:`merrow.control.trajectory`) against a collision checker; where blending cut a
corner into the margin it falls back to stop-at-waypoint segments for that part, and
for a moving start whose first segment collides it brakes to rest first.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from merrow.control.trajectory import (
    CollisionChecker,
    MotionLimits,
    RuckigTrajectory,
    SpeedCap,
    TrajectorySettings,
    VehicleLimits,
)
from merrow.frames import FloatArray
from merrow.types import ReferenceSample

__all__ = ["CheckedTrajectory", "TrajectoryCheck", "build_checked_trajectory", "check_trajectory"]


@dataclass(frozen=True)
class TrajectoryCheck:
    """Result of re-checking a sampled trajectory.

    Attributes:
        valid: True when no checked sample is invalid.
        samples: Number of samples checked.
        invalid_samples: Number of invalid samples.
        first_invalid_time: Absolute time (s) of the first invalid sample, or None.
        first_invalid_position: ``[x, y, z, yaw]`` of that sample, or None.
    """

    valid: bool
    samples: int
    invalid_samples: int
    first_invalid_time: float | None = None
    first_invalid_position: FloatArray | None = None


def check_trajectory(
    trajectory: RuckigTrajectory,
    checker: CollisionChecker,
    settings: TrajectorySettings = TrajectorySettings(),
    t_from: float | None = None,
) -> TrajectoryCheck:
    """Re-check the sampled trajectory (from ``t_from`` to its end) against ``checker``.

    Args:
        trajectory: The trajectory.
        checker: Gives the invalid poses (collision at the margin, bounds, depth limits).
        settings: Sample spacing (``check_position_step``, ``check_yaw_step``).
        t_from: First time to check (s); the trajectory start when None.

    Returns:
        What was found.
    """
    times = trajectory.check_times(settings, t_from)
    pos, _, _ = trajectory.sample_many(times)
    bad = np.asarray(checker.in_collision_batch(pos[:, :3], pos[:, 3]), dtype=bool)
    if not np.any(bad):
        return TrajectoryCheck(True, int(times.size), 0)
    i = int(np.argmax(bad))
    return TrajectoryCheck(False, int(times.size), int(np.count_nonzero(bad)), float(times[i]), pos[i].copy())


@dataclass(frozen=True)
class CheckedTrajectory:
    """A trajectory together with its collision re-check.

    Attributes:
        trajectory: The trajectory (the last one tried when ``check.valid`` is False).
        check: Re-check of the final trajectory.
        stopped_nodes: Indices of nodes (0 = start) where the fallback forced a stop.
        braked: True when the start state was braked to rest first.
        attempts: Number of trajectories computed.
    """

    trajectory: RuckigTrajectory
    check: TrajectoryCheck
    stopped_nodes: tuple[int, ...] = field(default_factory=tuple)
    braked: bool = False
    attempts: int = 1

    @property
    def valid(self) -> bool:
        """True when the final trajectory passed the re-check."""
        return self.check.valid


def build_checked_trajectory(
    waypoints: ArrayLike,
    limits: VehicleLimits | MotionLimits,
    checker: CollisionChecker,
    start: ReferenceSample | None = None,
    start_time: float | None = None,
    settings: TrajectorySettings = TrajectorySettings(),
    unchecked_lead: int = 0,
    speed_cap: SpeedCap | None = None,
) -> CheckedTrajectory:
    """Blended trajectory through the waypoints, re-checked, with stop-at-waypoint fallback.

    The blended trajectory is sampled (see :meth:`RuckigTrajectory.check_times`) and
    checked. Where the first invalid sample lies in a blended segment, both of its
    ends become stops (the segment then follows the straight line the planner
    validated) and the trajectory is rebuilt; a moving start whose first segment still
    collides is braked to rest first. This repeats until the check passes or nothing
    is left to fall back on (then ``valid`` is False: the waypoints themselves are
    invalid, and the caller must replan or stop).

    Args:
        waypoints: (N, 4) ``[x, y, z, yaw]`` NED (m, rad).
        limits: Per-axis limits.
        checker: Collision checker (e.g. ``CollisionWorld`` or the path planner, which
            adds bounds and depth limits).
        start: Start state (at rest on ``waypoints[0]`` when None).
        start_time: Absolute start time (s); ``start.t`` or 0 when None.
        settings: Blending and check settings.
        unchecked_lead: Leading path segments that are not checked and end at rest: a
            path that backs out of the margin first (the planner's escape) starts
            inside it by construction.
        speed_cap: Largest speed along each segment (see :meth:`RuckigTrajectory.from_waypoints`).

    Returns:
        The checked trajectory.
    """
    brake = False
    stop: NDArray[np.bool_] | None = None
    lead_stop: NDArray[np.bool_] | None = None
    if unchecked_lead > 0:
        probe = RuckigTrajectory.from_waypoints(waypoints, limits, start, start_time, settings, speed_cap=speed_cap)
        lead_stop = np.zeros(len(probe.node_stopped), dtype=bool)
        lead_stop[min(unchecked_lead, len(lead_stop) - 1)] = True
        stop = lead_stop.copy()
    attempts = 0
    while True:
        attempts += 1
        traj = RuckigTrajectory.from_waypoints(
            waypoints, limits, start, start_time, settings, stop_at=stop, brake_first=brake, speed_cap=speed_cap
        )
        t_from = None
        if lead_stop is not None:
            t_from = float(traj.segment_times()[min(unchecked_lead + int(traj.braked), traj.segment_count)])
        check = check_trajectory(traj, checker, settings, t_from)
        forced = tuple(int(i) for i in np.flatnonzero(traj.node_stopped[1:-1]) + 1)
        if check.valid or check.first_invalid_time is None:
            return CheckedTrajectory(traj, check, forced, brake, attempts)
        k = traj.segment_index(check.first_invalid_time)
        if brake:
            k -= 1  # segment 0 is the brake
            if k < 0:  # the brake itself collides: nothing left to try
                return CheckedTrajectory(traj, check, forced, brake, attempts)
        nodes_stopped = traj.node_stopped.copy()
        if k + 1 >= len(nodes_stopped):
            # Only the return to a single node (moving start): braking is all that is left.
            if brake or nodes_stopped[0]:
                return CheckedTrajectory(traj, check, forced, brake, attempts)
            brake = True
            stop = lead_stop
            continue
        if nodes_stopped[k] and nodes_stopped[k + 1]:
            # A rest-to-rest segment is the straight line itself.
            return CheckedTrajectory(traj, check, forced, brake, attempts)
        if k == 0 and not nodes_stopped[0] and nodes_stopped[1]:
            # The moving start's momentum cut the corner: brake to rest first. Braking
            # moves node 0, so the forced stops are found again from scratch.
            brake = True
            stop = lead_stop
            continue
        nodes_stopped[k] = True
        nodes_stopped[k + 1] = True
        stop = nodes_stopped
