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
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Literal, Protocol

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou
from numpy.typing import ArrayLike, NDArray

from merrow.config import ScenarioConfig
from merrow.frames import FloatArray, wrap_angle

logger = logging.getLogger(__name__)

__all__ = [
    "DepthLimits",
    "PathPlanner",
    "PathResult",
    "PathStatus",
    "PlannerName",
    "PlannerSettings",
    "PlanningWorld",
]

PlannerName = Literal["rrtstar", "informed_rrtstar", "bitstar"]
_PLANNERS: dict[str, Callable[[ob.SpaceInformation], ob.Planner]] = {
    "rrtstar": og.RRTstar,
    "informed_rrtstar": og.InformedRRTstar,
    "bitstar": og.BITstar,
}
_MAX_TURN = 0.95 * math.pi  # largest yaw change of one swept check or waypoint step (rad)


class PlanningWorld(Protocol):
    """What the planner needs from the collision world (``mapping.collision.CollisionWorld``)."""

    def in_collision(self, position: ArrayLike, yaw: float) -> bool:
        """True when the vehicle (box plus margin) at the pose hits an obstacle."""
        ...

    def in_collision_batch(self, positions: ArrayLike, yaws: ArrayLike) -> NDArray[np.bool_]:
        """:meth:`in_collision` for (N, 3) positions and (N,) yaws."""
        ...

    def motion_samples(self, start: ArrayLike, start_yaw: float, end: ArrayLike, end_yaw: float) -> tuple[FloatArray, FloatArray]:
        """Poses a swept check of the straight motion visits (ends included, shortest turn)."""
        ...

    def clearance(self, position: ArrayLike, yaw: float) -> float:
        """Signed distance (m) from the bare vehicle box to the nearest obstacle."""
        ...

    # Optional: ``reachable(positions, start) -> (N,) bool``, False where a position is
    # certainly cut off from ``start``; the planner then refuses such a goal at once.


@dataclass(frozen=True)
class DepthLimits:
    """Where in the water column the vehicle centre may go (depths positive down, m).

    Attributes:
        min_depth: Smallest depth below the surface (keeps clear of waves and boats).
            Default 1.0 m.
        seabed_clearance: Height above the seabed to keep (when the seabed depth is
            known). Default 1.0 m.
        max_depth: Largest depth (rating of the vehicle or tether), None for no limit.
            Default None.
    """

    min_depth: float = 1.0
    seabed_clearance: float = 1.0
    max_depth: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_depth) and self.min_depth >= 0):
            raise ValueError(f"DepthLimits.min_depth: expected a depth >= 0 (m), got {self.min_depth!r}")
        if not (math.isfinite(self.seabed_clearance) and self.seabed_clearance >= 0):
            raise ValueError(f"DepthLimits.seabed_clearance: expected a distance >= 0 (m), got {self.seabed_clearance!r}")
        if self.max_depth is not None and not (math.isfinite(self.max_depth) and self.max_depth > self.min_depth):
            raise ValueError(f"DepthLimits.max_depth: expected None or a depth > min_depth ({self.min_depth} m), got {self.max_depth!r}")


