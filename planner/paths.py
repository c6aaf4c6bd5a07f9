"""Collision-free paths over (x, y, z, yaw) with OMPL RRT* (InformedRRT*, BIT* optional).

The planning space is R^4: ``[x, y, z, s * yaw]`` with ``s = PlannerSettings.yaw_scale``
(m per rad), because OMPL's informed planners need a real vector space and the
path-length metric then weighs a turn against a translation. Yaw is planned unwrapped
around the start yaw (the goal yaw is moved to the shortest turn); the returned
waypoints keep it continuous and no two consecutive waypoints turn by pi or more, so
a trajectory taking the shortest turn between them follows the validated motion.

Validity of a state: the vehicle centre lies inside the exploration bounds and the
depth limits (these are box constraints, so they are the bounds of the state space
and every straight motion between valid states respects them), and the vehicle box
grown by the margin does not hit the collision world. Motions are checked on the
collision world's swept samples (``CollisionWorld.motion_samples``), in bisection
order and in batches, so a blocked motion is usually rejected after a few queries.

:meth:`PathPlanner.plan` never raises for a planning problem: a start or goal that
is invalid, an unreachable goal, a timeout or an error inside OMPL all come back as
a :class:`PathResult` whose :class:`PathStatus` says why; bad *input* (wrong shape,
NaN) raises ``ValueError``. OMPL's random generator is seeded from
``PlannerSettings.seed`` before each plan; with ``stop_at_first_solution`` or
``max_iterations`` a plan is reproducible, with a pure time budget (the one
wall-clock input) the number of iterations and hence the result may vary.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from merrow.frames import FloatArray, wrap_angle
from merrow.planner.path_types import PathResult, PathStatus, PlannerSettings, PlanningWorld
from merrow.types import Bounds

logger = logging.getLogger(__name__)

__all__ = ["PathPlanner", "split_long_turns"]

_MAX_TURN = 0.95 * math.pi  # largest yaw change of one swept check or waypoint step (rad)


_ESCAPE_DIRECTIONS = np.array(
    [[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)], dtype=float
)
_ESCAPE_DIRECTIONS /= np.linalg.norm(_ESCAPE_DIRECTIONS, axis=1, keepdims=True)


def _as_pose(value: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=float).ravel()
    if arr.shape != (4,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected 4 finite numbers [x, y, z, yaw] (NED m, rad), got {value!r}")
    return arr


def _bisection_order(n: int) -> NDArray[np.int64]:
    """Indices 0..n-1: both ends, then ever finer midpoints (finds a blockage early)."""
    if n <= 2:
        return np.arange(n)
    order = [0, n - 1]
    seen = {0, n - 1}
    spans = [(0, n - 1)]
    while spans:
        nxt: list[tuple[int, int]] = []
        for lo, hi in spans:
            if hi - lo < 2:
                continue
            mid = (lo + hi) // 2
            if mid not in seen:
                seen.add(mid)
                order.append(mid)
            nxt.extend(((lo, mid), (mid, hi)))
        spans = nxt
    return np.array(order)


class PlanCounters:
    """Checks made for one plan and errors raised inside OMPL's callbacks."""

    def __init__(self) -> None:
        self.states = 0
        self.motions = 0
        self.poses = 0
        self.errors: list[str] = []


