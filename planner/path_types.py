"""The planning problem: world protocol, depth limits, planner settings and typed results.

:class:`merrow.planner.paths.PathPlanner` plans over a :class:`PlanningWorld` within
:class:`DepthLimits`, configured by :class:`PlannerSettings`, and answers with a
:class:`PathResult` whose :class:`PathStatus` says what happened.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Literal, Protocol, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from merrow import checks
from merrow.frames import FloatArray

__all__ = [
    "DepthLimits",
    "PathResult",
    "PathStatus",
    "PlannerName",
    "PlannerSettings",
    "PlanningWorld",
]

PlannerName = Literal["rrtstar", "informed_rrtstar", "bitstar"]
_PLANNER_NAMES = get_args(PlannerName)


class PlanningWorld(Protocol):
    """What the planner needs from the collision world (``mapping.collision.CollisionWorld``)."""

    def in_collision(self, position: ArrayLike, yaw: float) -> bool:
        """True when the vehicle (box plus margin) at the pose hits an obstacle."""
        ...

    def in_collision_batch(self, positions: ArrayLike, yaws: ArrayLike) -> NDArray[np.bool_]:
        """:meth:`in_collision` for (N, 3) positions and (N,) yaws."""
        ...

    def motion_samples(
        self, start: ArrayLike, start_yaw: float, end: ArrayLike, end_yaw: float
    ) -> tuple[FloatArray, FloatArray]:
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
        min_depth: Smallest depth below the surface (keeps clear of waves and boats), m.
        seabed_clearance: Height above the seabed to keep (when the seabed depth is
            known), m.
        max_depth: Largest depth (rating of the vehicle or tether), m; None for no limit.
    """

    min_depth: float = 1.0
    seabed_clearance: float = 1.0
    max_depth: float | None = None

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.non_negative(self, "min_depth", "seabed_clearance")
        checks.require(
            self.max_depth is None or self.max_depth > self.min_depth,
            "max_depth",
            f"expected None or a depth > min_depth ({self.min_depth} m), got {self.max_depth!r}",
        )