@dataclass(frozen=True)
class PlannerSettings:
    """Settings of :class:`PathPlanner`.

    Attributes:
        planner: ``"rrtstar"`` (default, the design card's planner),
            ``"informed_rrtstar"`` or ``"bitstar"``.
        time_budget: Anytime planning budget (s) of wall-clock time. Default 0.5 s.
        simplification_time: Budget (s) of the path simplification afterwards (OMPL's
            PathSimplifier, then shortcut rounds on a densified path). Default 0.3 s.
        simplification_rounds: When set, the simplification is bounded by this many
            shortcut rounds instead (after OMPL's ``simplifyMax``), so its result does
            not depend on the machine's speed; ``simplification_time`` is then only a
            guard. Default None.
        yaw_scale: Metres of path length per radian of yaw in the planning metric.
            Default 0.5 m/rad.
        clearance_weight: Weight of the clearance term of the objective; 0 (default)
            plans for path length only. With ``w > 0`` a motion costs
            ``length * (1 + w * mean penalty of its ends)`` with penalty
            ``max(0, 1 - clearance / clearance_reference)``.
        clearance_reference: Clearance (m) beyond which the clearance term is zero.
            Default 2.0 m.
        range: Longest motion RRT* adds in one step (planning metric, m); None uses
            OMPL's default (a fifth of the space's extent). Default 5.0 m (measured on
            the 5 m pile problem: faster first solutions and shorter paths than 3 m).
        goal_bias: Probability of sampling the goal. Default 0.05 (OMPL's).
        stop_at_first_solution: Return as soon as any path is found (no anytime
            improvement). Default False.
        max_iterations: Optional cap on planner iterations (makes a plan reproducible
            independently of the machine's speed). Default None.
        iterations_after_solution: Optional number of iterations the anytime planner
            keeps improving once it has a first solution (then stops); reproducible
            like ``max_iterations``. Default None (improve until the budget ends).
        depth: Depth limits.
        alternative_goal_step: Step (m) of the search for an alternative goal along the
            viewing direction. Default 0.2 m.
        alternative_goal_max_distance: How far (m) back along the viewing direction an
            alternative goal is searched. Default 5.0 m.
        seed: Seed of OMPL's random generator (OMPL needs > 0; 0 is mapped to 1).
            Default 1.
        start_escape_distance: When the start lies inside the margin (the vehicle was
            pushed there), the nearest valid pose up to this distance (m) is searched and
            the path starts by backing out to it; 0 reports START_INVALID instead.
            Default 1.0 m.
        face_travel_distance: Paths at least this long (m) turn to face each piece's
            direction of travel before flying it (a forward camera then sees where the
            vehicle goes), and to the goal heading at the end; 0 (default) keeps the
            planner's interpolated headings.
        try_direct: Check the straight motion from start to goal first and return it
            when valid (it is optimal), before any sampling. Default True.
        planning_padding: Extra margin (m) the planner's own checks add to the world's
            margin. Swept checks are discrete and blended trajectories deviate a little
            from the straight pieces; the padding keeps every densely sampled trajectory
            point valid at the world's margin. Default 0.1 m (half a 0.15 m swept step
            plus the corner sweep of a 0.1 rad yaw step).
    """

    planner: PlannerName = "rrtstar"
    time_budget: float = 0.5
    simplification_time: float = 0.3
    simplification_rounds: int | None = None
    yaw_scale: float = 0.5
    clearance_weight: float = 0.0
    clearance_reference: float = 2.0
    range: float | None = 5.0
    goal_bias: float = 0.05
    stop_at_first_solution: bool = False
    max_iterations: int | None = None
    iterations_after_solution: int | None = None
    depth: DepthLimits = field(default_factory=DepthLimits)
    alternative_goal_step: float = 0.2
    alternative_goal_max_distance: float = 5.0
    seed: int = 1
    start_escape_distance: float = 1.0
    face_travel_distance: float = 0.0
    try_direct: bool = True
    planning_padding: float = 0.1

    def __post_init__(self) -> None:
        if self.planner not in _PLANNERS:
            raise ValueError(f"PlannerSettings.planner: expected one of {sorted(_PLANNERS)}, got {self.planner!r}")
        for name in ("time_budget", "yaw_scale", "clearance_reference", "alternative_goal_step"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"PlannerSettings.{name}: expected a number > 0, got {value!r}")
        for name in ("simplification_time", "clearance_weight", "alternative_goal_max_distance", "planning_padding"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"PlannerSettings.{name}: expected a number >= 0, got {value!r}")
        if self.range is not None and not (math.isfinite(self.range) and self.range > 0):
            raise ValueError(f"PlannerSettings.range: expected None or a length > 0 (m), got {self.range!r}")
        if not 0.0 <= self.goal_bias <= 1.0:
            raise ValueError(f"PlannerSettings.goal_bias: expected a probability in [0, 1], got {self.goal_bias!r}")
        if self.iterations_after_solution is not None and self.iterations_after_solution < 0:
            raise ValueError(f"PlannerSettings.iterations_after_solution: expected None or an integer >= 0, got {self.iterations_after_solution!r}")
        if self.simplification_rounds is not None and self.simplification_rounds < 0:
            raise ValueError(f"PlannerSettings.simplification_rounds: expected None or an integer >= 0, got {self.simplification_rounds!r}")
        if self.max_iterations is not None and self.max_iterations < 1:
            raise ValueError(f"PlannerSettings.max_iterations: expected None or an integer >= 1, got {self.max_iterations!r}")
        if self.seed < 0:
            raise ValueError(f"PlannerSettings.seed: expected an integer >= 0, got {self.seed!r}")