class PathPlanner:
    """OMPL planner over the collision world, exploration bounds and depth limits.

    Args:
        world: The collision world (``mapping.collision.CollisionWorld``): vehicle box
            plus margin against the map.
        bounds_min: Lowest corner ``[x, y, z]`` of the exploration volume, NED (m).
        bounds_max: Highest corner ``[x, y, z]`` (m).
        settings: Planner settings.
        seabed_depth: Depth of the flat seabed (m) for the seabed clearance, or None.
        occupied_world: Optional world of occupied voxels only (unknown passable), used
            to tell :attr:`PathStatus.GOAL_IN_UNKNOWN` from ``GOAL_IN_COLLISION`` when
            ``world`` cannot tell them itself (a ``CollisionWorld`` built from a map can:
            its ``hits_occupied``).

    Attributes:
        bounds_min: Lowest corner of the volume the vehicle centre may use (bounds and
            depth limits combined), NED (m).
        bounds_max: Highest corner (m).
    """

    def __init__(
        self,
        world: PlanningWorld,
        bounds_min: ArrayLike,
        bounds_max: ArrayLike,
        settings: PlannerSettings = PlannerSettings(),
        seabed_depth: float | None = None,
        occupied_world: PlanningWorld | None = None,
    ) -> None:
        lo = np.asarray(bounds_min, dtype=float).ravel().copy()
        hi = np.asarray(bounds_max, dtype=float).ravel().copy()
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"bounds: expected two [x, y, z] corners (NED m), got {bounds_min!r} and {bounds_max!r}")
        d = settings.depth
        lo[2] = max(lo[2], d.min_depth)
        if seabed_depth is not None:
            hi[2] = min(hi[2], float(seabed_depth) - d.seabed_clearance)
        if d.max_depth is not None:
            hi[2] = min(hi[2], d.max_depth)
        if np.any(lo >= hi):
            raise ValueError(
                f"bounds: no volume left after the depth limits ({d}, seabed "
                f"{seabed_depth}): min {lo.tolist()} max {hi.tolist()}"
            )
        self.world = world
        self.occupied_world = occupied_world
        self._padded: tuple[PlanningWorld, PlanningWorld] | None = None
        self.settings = settings
        self.bounds_min = lo
        self.bounds_max = hi
        self.seabed_depth = seabed_depth

    @classmethod
    def from_bounds(
        cls,
        world: PlanningWorld,
        bounds: Bounds,
        settings: PlannerSettings = PlannerSettings(),
        seabed_depth: float | None = None,
        occupied_world: PlanningWorld | None = None,
    ) -> PathPlanner:
        """Planner on an exploration volume and, when known, the seabed depth (m)."""
        return cls(world, bounds.min, bounds.max, settings, seabed_depth, occupied_world)

    # ------------------------------------------------------------------ checks
    @property
    def planning_world(self) -> PlanningWorld:
        """The world the planner checks against: ``world`` with the margin grown by ``settings.planning_padding``.

        It shares the obstacles of ``world``, so it follows every rebuild.

        Needs a ``CollisionWorld`` (obstacle voxels, resolution, vehicle size, settings);
        any other world is used as it is.
        """
        from merrow.mapping.collision import CollisionWorld

        pad = self.settings.planning_padding
        w = self.world
        if pad <= 0 or not isinstance(w, CollisionWorld):
            return w
        if self._padded is None or self._padded[1] is not w:
            self._padded = (w.with_margin(w.settings.margin + pad), w)
        return self._padded[0]

    def in_bounds(self, position: ArrayLike) -> bool:
        """True when ``position`` (NED, m) lies inside the bounds and depth limits."""
        p = np.asarray(position, dtype=float)
        return bool(np.all(p >= self.bounds_min) and np.all(p <= self.bounds_max))

    def in_collision_batch(self, positions: ArrayLike, yaws: ArrayLike) -> NDArray[np.bool_]:
        """True where a pose is invalid: out of bounds / depth limits or in collision.

        This makes the planner a :class:`merrow.control.trajectory.CollisionChecker`
        that re-checks sampled trajectories with the same rules as the plan.

        Args:
            positions: (N, 3) positions, NED (m).
            yaws: (N,) yaws (rad).
        """
        p = np.asarray(positions, dtype=float).reshape(-1, 3)
        y = np.broadcast_to(np.asarray(yaws, dtype=float), (len(p),))
        out = np.any(p < self.bounds_min - 1e-9, axis=1) | np.any(p > self.bounds_max + 1e-9, axis=1)
        inside = ~out
        if np.any(inside):
            out[inside] = np.asarray(self.world.in_collision_batch(p[inside], y[inside]), dtype=bool)
        return out

    def is_valid(self, pose: ArrayLike) -> bool:
        """True when the pose ``[x, y, z, yaw]`` is inside the limits and collision-free."""
        q = _as_pose(pose, "pose")
        return self.in_bounds(q[:3]) and not self.planning_world.in_collision(q[:3], float(q[3]))

    def _interpolation_spacing(self) -> float:
        step = getattr(self.world, "swept_step", 0.15)
        return max(0.3, 3.0 * float(step))

    def _motion_invalid(
        self, a: FloatArray, ya: float, b: FloatArray, yb: float, counters: PlanCounters | None = None
    ) -> bool:
        turn = yb - ya
        pieces = int(math.ceil(abs(turn) / _MAX_TURN - 1e-12))
        if pieces > 1:
            # The world's swept samples take the shortest turn; the planner's linear yaw
            # may turn further, so check it in pieces that each turn less than pi.
            f = np.linspace(0.0, 1.0, pieces + 1)
            pts = a + f[:, None] * (b - a)
            ys = ya + f * turn
            return any(
                self._motion_invalid(pts[i], float(ys[i]), pts[i + 1], float(ys[i + 1]), counters)
                for i in range(pieces)
            )
        world = self.planning_world
        positions, yaws = world.motion_samples(a, ya, b, yb)
        n = len(yaws)
        order = _bisection_order(n)
        done = 0
        chunk = 4
        while done < n:
            idx = order[done : done + chunk]
            if counters is not None:
                counters.poses += len(idx)
            if np.any(world.in_collision_batch(positions[idx], yaws[idx])):
                return True
            done += chunk
            chunk *= 4
        return False

    def motion_valid(self, start: ArrayLike, end: ArrayLike) -> bool:
        """True when the straight motion between two poses (4,) is valid.

        The check is swept, with the yaw interpolated linearly between the given values.
        """
        a = _as_pose(start, "start")
        b = _as_pose(end, "end")
        if not (self.in_bounds(a[:3]) and self.in_bounds(b[:3])):
            return False
        return not self._motion_invalid(a[:3], float(a[3]), b[:3], float(b[3]))

    def path_valid(self, waypoints: ArrayLike) -> bool:
        """True when every straight piece of the path (N, 4) is valid."""
        w = np.asarray(waypoints, dtype=float).reshape(-1, 4)
        if len(w) == 0:
            return False
        if len(w) == 1:
            return self.is_valid(w[0])
        return all(self.motion_valid(w[i], w[i + 1]) for i in range(len(w) - 1))

    def _goal_problem(self, goal: FloatArray) -> PathStatus | None:
        """Why a goal pose cannot be flown to: out of bounds, in collision, in unknown space; None if valid."""
        if not self.in_bounds(goal[:3]):
            return PathStatus.GOAL_OUT_OF_BOUNDS
        world = self.planning_world
        if world.in_collision(goal[:3], float(goal[3])):
            hits_occupied = getattr(world, "hits_occupied", None)  # optional part of a PlanningWorld
            structure = hits_occupied(goal[:3], float(goal[3])) if hits_occupied is not None else None
            if structure is None and self.occupied_world is not None:
                structure = self.occupied_world.in_collision(goal[:3], float(goal[3]))
            return PathStatus.GOAL_IN_UNKNOWN if structure is False else PathStatus.GOAL_IN_COLLISION
        return None

    def edge_goal(self, start: ArrayLike, goal: ArrayLike) -> FloatArray | None:
        """The edge of the known-free space on the way to a goal in unknown space.

        The last valid pose, walking from ``goal`` back along the straight line to
        ``start`` in steps of ``settings.alternative_goal_step``, that the start is not
        cut off from; it faces the goal (into the unknown), so a forward camera clears
        what lies ahead on arrival. None when no such pose lies farther than one step
        from the start.

        Args:
            start: ``[x, y, z, yaw]`` NED (m, rad).
            goal: ``[x, y, z, yaw]`` NED (m, rad).
        """
        s = _as_pose(start, "start")
        g = _as_pose(goal, "goal")
        g[:3] = np.clip(g[:3], self.bounds_min, self.bounds_max)
        line = g[:3] - s[:3]
        length = float(np.linalg.norm(line))
        step = self.settings.alternative_goal_step
        if length <= step:
            return None
        n = int(length / step)
        fractions = 1.0 - np.arange(n) * step / length  # from the goal back towards the start
        points = s[:3] + fractions[:, None] * line
        horizontal = float(np.hypot(line[0], line[1]))
        yaw = math.atan2(line[1], line[0]) if horizontal > 1e-6 else float(g[3])
        yaw = float(s[3] + wrap_angle(yaw - s[3]))
        yaws = np.full(len(points), yaw)
        invalid = self.in_collision_batch(points, yaws) | np.asarray(
            self.planning_world.in_collision_batch(points, yaws), dtype=bool
        )
        reachable = getattr(self.world, "reachable", None)
        if reachable is not None:
            invalid |= ~np.asarray(reachable(points, s[:3]), dtype=bool)
        valid = np.flatnonzero(~invalid)
        if len(valid) == 0:
            return None
        p = points[int(valid[0])]
        return np.array([p[0], p[1], p[2], yaw])

    def _facing_travel(self, result: PathResult) -> PathResult:
        """On long paths, turn to face each piece's direction of travel before flying it.

        At the end the path turns to the goal's heading; the turned path is kept only when
        it is valid.
        """
        reach = self.settings.face_travel_distance
        if reach <= 0 or not result.solved or result.length_xyz < reach:
            return result
        w = result.waypoints
        yaw = float(w[0, 3])
        nodes = [w[0]]
        for k in range(1, len(w)):
            step = w[k, :3] - w[k - 1, :3]
            if np.linalg.norm(step[:2]) > 0.5:
                yaw += float(wrap_angle(math.atan2(step[1], step[0]) - yaw))
                nodes.append(np.array([*w[k - 1, :3], yaw]))
            nodes.append(np.array([*w[k, :3], yaw]))
        goal_yaw = float(w[-1, 3])
        nodes.append(np.array([*w[-1, :3], goal_yaw]))
        turned = [nodes[0]] + [n for prev, n in zip(nodes, nodes[1:], strict=False) if not np.allclose(prev, n)]
        waypoints = split_long_turns(np.array(turned))
        if not self.path_valid(waypoints):
            return result
        return dataclasses.replace(
            result, waypoints=waypoints, message=f"{result.message}; facing the direction of travel"
        )

    def _escape(self, start: FloatArray) -> FloatArray | None:
        """Nearest valid pose within ``settings.start_escape_distance`` of a start inside the margin.

        The start must be clear of the obstacles themselves; the pose keeps its heading and
        is searched on shells of growing radius. None when there is none.
        """
        reach = self.settings.start_escape_distance
        if reach <= 0 or self.world.clearance(start[:3], float(start[3])) <= 0.0:
            return None  # touching an obstacle is not a margin intrusion to back out of
        step = 0.1
        directions = _ESCAPE_DIRECTIONS
        for radius in np.arange(step, reach + 1e-9, step):
            candidates = start[:3] + radius * directions
            inside = np.all((candidates >= self.bounds_min) & (candidates <= self.bounds_max), axis=1)
            invalid = ~inside | np.asarray(
                self.planning_world.in_collision_batch(candidates, np.full(len(candidates), start[3])), dtype=bool
            )
            if not invalid.all():
                best = candidates[int(np.flatnonzero(~invalid)[0])]
                return np.array([best[0], best[1], best[2], start[3]])
        return None

    def alternative_goal(self, goal: ArrayLike) -> FloatArray | None:
        """Nearest valid pose behind ``goal`` along its viewing direction (same yaw).

        The vehicle looks along its yaw (the camera's x axis); stepping back along it
        keeps the viewed spot in sight from further away. A goal outside the bounds is
        first clamped into them.

        Args:
            goal: ``[x, y, z, yaw]`` NED (m, rad).

        Returns:
            The pose (4,), or None when nothing valid lies within
            ``settings.alternative_goal_max_distance``.
        """
        g = _as_pose(goal, "goal")
        g[:3] = np.clip(g[:3], self.bounds_min, self.bounds_max)
        back = -np.array([math.cos(g[3]), math.sin(g[3]), 0.0])
        step = self.settings.alternative_goal_step
        for k in range(int(self.settings.alternative_goal_max_distance / step + 1e-9) + 1):
            p = g[:3] + k * step * back
            if not self.in_bounds(p):
                break
            if not self.planning_world.in_collision(p, float(g[3])):
                return np.array([p[0], p[1], p[2], g[3]])
        return None

    # ------------------------------------------------------------------ planning
    def plan(
        self, start: ArrayLike, goal: ArrayLike, time_budget: float | None = None, *, to_known_edge: bool = False
    ) -> PathResult:
        """Plan a path from ``start`` to ``goal`` through known-free space.

        Args:
            start: ``[x, y, z, yaw]`` NED (m, rad).
            goal: ``[x, y, z, yaw]`` NED (m, rad); the vehicle looks along ``yaw``.
            time_budget: Planning budget (s); ``settings.time_budget`` when None.
            to_known_edge: For a goal in unknown space, plan to the edge of the
                known-free space towards it instead (:meth:`edge_goal`, facing into the
                unknown); the result then says so in ``planned_goal``. False refuses such
                a goal with :attr:`PathStatus.GOAL_IN_UNKNOWN`.

        Returns:
            The result; planning failures come back typed (see :class:`PathStatus`).

        Raises:
            ValueError: when ``start`` / ``goal`` are not 4 finite numbers or the budget
                is not > 0.
        """
        s = _as_pose(start, "start")
        g = _as_pose(goal, "goal")
        budget = self.settings.time_budget if time_budget is None else float(time_budget)
        if not (math.isfinite(budget) and budget > 0):
            raise ValueError(f"time_budget: expected a number > 0 (s), got {time_budget!r}")
        name = self.settings.planner
        g[3] = s[3] + float(wrap_angle(g[3] - s[3]))  # shortest turn, continuous yaw
        empty = np.zeros((0, 4))
        if not self.in_bounds(s[:3]):
            return PathResult(
                PathStatus.START_INVALID,
                empty,
                planner=name,
                message=f"start {s[:3].tolist()} is outside the bounds / depth limits "
                f"{self.bounds_min.tolist()}..{self.bounds_max.tolist()}",
            )
        if self.planning_world.in_collision(s[:3], float(s[3])):
            where = (
                "in collision at the margin"
                if self.world.in_collision(s[:3], float(s[3]))
                else "within the planning padding of an obstacle"
            )
            escape = self._escape(s)
            if escape is None:
                return PathResult(
                    PathStatus.START_INVALID, empty, planner=name, message=f"start {s.tolist()} is {where}"
                )
            # Back out to the nearest valid pose first (as a vehicle nudged into the
            # margin by a disturbance would), then plan from there.
            result = self.plan(escape, g, time_budget, to_known_edge=to_known_edge)
            if not result.solved:
                return result
            waypoints = np.vstack([s, result.waypoints])
            return dataclasses.replace(
                result,
                waypoints=waypoints,
                backed_out=True,
                length_xyz=result.length_xyz + float(np.linalg.norm(escape[:3] - s[:3])),
                message=f"start {where}: backed out {np.linalg.norm(escape[:3] - s[:3]):.2f} m; {result.message}",
            )
        problem = self._goal_problem(g)
        if problem is PathStatus.GOAL_IN_UNKNOWN:
            edge = self.edge_goal(s, g)
            if to_known_edge and edge is not None:
                result = self.plan(s, edge, time_budget)
                return dataclasses.replace(
                    result,
                    planned_goal=edge if result.solved else None,
                    message=f"goal {np.round(g, 3).tolist()} in unknown space: to the edge of the known-free space "
                    f"{np.round(edge, 3).tolist()}; {result.message}",
                )
            text = f"goal {g.tolist()}: {problem.value} (not cleared by any sensor)" + (
                "" if edge is None else f"; edge of the known-free space {np.round(edge, 3).tolist()}"
            )
            return PathResult(problem, empty, alternative_goal=edge, planner=name, message=text)
        if problem is not None:
            alt = self.alternative_goal(g)
            text = f"goal {g.tolist()}: {problem.value}" + (
                "" if alt is None else f"; valid alternative {np.round(alt, 3).tolist()}"
            )
            return PathResult(problem, empty, alternative_goal=alt, planner=name, message=text)
        reachable = getattr(self.world, "reachable", None)  # optional part of a PlanningWorld
        if reachable is not None and not bool(reachable(g[None, :3], s[:3])[0]):
            return PathResult(
                PathStatus.GOAL_UNREACHABLE,
                empty,
                planner=name,
                message=f"goal {np.round(g, 3).tolist()}: cut off from the "
                "start by obstacles (e.g. inside a structure)",
            )
        if np.allclose(s, g):
            return PathResult(
                PathStatus.SOLVED,
                np.array([s, g]),
                0.0,
                0.0,
                goal_distance=0.0,
                planner=name,
                message="start equals goal",
            )
        if self.settings.try_direct and self.motion_valid(s, g):
            # The straight motion is the shortest path there is: no search needed.
            waypoints = split_long_turns(np.array([s, g]))
            scaled = waypoints * np.array([1.0, 1.0, 1.0, self.settings.yaw_scale])
            length = float(np.sum(np.linalg.norm(np.diff(scaled, axis=0), axis=1)))
            length_xyz = float(np.linalg.norm(g[:3] - s[:3]))
            return self._facing_travel(
                PathResult(
                    PathStatus.SOLVED,
                    waypoints,
                    length,
                    length_xyz,
                    goal_distance=0.0,
                    planner=name,
                    message=f"direct: {length_xyz:.2f} m",
                )
            )
        from merrow.planner.ompl_adapters import solve  # the adapters import this module

        try:
            return self._facing_travel(solve(self, s, g, budget))
        except Exception as exc:  # nothing from inside OMPL escapes
            logger.warning("OMPL planning failed: %r", exc)
            return PathResult(PathStatus.PLANNER_ERROR, empty, planner=name, message=f"OMPL failed: {exc!r}")


def split_long_turns(waypoints: FloatArray) -> FloatArray:
    """Insert waypoints so no piece turns by pi or more (trajectories take the shortest turn)."""
    out = [waypoints[0]]
    for w in waypoints[1:]:
        prev = out[-1]
        pieces = int(math.ceil(abs(w[3] - prev[3]) / _MAX_TURN - 1e-12))
        for f in np.linspace(0.0, 1.0, pieces + 1)[1:] if pieces > 1 else (1.0,):
            out.append(prev + f * (w - prev))
    return np.array(out)