@dataclass(frozen=True, kw_only=True)
class PlannerSettings:
    """Settings of :class:`~merrow.planner.paths.PathPlanner` (the defaults are the missions').

    Attributes:
        planner: ``"rrtstar"`` (the design card's planner), ``"informed_rrtstar"`` or
            ``"bitstar"``.
        time_budget: Anytime planning budget (s) of wall-clock time; with
            ``max_iterations`` set it is only a guard. The defaults of this and
            ``simplification_time`` lie far above what the iteration caps need, so a
            heavily loaded machine gives the same plans as a quiet one; a vehicle
            computer that must answer in time sets them tighter.
        simplification_time: Budget (s) of the path simplification afterwards (OMPL's
            PathSimplifier, then shortcut rounds on a densified path).
        simplification_rounds: When set, the simplification is bounded by this many
            shortcut rounds instead (after OMPL's ``simplifyMax``), so its result does
            not depend on the machine's speed; ``simplification_time`` is then only a
            guard. None: bounded by time only.
        yaw_scale: Metres of path length per radian of yaw in the planning metric (m/rad).
        clearance_weight: Weight of the clearance term of the objective; 0 plans for
            path length only. With ``w > 0`` a motion costs
            ``length * (1 + w * mean penalty of its ends)`` with penalty
            ``max(0, 1 - clearance / clearance_reference)``.
        clearance_reference: Clearance (m) beyond which the clearance term is zero.
        range: Longest motion RRT* adds in one step (planning metric, m); None uses
            OMPL's default (a fifth of the space's extent). 5 m was measured on the 5 m
            pile problem: faster first solutions and shorter paths than 3 m.
        goal_bias: Probability of sampling the goal (OMPL's 0.05).
        stop_at_first_solution: Return as soon as any path is found (no anytime
            improvement).
        max_iterations: Cap on planner iterations of a plan without a solution (makes a
            plan reproducible independently of the machine's speed); None: no cap.
        iterations_after_solution: Iterations the anytime planner keeps improving once
            it has a first solution (then stops); reproducible like ``max_iterations``.
            None: improve until the budget ends.
        depth: Depth limits.
        alternative_goal_step: Step (m) of the search for an alternative goal along the
            viewing direction.
        alternative_goal_max_distance: How far (m) back along the viewing direction an
            alternative goal is searched.
        seed: Seed of OMPL's random generator (OMPL needs > 0; 0 is mapped to 1). None:
            the autonomy engine uses its own seed + 1, a planner on its own uses 1.
        start_escape_distance: When the start lies inside the margin (the vehicle was
            pushed there), the nearest valid pose up to this distance (m) is searched and
            the path starts by backing out to it; 0 reports START_INVALID instead.
        face_travel_distance: Paths at least this long (m) turn to face each piece's
            direction of travel before flying it (a forward camera then sees where the
            vehicle goes), and to the goal heading at the end; 0 keeps the planner's
            interpolated headings.
        try_direct: Check the straight motion from start to goal first and return it
            when valid (it is optimal), before any sampling.
        planning_padding: Extra margin (m) the planner's own checks add to the world's
            margin. Swept checks are discrete and blended trajectories deviate a little
            from the straight pieces; the padding keeps every densely sampled trajectory
            point valid at the world's margin (0.1 m: half a 0.15 m swept step plus the
            corner sweep of a 0.1 rad yaw step).
    """

    planner: PlannerName = "rrtstar"
    time_budget: float = 60.0
    simplification_time: float = 20.0
    simplification_rounds: int | None = 3
    yaw_scale: float = 0.5
    clearance_weight: float = 0.0
    clearance_reference: float = 2.0
    range: float | None = 5.0
    goal_bias: float = 0.05
    stop_at_first_solution: bool = False
    max_iterations: int | None = 3000
    iterations_after_solution: int | None = 300
    depth: DepthLimits = DepthLimits()
    alternative_goal_step: float = 0.2
    alternative_goal_max_distance: float = 5.0
    seed: int | None = None
    start_escape_distance: float = 1.0
    face_travel_distance: float = 3.0
    try_direct: bool = True
    planning_padding: float = 0.1

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "planner", _PLANNER_NAMES)
        checks.positive(self, "time_budget", "yaw_scale", "clearance_reference", "alternative_goal_step", "range")
        checks.non_negative(
            self,
            "simplification_time",
            "clearance_weight",
            "alternative_goal_max_distance",
            "planning_padding",
            "start_escape_distance",
            "face_travel_distance",
        )
        checks.in_range(self, "goal_bias", 0.0, 1.0)
        checks.non_negative(self, "iterations_after_solution", "simplification_rounds", "seed")
        checks.in_range(self, "max_iterations", 1)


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
    """The goal pose (box plus margin and padding) hits mapped structure: it is occupied
    or inside the margin. Also the status when the world cannot tell structure from
    unknown space."""
    GOAL_IN_UNKNOWN = "goal_in_unknown"
    """The goal pose is clear of mapped structure but not in known-free water: it
    reaches into space no sensor has cleared, which counts as obstacle.
    ``alternative_goal`` is then the edge of the known-free space towards it, facing
    into the unknown (see :meth:`~merrow.planner.paths.PathPlanner.edge_goal`)."""
    GOAL_OUT_OF_BOUNDS = "goal_out_of_bounds"
    """The goal lies outside the exploration bounds or the depth limits."""
    GOAL_UNREACHABLE = "goal_unreachable"
    """The goal is valid but lies in water the start is cut off from (e.g. inside a
    hollow structure): no path exists in the current world, so none is searched for."""
    PLANNER_ERROR = "planner_error"
    """OMPL failed or the found path did not pass re-validation; ``message`` says how."""


@dataclass(frozen=True)
class PathResult:
    """Result of :meth:`~merrow.planner.paths.PathPlanner.plan`.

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
        alternative_goal: For an invalid goal, a valid pose to fly instead (4,), or
            None: for a goal in collision the nearest valid pose back along the viewing
            direction, for a goal in unknown space the edge of the known-free space
            towards it, facing into the unknown.
        goal_distance: Planning-metric distance from the path's end to the goal (0 when
            solved).
        state_checks: State validity checks made by OMPL.
        motion_checks: Motion checks made by OMPL.
        pose_checks: Collision-world pose queries made for OMPL (states and swept samples).
        planner: Name of the planner used.
        message: Human-readable explanation.
        backed_out: True when the start lay inside the margin and the path begins by
            backing out of it (its first piece is not valid by construction).
        planned_goal: The pose the path ends at when it is not the requested goal (a
            plan asked to go to the edge of the known-free space), else None.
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
    planned_goal: FloatArray | None = None

    @property
    def solved(self) -> bool:
        """True when the path reaches the goal."""
        return self.status is PathStatus.SOLVED