_ESCAPE_DIRECTIONS = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)], dtype=float)
_ESCAPE_DIRECTIONS /= np.linalg.norm(_ESCAPE_DIRECTIONS, axis=1, keepdims=True)


class PathStatus(Enum):
    """Outcome of a planning request."""

    def __init__(self, value: str) -> None:
        """A member with its string ``value`` (no other arguments are accepted)."""
        self.label = value

    SOLVED = "solved"
    """A path to the goal was found, simplified and re-validated."""
    APPROXIMATE = "approximate"
    """No path reached the goal in the budget; ``waypoints`` end at the closest state found."""
    TIMEOUT = "timeout"
    """Nothing was found in the budget (not even an approximate path)."""
    START_INVALID = "start_invalid"
    """The start is in collision at the margin or outside the bounds / depth limits."""
    GOAL_IN_COLLISION = "goal_in_collision"
    """The goal pose hits an occupied obstacle at the margin."""
    GOAL_IN_UNKNOWN = "goal_in_unknown"
    """The goal pose hits unknown space treated as obstacle (told apart from
    ``GOAL_IN_COLLISION`` when the planner has an occupied-only world)."""
    GOAL_OUT_OF_BOUNDS = "goal_out_of_bounds"
    """The goal lies outside the exploration bounds or the depth limits."""
    GOAL_UNREACHABLE = "goal_unreachable"
    """The goal is valid but lies in water the start is cut off from (e.g. inside a
    hollow structure): no path exists in the current world, so none is searched for."""
    PLANNER_ERROR = "planner_error"
    """OMPL failed or the found path did not pass re-validation; ``message`` says how."""


@dataclass(frozen=True)
class PathResult:
    """Result of :meth:`PathPlanner.plan`.

    Attributes:
        status: What happened.
        waypoints: (N, 4) ``[x, y, z, yaw]`` NED (m, rad), start first; yaw continuous
            (unwrapped from the start yaw). Empty (0, 4) when there is no path.
        length: Length of the path in the planning metric (m, yaw scaled); ``inf``
            without a path.
        length_xyz: Length of the path's translation (m); ``inf`` without a path.
        planning_time: Wall-clock time spent in the planner (s).
        simplification_time: Wall-clock time spent simplifying and re-validating (s).
        first_solution_time: Wall-clock time to the first solution (s), or None.
        alternative_goal: For an invalid goal, the nearest valid pose back along the
            viewing direction (4,), or None.
        goal_distance: Planning-metric distance from the path's end to the goal (0 when
            solved).
        state_checks: State validity checks made by OMPL.
        motion_checks: Motion checks made by OMPL.
        pose_checks: Collision-world pose queries made for OMPL (states and swept samples).
        planner: Name of the planner used.
        message: Human-readable explanation.
        backed_out: True when the start lay inside the margin and the path begins by
            backing out of it (its first piece is not valid by construction).
    """

    status: PathStatus
    waypoints: FloatArray
    length: float = math.inf
    length_xyz: float = math.inf
    planning_time: float = 0.0
    simplification_time: float = 0.0
    first_solution_time: float | None = None
    alternative_goal: FloatArray | None = None
    goal_distance: float = math.inf
    state_checks: int = 0
    motion_checks: int = 0
    pose_checks: int = 0
    planner: str = ""
    message: str = ""
    backed_out: bool = False

    @property
    def solved(self) -> bool:
        """True when the path reaches the goal."""
        return self.status is PathStatus.SOLVED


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
        nxt = []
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


