"""Jerk-limited reference trajectories through waypoints (ruckig), with collision re-check.

A path from the planner is a list of waypoints ``(x, y, z, yaw)`` in NED (m, rad). This
module turns it into a time-parameterised reference the controller can follow:

* one ruckig calculation per segment, chained: each segment starts from the exact
  end state (position, velocity, acceleration) of the previous one, so the reference
  is continuous in velocity and acceleration. ruckig's own intermediate waypoints are
  never used (that feature sends the problem to a remote service).
* interior waypoints are passed with a *blended* velocity: per axis the smaller of
  the two adjacent cruise velocities when they agree in sign, else zero, scaled down
  at sharp turns. Segments whose two ends are at rest use phase synchronisation, so
  they follow the straight line between the waypoints exactly (the line the planner
  validated).
* yaw is unwrapped before planning (the shortest turn between consecutive
  waypoints); sampled yaw is continuous, not wrapped: compare it with
  :func:`merrow.frames.wrap_angle`.
* a per-segment speed cap (``speed_cap``, e.g. from the free distance ahead) scales
  that segment's translation velocity limits down, and the pass-through velocities at
  its ends with them.
* :func:`brake_trajectory` is the fastest jerk-limited stop; the collision re-check
  with its fallbacks lives in :mod:`merrow.control.checked_trajectory`.

Every function takes time as an argument; nothing reads the wall clock.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from ruckig import ControlInterface, InputParameter, Result, Ruckig, RuckigError, Synchronization
from ruckig import Trajectory as _RuckigSegment

from merrow import checks
from merrow.frames import FloatArray, wrap_angle
from merrow.types import ReferenceSample

SpeedCap = Callable[[FloatArray, FloatArray, "MotionLimits"], float]
"""Largest speed (m/s) along the segment between two nodes ``[x, y, z, yaw]`` under the given limits (``inf``: none)."""

__all__ = [
    "CollisionChecker",
    "MotionLimits",
    "RuckigTrajectory",
    "TrajectoryError",
    "TrajectorySettings",
    "brake_trajectory",
]

_DOF = 4


class TrajectoryError(ValueError):
    """Bad input for a trajectory, or ruckig could not compute a segment."""

    def __init__(self, message: str) -> None:
        super().__init__(message)


class CollisionChecker(Protocol):
    """Anything that tells which poses are invalid (e.g. ``CollisionWorld`` or a planner)."""

    def in_collision_batch(self, positions: ArrayLike, yaws: ArrayLike) -> NDArray[np.bool_]:
        """True for each pose ``positions[i]`` (NED, m) / ``yaws[i]`` (rad) that is invalid."""
        ...


@dataclass(frozen=True)
class VehicleLimits:
    """A vehicle's trajectory limits as written in its vehicle file, per axis ``[x, y, z, yaw]``.

    Attributes:
        velocity: Maximum speed (m/s, m/s, m/s, rad/s).
        acceleration: Maximum acceleration (m/s^2, rad/s^2).
        jerk: Maximum jerk (m/s^3, rad/s^3).
    """

    velocity: tuple[float, float, float, float]
    acceleration: tuple[float, float, float, float]
    jerk: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        checks.finite(self)
        for name in ("velocity", "acceleration", "jerk"):
            checks.length(self, name, _DOF)
        checks.positive(self, "velocity", "acceleration", "jerk")


@dataclass(frozen=True)
class MotionLimits:
    """Per-axis limits ``[x, y, z, yaw]`` in the world frame.

    Attributes:
        velocity: Maximum speed (m/s, m/s, m/s, rad/s), shape (4,).
        acceleration: Maximum acceleration (m/s^2, rad/s^2), shape (4,).
        jerk: Maximum jerk (m/s^3, rad/s^3), shape (4,).
    """

    velocity: FloatArray
    acceleration: FloatArray
    jerk: FloatArray

    def __post_init__(self) -> None:
        for name in ("velocity", "acceleration", "jerk"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (_DOF,) or not np.all(np.isfinite(value)) or np.any(value <= 0):
                raise TrajectoryError(
                    f"MotionLimits.{name}: expected 4 finite numbers > 0 (x, y, z, yaw), got {getattr(self, name)!r}"
                )
            object.__setattr__(self, name, value)

    @classmethod
    def from_config(cls, limits: VehicleLimits | MotionLimits) -> MotionLimits:
        """Limits from a vehicle file's ``limits`` section (or pass a :class:`MotionLimits` through)."""
        if isinstance(limits, MotionLimits):
            return limits
        return cls(
            np.asarray(limits.velocity, float), np.asarray(limits.acceleration, float), np.asarray(limits.jerk, float)
        )


