"""OMPL behind :class:`merrow.planner.paths.PathPlanner`.

The planning space, the validity checks and motion validator handed to OMPL, the
clearance objective, the planners by name and the path simplification.

Every callback OMPL makes into Python catches its exceptions (one must not cross into
OMPL's C++) and records them on the plan's counters, which turn them into a
``PLANNER_ERROR`` result.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, TypedDict

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou

from merrow.frames import FloatArray
from merrow.planner.path_types import PathResult, PathStatus
from merrow.planner.paths import PlanCounters, split_long_turns

if TYPE_CHECKING:
    from merrow.planner.paths import PathPlanner

__all__ = ["PLANNERS", "path_array", "simplify", "solve"]

PLANNERS: dict[str, Callable[[ob.SpaceInformation], ob.Planner]] = {
    "rrtstar": og.RRTstar,
    "informed_rrtstar": og.InformedRRTstar,
    "bitstar": og.BITstar,
}


class _Counts(TypedDict):
    """The counter fields of a :class:`PathResult`."""

    state_checks: int
    motion_checks: int
    pose_checks: int
    planner: str


class _MotionValidator(ob.MotionValidator):
    """Swept motion check through the collision world, batched in bisection order."""

    def __init__(self, si: ob.SpaceInformation, planner: PathPlanner, counters: PlanCounters) -> None:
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

    def __init__(self, si: ob.SpaceInformation, planner: PathPlanner, counters: PlanCounters) -> None:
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


def solve(planner: PathPlanner, s: FloatArray, g: FloatArray, budget: float) -> PathResult:
    """Plan from ``s`` to ``g`` (validated, yaw unwrapped) with the planner's OMPL planner.

    The path is then simplified and re-validated; OMPL's own log is silenced meanwhile.
    """
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)  # OMPL logs through its own global handler
    try:
        return _solve(planner, s, g, budget)
    finally:
        ou.setLogLevel(level)


def _solve(planner: PathPlanner, s: FloatArray, g: FloatArray, budget: float) -> PathResult:
    st = planner.settings
    k = st.yaw_scale
    inv = 1.0 / k
    counters = PlanCounters()
    ou.RNG.setSeed(max(1, int(st.seed or 1)))
    space = ob.RealVectorStateSpace(4)
    bounds = ob.RealVectorBounds(4)
    # A yaw range reaching pi/2 beyond both ends covers every box orientation.
    ylo, yhi = min(s[3], g[3]) - 0.5 * math.pi, max(s[3], g[3]) + 0.5 * math.pi
    lo = [*planner.bounds_min.tolist(), ylo * k]
    hi = [*planner.bounds_max.tolist(), yhi * k]
    for i in range(4):
        bounds.setLow(i, lo[i])
        bounds.setHigh(i, hi[i])
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    world = planner.planning_world

    def valid(state: ob.State) -> bool:
        try:
            counters.states += 1
            counters.poses += 1
            return not world.in_collision(np.array([state[0], state[1], state[2]]), state[3] * inv)
        except Exception as exc:  # an exception must not cross into OMPL's C++
            counters.errors.append(f"state check: {exc!r}")
            return False

    si.setStateValidityChecker(valid)
    motion_validator = _MotionValidator(si, planner, counters)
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
        objective = _ClearanceObjective(si, planner, counters)
    else:
        objective = ob.PathLengthOptimizationObjective(si)
    if st.stop_at_first_solution:
        objective.setCostThreshold(ob.Cost(math.inf))  # any solution satisfies: stop at the first
    pdef.setOptimizationObjective(objective)
    ompl_planner = PLANNERS[st.planner](si)
    if st.range is not None and hasattr(ompl_planner, "setRange"):
        ompl_planner.setRange(st.range)
    if hasattr(ompl_planner, "setGoalBias"):
        ompl_planner.setGoalBias(st.goal_bias)
    ompl_planner.setProblemDefinition(pdef)
    ompl_planner.setup()

    t0 = time.perf_counter()
    first: list[float] = []
    iterations = [0]
    best_cost = getattr(ompl_planner, "bestCost", None)

    first_iteration = [0]

    def terminate() -> bool:
        iterations[0] += 1
        # Python cannot register OMPL's intermediate-solution callback; poll the best cost.
        if not first and best_cost is not None and math.isfinite(best_cost().value()):
            first.append(time.perf_counter() - t0)
            first_iteration[0] = iterations[0]
        if (
            first
            and st.iterations_after_solution is not None
            and iterations[0] - first_iteration[0] >= st.iterations_after_solution
        ):
            return True
        return st.max_iterations is not None and iterations[0] > st.max_iterations

    ptc = ob.plannerOrTerminationCondition(
        ob.timedPlannerTerminationCondition(budget), ob.PlannerTerminationCondition(terminate)
    )
    status = ompl_planner.solve(ptc)
    planning_time = time.perf_counter() - t0
    name = st.planner
    counts: _Counts = {
        "state_checks": counters.states,
        "motion_checks": counters.motions,
        "pose_checks": counters.poses,
        "planner": name,
    }
    if counters.errors:
        return PathResult(
            PathStatus.PLANNER_ERROR,
            np.zeros((0, 4)),
            planning_time=planning_time,
            message="; ".join(counters.errors[:3]),
            **counts,
        )
    if not pdef.hasSolution():
        spent = (
            f"{iterations[0]} iterations"
            if st.max_iterations is not None and iterations[0] > st.max_iterations
            else f"{budget:.3f} s"
        )
        return PathResult(
            PathStatus.TIMEOUT,
            np.zeros((0, 4)),
            planning_time=planning_time,
            message=f"no path in {spent} ({status})",
            **counts,
        )
    exact = pdef.hasExactSolution()
    if exact and not first:
        first.append(planning_time)  # stopped at the first solution before the poll saw it
    path = pdef.getSolutionPath()
    t1 = time.perf_counter()
    waypoints = split_long_turns(path_array(path, inv))
    if not planner.path_valid(waypoints):
        return PathResult(
            PathStatus.PLANNER_ERROR,
            np.zeros((0, 4)),
            planning_time=planning_time,
            message="the found path failed re-validation",
            **counts,
        )
    if st.simplification_time > 0 and path.getStateCount() > 2:

        def path_ok(candidate: og.PathGeometric) -> bool:
            return planner.path_valid(split_long_turns(path_array(candidate, inv)))

        simplifier = og.PathSimplifier(si, pdef.getGoal(), objective)
        best = simplify(
            simplifier,
            path,
            st.simplification_time,
            planner._interpolation_spacing(),
            path_ok,
            st.simplification_rounds,
        )
        waypoints = split_long_turns(path_array(best, inv))
    simplification_time = time.perf_counter() - t1
    if counters.errors:
        return PathResult(
            PathStatus.PLANNER_ERROR,
            np.zeros((0, 4)),
            planning_time=planning_time,
            message="; ".join(counters.errors[:3]),
            **counts,
        )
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


def simplify(
    simplifier: og.PathSimplifier,
    path: og.PathGeometric,
    budget: float,
    spacing: float,
    valid: Callable[[og.PathGeometric], bool],
    rounds: int | None = None,
) -> og.PathGeometric:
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


def path_array(path: og.PathGeometric, inv_yaw_scale: float) -> FloatArray:
    """The states of an OMPL path as (N, 4) ``[x, y, z, yaw]`` (yaw unscaled)."""
    n = path.getStateCount()
    out = np.empty((n, 4))
    for i in range(n):
        state = path.getState(i)
        out[i] = (state[0], state[1], state[2], state[3] * inv_yaw_scale)
    return out