class _Counters:
    def __init__(self) -> None:
        self.states = 0
        self.motions = 0
        self.poses = 0
        self.errors: list[str] = []


class _MotionValidator(ob.MotionValidator):
    """Swept motion check through the collision world, batched in bisection order."""

    def __init__(self, si: ob.SpaceInformation, planner: PathPlanner, counters: _Counters) -> None:
        super().__init__(si)
        self._planner = planner
        self._counters = counters
        self._inv = 1.0 / planner.settings.yaw_scale

    def checkMotion(self, s1: ob.State, s2: ob.State) -> bool:  # noqa: N802 (OMPL's name)
        try:
            self._counters.motions += 1
            a = np.array([s1[0], s1[1], s1[2]])
            b = np.array([s2[0], s2[1], s2[2]])
            return not self._planner._motion_invalid(a, s1[3] * self._inv, b, s2[3] * self._inv, self._counters)
        except Exception as exc:  # an exception must not cross into OMPL's C++
            self._counters.errors.append(f"motion check: {exc!r}")
            return False


class _ClearanceObjective(ob.OptimizationObjective):
    """Path length weighted up near obstacles.

    OMPL calls ``motionCost`` (and ``stateCost`` in some planners) on this Python
    subclass; a StateCostIntegralObjective subclass would be silently bypassed.
    """

    def __init__(self, si: ob.SpaceInformation, planner: PathPlanner, counters: _Counters) -> None:
        super().__init__(si)
        self._si = si
        self._planner = planner
        self._counters = counters
        self._cache: dict[tuple[float, float, float, float], float] = {}
        self.calls = 0
        self.setCostThreshold(ob.Cost(0.0))  # never satisfied: keep improving for the whole budget

    def _penalty(self, s: ob.State) -> float:
        key = (s[0], s[1], s[2], s[3])
        value = self._cache.get(key)
        if value is None:
            try:
                c = self._planner.planning_world.clearance(np.array(key[:3]), key[3] / self._planner.settings.yaw_scale)
            except Exception as exc:  # an exception must not cross into OMPL's C++
                self._counters.errors.append(f"clearance: {exc!r}")
                c = 0.0
            value = max(0.0, 1.0 - c / self._planner.settings.clearance_reference)
            self._cache[key] = value
        return value

    def stateCost(self, s: ob.State) -> ob.Cost:  # noqa: N802
        self.calls += 1
        return ob.Cost(self._planner.settings.clearance_weight * self._penalty(s))

    def motionCost(self, s1: ob.State, s2: ob.State) -> ob.Cost:  # noqa: N802
        self.calls += 1
        d = self._si.distance(s1, s2)
        w = self._planner.settings.clearance_weight
        return ob.Cost(d * (1.0 + 0.5 * w * (self._penalty(s1) + self._penalty(s2))))

    def motionCostHeuristic(self, s1: ob.State, s2: ob.State) -> ob.Cost:  # noqa: N802
        return ob.Cost(self._si.distance(s1, s2))  # admissible: the cost is never below the length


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
            to tell :attr:`PathStatus.GOAL_IN_UNKNOWN` from ``GOAL_IN_COLLISION``.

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
            raise ValueError(f"bounds: no volume left after the depth limits ({d}, seabed {seabed_depth}): min {lo.tolist()} max {hi.tolist()}")
        self.world = world
        self.occupied_world = occupied_world
        self._padded: tuple[PlanningWorld, PlanningWorld] | None = None
        self.settings = settings
        self.bounds_min = lo
        self.bounds_max = hi
        self.seabed_depth = seabed_depth

    @classmethod
    def from_scenario(cls, world: PlanningWorld, scenario: ScenarioConfig, settings: PlannerSettings = PlannerSettings(), occupied_world: PlanningWorld | None = None) -> PathPlanner:
        """Planner on a scenario's exploration bounds and seabed (when it has one)."""
        seabed = scenario.water.depth if scenario.water.seabed else None
        return cls(world, scenario.bounds.min, scenario.bounds.max, settings, seabed, occupied_world)

    # ------------------------------------------------------------------ checks
    @property
    def planning_world(self) -> PlanningWorld:
        """The world the planner checks against: ``world`` with the margin grown by
        ``settings.planning_padding`` (sharing its obstacles, so it follows every rebuild).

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

    def _motion_invalid(self, a: FloatArray, ya: float, b: FloatArray, yb: float, counters: _Counters | None = None) -> bool:
        turn = yb - ya
        pieces = int(math.ceil(abs(turn) / _MAX_TURN - 1e-12))
        if pieces > 1:
            # The world's swept samples take the shortest turn; the planner's linear yaw
            # may turn further, so check it in pieces that each turn less than pi.
            f = np.linspace(0.0, 1.0, pieces + 1)
            pts = a + f[:, None] * (b - a)
            ys = ya + f * turn
            return any(self._motion_invalid(pts[i], float(ys[i]), pts[i + 1], float(ys[i + 1]), counters) for i in range(pieces))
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
        """True when the straight motion between two poses (4,) is valid (swept check,
        yaw interpolated linearly between the given values)."""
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
        if not self.in_bounds(goal[:3]):
            return PathStatus.GOAL_OUT_OF_BOUNDS
        if self.planning_world.in_collision(goal[:3], float(goal[3])):
            if self.occupied_world is not None and not self.occupied_world.in_collision(goal[:3], float(goal[3])):
                return PathStatus.GOAL_IN_UNKNOWN
            return PathStatus.GOAL_IN_COLLISION
        return None

    def _facing_travel(self, result: PathResult) -> PathResult:
        """On long paths, turn to face each piece's direction of travel before flying it,
        and to the goal's heading at the end (kept only when the turned path is valid)."""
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
        turned = [nodes[0]] + [n for prev, n in zip(nodes, nodes[1:]) if not np.allclose(prev, n)]
        waypoints = _split_long_turns(np.array(turned))
        if not self.path_valid(waypoints):
            return result
        return dataclasses.replace(result, waypoints=waypoints, message=f"{result.message}; facing the direction of travel")

    def _escape(self, start: FloatArray) -> FloatArray | None:
        """Nearest valid pose within ``settings.start_escape_distance`` of a start that is
        inside the margin but clear of the obstacles themselves (same heading), on shells
        of growing radius; None when there is none."""
        reach = self.settings.start_escape_distance
        if reach <= 0 or self.world.clearance(start[:3], float(start[3])) <= 0.0:
            return None  # touching an obstacle is not a margin intrusion to back out of
        step = 0.1
        directions = _ESCAPE_DIRECTIONS
        for radius in np.arange(step, reach + 1e-9, step):
            candidates = start[:3] + radius * directions
            inside = np.all((candidates >= self.bounds_min) & (candidates <= self.bounds_max), axis=1)
            invalid = ~inside | np.asarray(self.planning_world.in_collision_batch(candidates, np.full(len(candidates), start[3])), dtype=bool)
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
    def plan(self, start: ArrayLike, goal: ArrayLike, time_budget: float | None = None) -> PathResult:
        """Plan a path from ``start`` to ``goal``.

        Args:
            start: ``[x, y, z, yaw]`` NED (m, rad).
            goal: ``[x, y, z, yaw]`` NED (m, rad); the vehicle looks along ``yaw``.
            time_budget: Planning budget (s); ``settings.time_budget`` when None.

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
            return PathResult(PathStatus.START_INVALID, empty, planner=name, message=f"start {s[:3].tolist()} is outside the bounds / depth limits {self.bounds_min.tolist()}..{self.bounds_max.tolist()}")
        if self.planning_world.in_collision(s[:3], float(s[3])):
            where = "in collision at the margin" if self.world.in_collision(s[:3], float(s[3])) else "within the planning padding of an obstacle"
            escape = self._escape(s)
            if escape is None:
                return PathResult(PathStatus.START_INVALID, empty, planner=name, message=f"start {s.tolist()} is {where}")
            # Back out to the nearest valid pose first (as a vehicle nudged into the
            # margin by a disturbance would), then plan from there.
            result = self.plan(escape, g, time_budget)
            if not result.solved:
                return result
            waypoints = np.vstack([s, result.waypoints])
            return dataclasses.replace(result, waypoints=waypoints, backed_out=True, length_xyz=result.length_xyz + float(np.linalg.norm(escape[:3] - s[:3])), message=f"start {where}: backed out {np.linalg.norm(escape[:3] - s[:3]):.2f} m; {result.message}")
        problem = self._goal_problem(g)
        if problem is not None:
            alt = self.alternative_goal(g)
            text = f"goal {g.tolist()}: {problem.value}" + ("" if alt is None else f"; valid alternative {np.round(alt, 3).tolist()}")
            return PathResult(problem, empty, alternative_goal=alt, planner=name, message=text)
        reachable = getattr(self.world, "reachable", None)  # optional part of a PlanningWorld
        if reachable is not None and not bool(reachable(g[None, :3], s[:3])[0]):
            return PathResult(PathStatus.GOAL_UNREACHABLE, empty, planner=name, message=f"goal {np.round(g, 3).tolist()}: cut off from the start by obstacles (e.g. inside a structure)")
        if np.allclose(s, g):
            return PathResult(PathStatus.SOLVED, np.array([s, g]), 0.0, 0.0, goal_distance=0.0, planner=name, message="start equals goal")
        if self.settings.try_direct and self.motion_valid(s, g):
            # The straight motion is the shortest path there is: no search needed.
            waypoints = _split_long_turns(np.array([s, g]))
            scaled = waypoints * np.array([1.0, 1.0, 1.0, self.settings.yaw_scale])
            length = float(np.sum(np.linalg.norm(np.diff(scaled, axis=0), axis=1)))
            length_xyz = float(np.linalg.norm(g[:3] - s[:3]))
            return self._facing_travel(PathResult(PathStatus.SOLVED, waypoints, length, length_xyz, goal_distance=0.0, planner=name, message=f"direct: {length_xyz:.2f} m"))
        level = ou.getLogLevel()
        ou.setLogLevel(ou.LOG_NONE)  # OMPL logs through its own global handler
        try:
            return self._facing_travel(self._solve(s, g, budget))
        except Exception as exc:  # nothing from inside OMPL escapes
            logger.warning("OMPL planning failed: %r", exc)
            return PathResult(PathStatus.PLANNER_ERROR, empty, planner=name, message=f"OMPL failed: {exc!r}")
        finally:
            ou.setLogLevel(level)

    def _solve(self, s: FloatArray, g: FloatArray, budget: float) -> PathResult:
        st = self.settings
        k = st.yaw_scale
        inv = 1.0 / k
        counters = _Counters()
        ou.RNG.setSeed(max(1, int(st.seed)))
        space = ob.RealVectorStateSpace(4)
        bounds = ob.RealVectorBounds(4)
        # A yaw range reaching pi/2 beyond both ends covers every box orientation.
        ylo, yhi = min(s[3], g[3]) - 0.5 * math.pi, max(s[3], g[3]) + 0.5 * math.pi
        lo = [*self.bounds_min.tolist(), ylo * k]
        hi = [*self.bounds_max.tolist(), yhi * k]
        for i in range(4):
            bounds.setLow(i, lo[i])
            bounds.setHigh(i, hi[i])
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        world = self.planning_world

        def valid(state: ob.State) -> bool:
            try:
                counters.states += 1
                counters.poses += 1
                return not world.in_collision(np.array([state[0], state[1], state[2]]), state[3] * inv)
            except Exception as exc:  # an exception must not cross into OMPL's C++
                counters.errors.append(f"state check: {exc!r}")
                return False

        si.setStateValidityChecker(valid)
        motion_validator = _MotionValidator(si, self, counters)
        si.setMotionValidator(motion_validator)
        si.setup()
        pdef = ob.ProblemDefinition(si)
        start_state = space.allocState()
        goal_state = space.allocState()
        for i in range(4):
            scale = k if i == 3 else 1.0
            start_state[i] = float(s[i] * scale)
            goal_state[i] = float(g[i] * scale)
        pdef.setStartAndGoalStates(start_state, goal_state)
        objective: ob.OptimizationObjective
        if st.clearance_weight > 0:
            objective = _ClearanceObjective(si, self, counters)
        else:
            objective = ob.PathLengthOptimizationObjective(si)
        if st.stop_at_first_solution:
            objective.setCostThreshold(ob.Cost(math.inf))  # any solution satisfies: stop at the first
        pdef.setOptimizationObjective(objective)
        planner = _PLANNERS[st.planner](si)
        if st.range is not None and hasattr(planner, "setRange"):
            planner.setRange(st.range)
        if hasattr(planner, "setGoalBias"):
            planner.setGoalBias(st.goal_bias)
        planner.setProblemDefinition(pdef)
        planner.setup()

        t0 = time.perf_counter()
        first: list[float] = []
        iterations = [0]
        best_cost = getattr(planner, "bestCost", None)

        first_iteration = [0]

        def terminate() -> bool:
            iterations[0] += 1
            # Python cannot register OMPL's intermediate-solution callback; poll the best cost.
            if not first and best_cost is not None and math.isfinite(best_cost().value()):
                first.append(time.perf_counter() - t0)
                first_iteration[0] = iterations[0]
            if first and st.iterations_after_solution is not None and iterations[0] - first_iteration[0] >= st.iterations_after_solution:
                return True
            return st.max_iterations is not None and iterations[0] > st.max_iterations

        ptc = ob.plannerOrTerminationCondition(ob.timedPlannerTerminationCondition(budget), ob.PlannerTerminationCondition(terminate))
        status = planner.solve(ptc)
        planning_time = time.perf_counter() - t0
        name = st.planner
        counts = {"state_checks": counters.states, "motion_checks": counters.motions, "pose_checks": counters.poses, "planner": name}
        if counters.errors:
            return PathResult(PathStatus.PLANNER_ERROR, np.zeros((0, 4)), planning_time=planning_time, message="; ".join(counters.errors[:3]), **counts)
        if not pdef.hasSolution():
            spent = f"{iterations[0]} iterations" if st.max_iterations is not None and iterations[0] > st.max_iterations else f"{budget:.3f} s"
            return PathResult(PathStatus.TIMEOUT, np.zeros((0, 4)), planning_time=planning_time, message=f"no path in {spent} ({status})", **counts)
        exact = pdef.hasExactSolution()
        if exact and not first:
            first.append(planning_time)  # stopped at the first solution before the poll saw it
        path = pdef.getSolutionPath()
        t1 = time.perf_counter()
        waypoints = _split_long_turns(_path_array(path, inv))
        if not self.path_valid(waypoints):
            return PathResult(PathStatus.PLANNER_ERROR, np.zeros((0, 4)), planning_time=planning_time, message="the found path failed re-validation", **counts)
        if st.simplification_time > 0 and path.getStateCount() > 2:

            def path_ok(candidate: og.PathGeometric) -> bool:
                return self.path_valid(_split_long_turns(_path_array(candidate, inv)))

            simplifier = og.PathSimplifier(si, pdef.getGoal(), objective)
            best = _simplify(simplifier, path, st.simplification_time, self._interpolation_spacing(), path_ok, st.simplification_rounds)
            waypoints = _split_long_turns(_path_array(best, inv))
        simplification_time = time.perf_counter() - t1
        if counters.errors:
            return PathResult(PathStatus.PLANNER_ERROR, np.zeros((0, 4)), planning_time=planning_time, message="; ".join(counters.errors[:3]), **counts)
        scaled = waypoints.copy()
        scaled[:, 3] *= k
        length = float(np.sum(np.linalg.norm(np.diff(scaled, axis=0), axis=1)))
        length_xyz = float(np.sum(np.linalg.norm(np.diff(waypoints[:, :3], axis=0), axis=1)))
        goal_scaled = g.copy()
        goal_scaled[3] *= k
        goal_distance = 0.0 if exact else float(np.linalg.norm(scaled[-1] - goal_scaled))
        return PathResult(
            PathStatus.SOLVED if exact else PathStatus.APPROXIMATE,
            waypoints,
            length,
            length_xyz,
            planning_time,
            simplification_time,
            first[0] if first else None,
            None,
            goal_distance,
            message=f"{status}: {len(waypoints)} waypoints, {length_xyz:.2f} m",
            **counts,
        )


def _split_long_turns(waypoints: FloatArray) -> FloatArray:
    """Insert waypoints so no piece turns by pi or more (trajectories take the shortest turn)."""
    out = [waypoints[0]]
    for w in waypoints[1:]:
        prev = out[-1]
        pieces = int(math.ceil(abs(w[3] - prev[3]) / _MAX_TURN - 1e-12))
        for f in np.linspace(0.0, 1.0, pieces + 1)[1:] if pieces > 1 else (1.0,):
            out.append(prev + f * (w - prev))
    return np.array(out)


def _simplify(simplifier: og.PathSimplifier, path: og.PathGeometric, budget: float, spacing: float, valid: Callable[[og.PathGeometric], bool], rounds: int | None = None) -> og.PathGeometric:
    """OMPL's simplifier, then shortcut rounds on a densified path while time is left.

    Densifying first gives the shortcut steps interior points to start from, which
    pulls a path wrapped around an obstacle tight (RRT*'s paths wander in depth and
    yaw). Every round is re-validated with the planner's own checks and kept only when
    valid and shorter: a state inserted between two swept samples can fall inside the
    margin even though the motion's samples did not.

    With ``rounds`` set, OMPL's ``simplifyMax`` and at most ``rounds`` shortcut rounds
    run (``budget`` only guards against a pathological case), so the result is
    reproducible; otherwise the time budget bounds both.

    Returns:
        The best valid path (``path`` itself when nothing better was found).
    """
    t0 = time.perf_counter()
    best = path
    candidate = og.PathGeometric(path)
    if rounds is None:
        simplifier.simplify(candidate, budget)
    else:
        simplifier.simplifyMax(candidate)
    if valid(candidate):
        best = candidate
    length = best.length()
    done = 0
    while time.perf_counter() - t0 < budget and (rounds is None or done < rounds):
        done += 1
        candidate = og.PathGeometric(best)
        candidate.interpolate(max(candidate.getStateCount(), int(length / spacing)))
        simplifier.ropeShortcutPath(candidate)
        simplifier.partialShortcutPath(candidate)
        simplifier.reduceVertices(candidate)
        simplifier.collapseCloseVertices(candidate)
        new_length = candidate.length()
        if new_length > length * (1.0 - 1e-4) or not valid(candidate):
            break
        best, length = candidate, new_length
    return best


def _path_array(path: og.PathGeometric, inv_yaw_scale: float) -> FloatArray:
    n = path.getStateCount()
    out = np.empty((n, 4))
    for i in range(n):
        state = path.getState(i)
        out[i] = (state[0], state[1], state[2], state[3] * inv_yaw_scale)
    return out