@dataclass(frozen=True)
class TrajectorySettings:
    """How waypoints are turned into a trajectory and how it is re-checked.

    Attributes:
        blend: Scale of the pass-through velocities at interior waypoints, in [0, 1];
            0 stops at every waypoint. Default 1.0.
        check_position_step: Largest distance (m) between two re-checked samples of
            the trajectory. Default 0.05 m (a quarter of a 0.2 m voxel).
        check_yaw_step: Largest yaw change (rad) between two re-checked samples.
            Default 0.05 rad.
        duplicate_tolerance: Consecutive waypoints closer than this (m, rad) are
            merged. Default 1e-6.
    """

    blend: float = 1.0
    check_position_step: float = 0.05
    check_yaw_step: float = 0.05
    duplicate_tolerance: float = 1e-6

    def __post_init__(self) -> None:
        if not 0.0 <= self.blend <= 1.0:
            raise TrajectoryError(f"TrajectorySettings.blend: expected a number in [0, 1], got {self.blend!r}")
        for name in ("check_position_step", "check_yaw_step", "duplicate_tolerance"):
            if not getattr(self, name) > 0:
                raise TrajectoryError(f"TrajectorySettings.{name}: expected a number > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class _Segment:
    start_time: float  # relative to the trajectory start
    ruckig: _RuckigSegment


class RuckigTrajectory:
    """A chain of ruckig segments; implements :class:`merrow.types.Trajectory`.

    Build it with :meth:`from_waypoints` or :func:`brake_trajectory`. Positions are
    ``[x, y, z, yaw]`` in NED (m) and rad, velocities and accelerations their time
    derivatives in the world frame. Before the start and after the end the
    trajectory holds its first / last state (with zero velocity at the end).
    """

    def __init__(
        self,
        segments: Sequence[_RuckigSegment],
        start_time: float,
        limits: MotionLimits,
        nodes: FloatArray,
        node_velocities: FloatArray,
        node_stopped: NDArray[np.bool_],
        braked: bool,
    ) -> None:
        self._limits = limits
        self._start_time = float(start_time)
        self._segments: list[_Segment] = []
        offset = 0.0
        for seg in segments:
            self._segments.append(_Segment(offset, seg))
            offset += float(seg.duration)
        self._duration = offset
        self._offsets = [s.start_time for s in self._segments]
        self.nodes = nodes
        self.node_velocities = node_velocities
        self.node_stopped = node_stopped
        self.braked = braked

    # --- Trajectory protocol -------------------------------------------------
    @property
    def start_time(self) -> float:
        """Time (s) at which the trajectory starts."""
        return self._start_time

    @property
    def duration(self) -> float:
        """Length of the trajectory (s)."""
        return self._duration

    @property
    def end_time(self) -> float:
        """``start_time + duration`` (s)."""
        return self._start_time + self._duration

    @property
    def limits(self) -> MotionLimits:
        """The limits the trajectory was computed with."""
        return self._limits

    @property
    def segment_count(self) -> int:
        """Number of ruckig segments (a brake counts as one)."""
        return len(self._segments)

    def segment_times(self) -> FloatArray:
        """Absolute start time of each segment followed by the end time, shape (segments + 1,)."""
        return self._start_time + np.array(self._offsets + [self._duration])

    def segment_index(self, t: float) -> int:
        """Index of the segment active at absolute time ``t`` (clamped)."""
        rel = min(max(t - self._start_time, 0.0), self._duration)
        return max(0, min(bisect.bisect_right(self._offsets, rel) - 1, len(self._segments) - 1))

    def _at(self, t: float) -> tuple[list[float], list[float], list[float]]:
        rel = t - self._start_time
        if rel <= 0.0:
            p, v, a = self._segments[0].ruckig.at_time(0.0)
            return p, v, a
        if rel >= self._duration:
            last = self._segments[-1].ruckig
            p, _, _ = last.at_time(last.duration)
            return p, [0.0] * _DOF, [0.0] * _DOF
        k = bisect.bisect_right(self._offsets, rel) - 1
        seg = self._segments[k]
        return seg.ruckig.at_time(rel - seg.start_time)

    def sample(self, t: float) -> ReferenceSample:
        """Reference at absolute time ``t`` (s), clamped to the trajectory's span."""
        p, v, a = self._at(float(t))
        return ReferenceSample(t=float(t), position=np.array(p), velocity=np.array(v), acceleration=np.array(a))

    def sample_many(self, times: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Positions, velocities and accelerations at many absolute times, each (M, 4)."""
        ts = np.asarray(times, dtype=float).ravel()
        out = np.empty((3, ts.size, _DOF))
        for i, t in enumerate(ts):
            p, v, a = self._at(float(t))
            out[0, i], out[1, i], out[2, i] = p, v, a
        return out[0], out[1], out[2]

    def check_times(
        self, settings: TrajectorySettings = TrajectorySettings(), t_from: float | None = None
    ) -> FloatArray:
        """Sample times for a collision re-check.

        They are spaced so no two samples are further apart than
        ``settings.check_position_step`` (m) or ``check_yaw_step`` (rad) at the limits.
        """
        t0 = self._start_time if t_from is None else min(max(t_from, self._start_time), self.end_time)
        speed = float(np.linalg.norm(self._limits.velocity[:3]))
        dt = min(settings.check_position_step / speed, settings.check_yaw_step / float(self._limits.velocity[3]))
        count = max(1, math.ceil((self.end_time - t0) / dt))
        return np.linspace(t0, self.end_time, count + 1)

    # --- construction -------------------------------------------------------
    @classmethod
    def from_waypoints(
        cls,
        waypoints: ArrayLike,
        limits: VehicleLimits | MotionLimits,
        start: ReferenceSample | None = None,
        start_time: float | None = None,
        settings: TrajectorySettings = TrajectorySettings(),
        stop_at: ArrayLike | None = None,
        brake_first: bool = False,
        speed_cap: SpeedCap | None = None,
    ) -> RuckigTrajectory:
        """Trajectory from a start state through every waypoint, ending at rest.

        Args:
            waypoints: (N, 4) ``[x, y, z, yaw]`` NED (m, rad). A first waypoint equal to
                the start position is dropped.
            limits: Per-axis velocity / acceleration / jerk limits.
            start: State to start from (for replanning with velocity continuity); at rest
                on ``waypoints[0]`` when None.
            start_time: Absolute start time (s); ``start.t`` or 0 when None.
            settings: Blending settings.
            stop_at: Optional (nodes,) bools forcing a stop at a node (node 0 is the start,
                node i the i-th kept waypoint); used by the corner fallback.
            brake_first: Brake the start state to rest before the first segment (then
                every segment starts at rest on a straight line).
            speed_cap: Largest speed along each segment (e.g. from the free distance
                ahead); its translation velocity limits are scaled down to it, and the
                pass-through velocities at its ends to the smaller limits of both sides.

        Returns:
            The trajectory.

        Raises:
            TrajectoryError: on malformed input or when ruckig fails on a segment.
        """
        lim = MotionLimits.from_config(limits)
        pts = _as_waypoints(waypoints)
        if start is None:
            state = (pts[0].copy(), np.zeros(_DOF), np.zeros(_DOF))
            t_start = 0.0 if start_time is None else float(start_time)
        else:
            state = (
                _as_vec4(start.position, "start.position"),
                _as_vec4(start.velocity, "start.velocity"),
                _as_vec4(start.acceleration, "start.acceleration"),
            )
            t_start = float(start.t) if start_time is None else float(start_time)
        segments: list[_RuckigSegment] = []
        braked = False
        if brake_first and (np.any(state[1] != 0.0) or np.any(state[2] != 0.0)):
            brake = _brake_segment(state, lim)
            segments.append(brake)
            p, _, _ = brake.at_time(brake.duration)
            state = (np.array(p), np.zeros(_DOF), np.zeros(_DOF))
            braked = True
        nodes = _unwrapped_nodes(state[0], pts, settings.duplicate_tolerance)
        n = len(nodes)
        stopped = np.zeros(n, dtype=bool)
        stopped[-1] = True
        if stop_at is not None:
            forced = np.asarray(stop_at, dtype=bool).ravel()
            if forced.size != n:
                raise TrajectoryError(f"stop_at: expected {n} flags (one per node), got {forced.size}")
            stopped |= forced
        velocities = _pass_through_velocities(nodes, lim, settings.blend, stopped)
        seg_limits = [lim] * n
        if speed_cap is not None:
            entry = [state[1]] + list(velocities[1:])
            for k in range(1, n):
                straight = _along(entry[k - 1], nodes[k - 1], nodes[k]) and _along(
                    velocities[k], nodes[k - 1], nodes[k]
                )
                seg_limits[k] = _capped(lim, nodes[k - 1], nodes[k], speed_cap(nodes[k - 1], nodes[k], lim), straight)
            for k in range(1, n - 1):
                bound = (1.0 - 1e-6) * np.minimum(seg_limits[k].velocity, seg_limits[k + 1].velocity)
                over = float(np.max(np.abs(velocities[k]) / bound))
                if over > 1.0:
                    velocities[k] = velocities[k] / over
        velocities[0] = state[1]
        at_rest = not (np.any(state[1] != 0.0) or np.any(state[2] != 0.0))
        stopped[0] = at_rest
        current = (nodes[0], state[1], state[2])
        otg = Ruckig(_DOF)
        for k in range(1, n):
            seg = _segment(otg, current, nodes[k], velocities[k], seg_limits[k])
            segments.append(seg)
            p, v, a = seg.at_time(seg.duration)
            current = (np.array(p), np.array(v), np.array(a))
        if not segments:  # start already on the only waypoint: hold there
            seg = (
                _segment(otg, current, nodes[0], np.zeros(_DOF), lim)
                if not at_rest
                else _hold_segment(otg, nodes[0], lim)
            )
            segments.append(seg)
        return cls(segments, t_start, lim, nodes, velocities, stopped, braked)


def _along(velocity: FloatArray, a: FloatArray, b: FloatArray) -> bool:
    """True when ``velocity`` (4,) is zero or parallel to the translation ``a`` -> ``b`` (a straight segment)."""
    v = np.asarray(velocity, dtype=float)[:3]
    d = b[:3] - a[:3]
    nv, nd = float(np.linalg.norm(v)), float(np.linalg.norm(d))
    return nv < 1e-9 or (nd > 1e-9 and float(np.linalg.norm(np.cross(v, d))) <= 1e-6 * nv * nd and float(v @ d) > 0)


def _capped(lim: MotionLimits, a: FloatArray, b: FloatArray, cap: float, straight: bool) -> MotionLimits:
    """``lim`` with the translation velocities scaled so the speed along ``a`` -> ``b`` is at most ``cap`` (m/s).

    A straight (phase-synchronised) segment moves along the line, so its speed is the
    line's; a blended one may leave it, so the whole velocity vector is bounded.
    """
    step = np.abs(b[:3] - a[:3])
    length = float(np.linalg.norm(step))
    if not math.isfinite(cap) or length < 1e-9:
        return lim
    u = step / length
    moving = u > 1e-9
    if straight:
        line_speed = float(np.min(lim.velocity[:3][moving] / u[moving]))
    else:
        line_speed = float(np.linalg.norm(lim.velocity[:3]))
    if cap >= line_speed:
        return lim
    velocity = lim.velocity.copy()
    velocity[:3] *= max(cap, 1e-3) / line_speed
    return MotionLimits(velocity, lim.acceleration, lim.jerk)


def _as_vec4(value: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=float).ravel()
    if arr.shape != (_DOF,) or not np.all(np.isfinite(arr)):
        raise TrajectoryError(f"{name}: expected 4 finite numbers [x, y, z, yaw], got {value!r}")
    return arr


def _as_waypoints(waypoints: ArrayLike) -> FloatArray:
    pts = np.asarray(waypoints, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != _DOF or pts.shape[0] < 1:
        raise TrajectoryError(
            f"waypoints: expected an (N, 4) array of [x, y, z, yaw] with N >= 1, got shape {pts.shape}"
        )
    if not np.all(np.isfinite(pts)):
        raise TrajectoryError("waypoints: expected finite numbers, got NaN or inf")
    return pts


def _unwrapped_nodes(start: FloatArray, pts: FloatArray, tol: float) -> FloatArray:
    """Start followed by the waypoints, yaw unwrapped (shortest turns), duplicates merged."""
    nodes = [start.copy()]
    for p in pts:
        q = p.copy()
        q[3] = nodes[-1][3] + float(wrap_angle(q[3] - nodes[-1][3]))
        if np.max(np.abs(q - nodes[-1])) > tol:
            nodes.append(q)
    return np.array(nodes)


def _pass_through_velocities(
    nodes: FloatArray, lim: MotionLimits, blend: float, stopped: NDArray[np.bool_]
) -> FloatArray:
    """Blended velocity at every node (zero at stopped nodes and the end)."""
    n = len(nodes)
    vel = np.zeros((n, _DOF))
    if n < 3 or blend == 0.0:
        return vel
    disp = np.diff(nodes, axis=0)
    cruise = np.zeros_like(disp)
    for k, d in enumerate(disp):
        moving = np.abs(d) > 0
        if not np.any(moving):
            continue
        # Time at the velocity limit of the slowest axis; every axis shares it.
        t_lim = np.max(np.abs(d[moving]) / lim.velocity[moving])
        v = d / t_lim
        # Speed reachable (and lost again) within the segment: about sqrt(a * d) per axis.
        reach = np.sqrt(lim.acceleration[moving] * np.abs(d[moving]))
        scale = min(1.0, float(np.min(reach / np.abs(v[moving]))))
        cruise[k] = v * scale
    for i in range(1, n - 1):
        if stopped[i]:
            continue
        a, b = cruise[i - 1], cruise[i]
        same = np.sign(a) == np.sign(b)
        v = np.where(same, np.sign(a) * np.minimum(np.abs(a), np.abs(b)), 0.0)
        da, db = disp[i - 1, :3], disp[i, :3]
        na, nb = np.linalg.norm(da), np.linalg.norm(db)
        turn = 1.0 if na == 0 or nb == 0 else 0.5 * (1.0 + float(da @ db) / (na * nb))
        vel[i] = blend * turn * v
    return vel


def _input(lim: MotionLimits) -> InputParameter:
    inp = InputParameter(_DOF)
    inp.max_velocity = lim.velocity.tolist()
    inp.max_acceleration = lim.acceleration.tolist()
    inp.max_jerk = lim.jerk.tolist()
    # Phase synchronisation keeps rest-to-rest segments on the straight line; ruckig
    # falls back to time synchronisation where that is impossible.
    inp.synchronization = Synchronization.Phase
    return inp


def _calculate(otg: Ruckig, inp: InputParameter) -> _RuckigSegment:
    seg = _RuckigSegment(_DOF)
    try:
        result = otg.calculate(inp, seg)
    except RuckigError as exc:
        raise TrajectoryError(f"ruckig rejected a segment: {str(exc).strip()}") from None
    if result not in (Result.Working, Result.Finished):
        raise TrajectoryError(
            f"ruckig could not compute a segment ({result}) from "
            f"{list(inp.current_position)} to {list(inp.target_position)}"
        )
    return seg


def _segment(
    otg: Ruckig,
    state: tuple[FloatArray, FloatArray, FloatArray],
    target: FloatArray,
    target_velocity: FloatArray,
    lim: MotionLimits,
) -> _RuckigSegment:
    inp = _input(lim)
    inp.current_position = state[0].tolist()
    inp.current_velocity = state[1].tolist()
    inp.current_acceleration = state[2].tolist()
    inp.target_position = target.tolist()
    inp.target_velocity = target_velocity.tolist()
    return _calculate(otg, inp)


def _hold_segment(otg: Ruckig, position: FloatArray, lim: MotionLimits) -> _RuckigSegment:
    inp = _input(lim)
    inp.current_position = position.tolist()
    inp.target_position = position.tolist()
    return _calculate(otg, inp)


def _brake_segment(state: tuple[FloatArray, FloatArray, FloatArray], lim: MotionLimits) -> _RuckigSegment:
    inp = _input(lim)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position = state[0].tolist()
    inp.current_velocity = state[1].tolist()
    inp.current_acceleration = state[2].tolist()
    inp.target_velocity = [0.0] * _DOF
    inp.target_acceleration = [0.0] * _DOF
    return _calculate(Ruckig(_DOF), inp)


def brake_trajectory(start: ReferenceSample, limits: VehicleLimits | MotionLimits) -> RuckigTrajectory:
    """Fastest jerk-limited stop from ``start`` (then hold): the safe-stop manoeuvre.

    Args:
        start: Current reference state; the trajectory starts at ``start.t``.
        limits: Per-axis limits.

    Returns:
        A trajectory that ends at rest and holds.
    """
    lim = MotionLimits.from_config(limits)
    state = (
        _as_vec4(start.position, "start.position"),
        _as_vec4(start.velocity, "start.velocity"),
        _as_vec4(start.acceleration, "start.acceleration"),
    )
    seg = _brake_segment(state, lim)
    p, _, _ = seg.at_time(seg.duration)
    nodes = np.array([state[0], p])
    return RuckigTrajectory(
        [seg], float(start.t), lim, nodes, np.array([state[1], np.zeros(_DOF)]), np.array([False, True]), braked=True
    )
