"""Look where you go, at a speed from which you can stop within what you see.

Two rules for motion near space the sensors have not cleared, applied by
:class:`merrow.planner.replanning.SafeMotion` to every trajectory it builds:

* **Facing.** A path piece whose swept vehicle box (margin included) meets a voxel
  no sensor has seen is flown facing its horizontal direction of travel (the
  forward camera then sees where the vehicle goes); the path turns on the spot
  before the piece and to the goal heading at the end. Pieces through known-free
  water keep their headings (sideways or backwards motion is allowed only there).
  "Facing" allows ``facing_tolerance`` between heading and travel, well inside the
  camera's field of view, so a piece turns no further than it must.
  No heading helps a vertical move: a camera on a tilt servo is pitched towards it
  (:mod:`merrow.planner.camera_aim`), and its speed is capped like any other (below),
  so a climb into water the camera has not cleared is flown at ``min_speed``.
* **Speed cap.** Each trajectory segment's speed is capped so that the stopping
  distance (latency times speed plus the jerk-limited braking distance of the
  trajectory limits along the segment) stays inside the sensed free distance ahead:
  the distance along the direction of travel from the vehicle's box to the first
  voxel of the map it must keep clear of, found by rays through the map's dense view
  along the lines the box sweeps (a grid over its silhouette, from where each line
  leaves the box): the same rule as the collision checks, unknown voxels beyond the
  unknown clearance, occupied ones beyond the margin.

``min_speed`` is a floor so that a vehicle surrounded by unseen water still moves:
its stopping distance is a few centimetres, well inside the margin.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from merrow import checks
from merrow.control.trajectory import MotionLimits
from merrow.frames import FloatArray, wrap_angle
from merrow.mapping.dense_view import DenseView, VoxelState

__all__ = ["LookaheadSettings", "Lookahead", "braking_distance", "stopping_distance"]


@dataclass(frozen=True)
class LookaheadSettings:
    """Facing and speed-cap rules near unseen space.

    Attributes:
        enabled: Apply the rules (False flies the planner's headings at full speed).
        latency: Control and sensing latency (s) counted in the stopping distance: the
            vehicle keeps its speed this long before it starts braking.
        min_speed: Least speed cap (m/s) of a segment, so the vehicle still moves where
            nothing ahead has been seen (its stopping distance stays inside the margin).
        min_facing_piece: Horizontal length (m) from which a piece into unseen space is
            turned to face its direction of travel (shorter ones keep their headings).
        facing_tolerance: Largest angle (rad) between the heading and the horizontal
            direction of travel on a piece into unseen space: the direction stays this
            far inside the camera's horizontal field of view, and the heading within
            it closest to the planned one needs the least turning. Must be below half
            the camera's horizontal field of view (the engine checks it).
    """

    enabled: bool = True
    latency: float = 0.5
    min_speed: float = 0.1
    min_facing_piece: float = 0.3
    facing_tolerance: float = 0.35

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.non_negative(self, "latency", "min_facing_piece", "facing_tolerance")
        checks.positive(self, "min_speed")
        if self.facing_tolerance >= 0.5 * math.pi:
            raise ValueError(f"facing_tolerance: expected below pi/2 rad, got {self.facing_tolerance!r}")


def braking_distance(speed: float, acceleration: float, jerk: float) -> float:
    """Distance (m) of the jerk-limited stop from ``speed`` (m/s) at zero acceleration."""
    v = max(0.0, float(speed))
    if v == 0.0:
        return 0.0
    if v >= acceleration**2 / jerk:
        return v * v / (2.0 * acceleration) + v * acceleration / (2.0 * jerk)
    return v * math.sqrt(v / jerk)  # the deceleration never reaches its limit


def stopping_distance(speed: float, acceleration: float, jerk: float, latency: float) -> float:
    """Latency travel plus the jerk-limited braking distance (m) from ``speed`` (m/s)."""
    return max(0.0, float(speed)) * latency + braking_distance(speed, acceleration, jerk)


def _line_limits(direction: FloatArray, limits: MotionLimits) -> tuple[float, float, float]:
    """Speed, acceleration and jerk limits (m/s...) along a unit direction (x, y, z) in phase sync."""
    u = np.abs(direction)
    moving = u > 1e-9
    return (
        float(np.min(limits.velocity[:3][moving] / u[moving])),
        float(np.min(limits.acceleration[:3][moving] / u[moving])),
        float(np.min(limits.jerk[:3][moving] / u[moving])),
    )


def _max_speed_within(distance: float, acceleration: float, jerk: float, latency: float) -> float:
    """Largest speed (m/s) whose stopping distance is at most ``distance`` (m)."""
    if distance <= 0.0:
        return 0.0
    lo, hi = 0.0, 1.0
    while stopping_distance(hi, acceleration, jerk, latency) < distance and hi < 1e3:
        hi *= 2.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if stopping_distance(mid, acceleration, jerk, latency) <= distance:
            lo = mid
        else:
            hi = mid
    return lo


def _box_exits(points: FloatArray, u: FloatArray, half: FloatArray) -> FloatArray:
    """Where lines ``points + t u`` (box frame, m) leave the box of half extents ``half``: t, or inf if they miss it."""
    t_in = np.full(len(points), -np.inf)
    t_out = np.full(len(points), np.inf)
    for axis in range(3):
        p = points[:, axis]
        if abs(u[axis]) < 1e-12:
            outside = np.abs(p) > half[axis]
            t_in[outside], t_out[outside] = np.inf, -np.inf
            continue
        t1 = (-half[axis] - p) / u[axis]
        t2 = (half[axis] - p) / u[axis]
        t_in = np.maximum(t_in, np.minimum(t1, t2))
        t_out = np.minimum(t_out, np.maximum(t1, t2))
    return np.where(t_in <= t_out, t_out, np.inf)


class Lookahead:
    """The facing and speed-cap rules over a live map.

    Args:
        view: The map's dense view (read at every call, so it follows the map).
        vehicle_size: Vehicle box ``[length, width, height]`` (m).
        margin: Returns the collision margin (m) in force (it grows with the navigation error).
        settings: The rules' settings.
        unknown_clearance: Returns the clearance (m) in force against unknown voxels
            (:meth:`merrow.mapping.collision.CollisionSettings.unknown_clearance_at`);
            None keeps the full margin against them too.
        horizontal_fov: The forward camera's horizontal field of view (rad), when known:
            the facing tolerance must stay below half of it.
    """

    def __init__(
        self,
        view: DenseView,
        vehicle_size: Sequence[float] | FloatArray,
        margin: Callable[[], float],
        settings: LookaheadSettings = LookaheadSettings(),
        unknown_clearance: Callable[[], float] | None = None,
        horizontal_fov: float | None = None,
    ) -> None:
        if horizontal_fov is not None and settings.facing_tolerance >= 0.5 * horizontal_fov:
            raise ValueError(
                f"facing_tolerance: {settings.facing_tolerance:g} rad leaves the direction of travel outside "
                f"the camera's view (horizontal field of view {horizontal_fov:g} rad): expected below half of it"
            )
        self.view = view
        self.half = 0.5 * np.asarray(vehicle_size, dtype=float)
        self.margin = margin
        self.settings = settings
        self.unknown_clearance = margin if unknown_clearance is None else unknown_clearance

    # ------------------------------------------------------------------ free space
    def sweeps_seen_water(self, a: FloatArray, b: FloatArray) -> bool:
        """True when the vehicle box at any heading, plus the margin, meets no unseen voxel from ``a`` to ``b``.

        Mapped structure within the margin does not count: it has been seen, and the
        collision checks keep the box the margin away from it.
        """
        view = self.view
        res = view.resolution
        half_diagonal = float(np.hypot(self.half[0], self.half[1]))
        half = np.array([half_diagonal, half_diagonal, self.half[2]]) + self.margin()
        n = max(1, int(math.ceil(float(np.linalg.norm(b - a)) / (0.5 * res))))
        state = view.state
        shape = np.asarray(view.shape)
        for s in np.linspace(0.0, 1.0, n + 1):
            p = a + s * (b - a)
            lo = view.index_of(p - half)[0]
            hi = view.index_of(p + half)[0] + 1
            if np.any(lo < 0) or np.any(hi > shape):
                return False
            if np.any(state[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] == VoxelState.UNKNOWN):
                return False
        return True

    def free_distance(self, position: FloatArray, yaw: float, direction: FloatArray, max_range: float) -> float:
        """Sensed free distance (m) ahead of the vehicle's box along ``direction``.

        The box grown by the unknown clearance sweeps the lines through its silhouette:
        rays along each of them, on a grid no coarser than a voxel, start where the line
        leaves the grown box and stop at the first voxel that is not free; rays over the
        box grown by the margin stop at the first occupied voxel. Structure found by
        either is kept the full margin away. Lines beside the box (outside its
        silhouette) are not swept and not cast. ``inf`` when no ray stops within
        ``max_range`` (m) of the box.
        """
        u = direction / np.linalg.norm(direction)
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        body_u = rot.T @ u
        helper = np.array([0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        e1 = np.cross(u, helper)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
        margin = self.margin()
        out = math.inf
        for grow, stop_at_unknown in ((self.unknown_clearance(), True), (margin, False)):
            half = self.half + grow
            corners = rot @ (signs * half).T
            axes = []
            for e in (e1, e2):
                w = float(np.max(np.abs(e @ corners))) - 1e-6
                axes.append(np.linspace(-w, w, max(3, math.ceil(2.0 * w / self.view.resolution) + 1)))
            g1, g2 = np.meshgrid(*axes, indexing="ij")
            offsets = g1.reshape(-1, 1) * e1 + g2.reshape(-1, 1) * e2
            exits = _box_exits(offsets @ rot, body_u, half)
            swept = np.isfinite(exits)
            if not swept.any():
                continue
            origins = position + offsets[swept] + exits[swept, None] * u
            result = self.view.cast(
                origins, np.broadcast_to(u, origins.shape), max_range, stop_at_unknown=stop_at_unknown
            )
            # Structure is kept the margin away, whichever rays find it.
            extra = np.where(result.hit_state == VoxelState.OCCUPIED, max(0.0, margin - grow), 0.0)
            distance = np.where(result.hit, result.distance - extra, np.inf)
            out = min(out, float(np.min(distance)))
        return out

    def speed_cap(self, a: FloatArray, b: FloatArray, limits: MotionLimits) -> float:
        """Largest speed (m/s) on the segment ``a`` -> ``b`` (poses (4,)) that stops within the free distance.

        ``inf`` for a segment without translation, when the rules are off, or when
        nothing but free water lies within reach ahead.
        """
        step = b[:3] - a[:3]
        length = float(np.linalg.norm(step))
        if not self.settings.enabled or length < 1e-6:
            return math.inf
        u = step / length
        v_line, a_line, j_line = _line_limits(u, limits)
        latency = self.settings.latency
        reach = length + stopping_distance(v_line, a_line, j_line, latency) + self.margin() + 2.0 * self.view.resolution
        free = self.free_distance(a[:3], float(a[3]), u, reach)
        if not math.isfinite(free):
            return math.inf
        return max(self.settings.min_speed, _max_speed_within(free, a_line, j_line, latency))

    # ------------------------------------------------------------------ facing
    def face_travel(self, waypoints: FloatArray) -> FloatArray:
        """The path with a turn to face the direction of travel before every piece into unseen space.

        The goal heading is restored at the end. Returns ``waypoints`` itself when no
        piece needs turning.
        """
        if not self.settings.enabled or len(waypoints) < 2:
            return waypoints
        w = np.asarray(waypoints, dtype=float)
        yaw = float(w[0, 3])
        nodes = [w[0].copy()]
        turned = False
        for k in range(1, len(w)):
            a, b = w[k - 1], w[k]
            step = b[:3] - a[:3]
            horizontal = float(np.linalg.norm(step[:2]))
            if horizontal >= self.settings.min_facing_piece and not self.sweeps_seen_water(a[:3], b[:3]):
                facing = _facing_heading(math.atan2(step[1], step[0]), yaw, float(b[3]), self.settings.facing_tolerance)
                if abs(float(wrap_angle(facing - yaw))) > 1e-3:
                    yaw += float(wrap_angle(facing - yaw))
                    nodes.append(np.array([*a[:3], yaw]))
                    turned = True
                nodes.append(np.array([*b[:3], yaw]))
            else:
                yaw = yaw + float(wrap_angle(b[3] - yaw))
                nodes.append(np.array([*b[:3], yaw]))
        if not turned:
            return waypoints
        goal_yaw = yaw + float(wrap_angle(w[-1, 3] - yaw))
        if abs(goal_yaw - yaw) > 1e-9:
            nodes.append(np.array([*w[-1, :3], goal_yaw]))
        out = [nodes[0]] + [n for prev, n in zip(nodes, nodes[1:], strict=False) if not np.allclose(prev, n)]
        return np.array(out)


def _facing_heading(travel: float, current: float, planned: float, tolerance: float) -> float:
    """The heading (rad) within ``tolerance`` of ``travel`` that turns least from ``current`` to ``planned``."""

    def clamp(heading: float) -> float:
        return travel + float(np.clip(wrap_angle(heading - travel), -tolerance, tolerance))

    options = (clamp(current), clamp(planned), travel - tolerance, travel + tolerance)
    return min(
        options,
        key=lambda h: abs(float(wrap_angle(h - current))) + abs(float(wrap_angle(planned - h))),
    )


def segment_capper(lookahead: Lookahead | None) -> Callable[[FloatArray, FloatArray, MotionLimits], float] | None:
    """The per-segment speed cap :func:`merrow.control.checked_trajectory.build_checked_trajectory` takes, or None."""
    if lookahead is None or not lookahead.settings.enabled:
        return None
    return lookahead.speed_cap
