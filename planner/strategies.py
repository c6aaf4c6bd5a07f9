"""The engine's exploration strategies behind one small :class:`Strategy` protocol.

* :class:`SharedAutonomy` (the paper's): three viewpoint sets, the five-term utility,
  ``n`` suggestions per set shown to the operator, autonomy after the timeout.
* :class:`ClassicFrontier` (Yamauchi 1997): frontier on the free/unknown boundary; go
  to the nearest reachable frontier cluster (viewpoint at the cluster, facing the
  unknown), no suggestions, no timeout. Ends when no frontier cluster is left.
* :class:`GreedyNbv` (receding-horizon next-best-view, Bircher et al. 2016): sample
  views around the vehicle and on the map's boundary, fly the one with the best
  ``gain * exp(-lambda * distance)``, gain = unknown voxels the simulated sensor would
  see; no suggestion sets, no timeout. Ends when the best gain falls under the
  information threshold.

A strategy reads the engine's map, sensor, estimate and settings; it proposes
candidate viewpoint sets (the engine filters them by the motion layer's rules) and
ranks the valid ones into suggestions.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np

from merrow.frames import FloatArray
from merrow.mapping.frontier import FrontierCluster, unknown_side
from merrow.planner.settings import StrategyName
from merrow.planner.suggestions import Suggestion, top_suggestions
from merrow.planner.utility import score_viewpoints
from merrow.planner.viewpoints import ViewpointSet, frontier_viewpoints, global_viewpoints, local_viewpoints

if TYPE_CHECKING:
    from merrow.planner.engine import AutonomyEngine

__all__ = ["ClassicFrontier", "GreedyNbv", "SharedAutonomy", "Strategy", "make_strategy"]

EXAMINED_ENOUGH = 2  # reached viewpoints that saw a frontier voxel before it stops counting
_FRONTIER_REGION = 2.0  # m, largest frontier region of the classic-frontier baseline
_NBV_DISTANCE_WEIGHT = 0.1  # lambda of Bircher et al.'s gain * exp(-lambda * distance), 1/m


def _empty_frontier_set() -> ViewpointSet:
    return ViewpointSet("frontier", np.empty((0, 4)), np.empty((0, 3)))


class Strategy(Protocol):
    """How the engine chooses where to look next.

    Attributes:
        name: The strategy's name in the settings.
        shared: True when the operator is offered suggestions and the robot waits for
            the timeout; False for a pure-autonomy baseline (autonomous from the start).
        frontier_rule: The frontier rule the strategy needs, or None for the map's.
    """

    name: StrategyName
    shared: bool
    frontier_rule: Literal["surface", "classic"] | None

    def candidate_sets(self, engine: AutonomyEngine, occupied: FloatArray) -> list[ViewpointSet]:
        """Candidate viewpoint sets of this cycle (before the motion layer's filter).

        ``occupied`` holds the occupied voxel centres (N, 3) of the map.
        """
        ...

    def rank(self, engine: AutonomyEngine, sets: list[ViewpointSet]) -> tuple[list[Suggestion], int]:
        """Suggestions (best first) from the valid sets, and the information of the best."""
        ...

    def informative(self, engine: AutonomyEngine, information: int, suggestions: list[Suggestion]) -> bool:
        """True when the cycle found something worth seeing."""
        ...


def _local_and_global(engine: AutonomyEngine, occupied: FloatArray) -> list[ViewpointSet]:
    a = engine.autonomy
    position = engine.estimate.eta[:3]
    return [
        local_viewpoints(engine.rng, position, a.local_box, a.local_samples),
        global_viewpoints(
            engine.rng, occupied, a.global_distance, a.global_samples, engine.map.resolution, engine.camera
        ),
    ]


class SharedAutonomy:
    """The paper's shared autonomy (see the module docstring)."""

    name: StrategyName = "shared_autonomy"
    shared = True
    frontier_rule: Literal["surface", "classic"] | None = None

    def candidate_sets(self, engine: AutonomyEngine, occupied: FloatArray) -> list[ViewpointSet]:
        """Local, global and frontier viewpoints."""
        sets = _local_and_global(engine, occupied)
        clusters = engine.map.frontier_clusters()
        if clusters:
            centres = np.array([c.center for c in clusters])
            normals = np.array([c.normal for c in clusters])
            sets.append(frontier_viewpoints(centres, normals, engine.autonomy.frontier_distance, engine.camera))
        else:
            sets.append(_empty_frontier_set())
        return sets

    def rank(self, engine: AutonomyEngine, sets: list[ViewpointSet]) -> tuple[list[Suggestion], int]:
        """The five-term utility, normalised over all sets, ``n`` best per set."""
        poses = np.concatenate([s.poses for s in sets]) if sets else np.empty((0, 4))
        if len(poses) == 0:
            return [], 0
        stats = engine.sensor.evaluate(engine.map.view, poses, engine.examined >= EXAMINED_ENOUGH)
        breakdown = score_viewpoints(
            engine.autonomy.utility,
            poses[:, :3],
            stats.frontier_seen,
            stats.occupied_seen,
            stats.closest_occupied,
            engine.estimate.eta[:3],
            np.asarray(engine.state.visited),
            engine.feasibility(poses[:, 3]),
        )
        # Split the jointly normalised breakdown back per set.
        breakdowns, seen, start = [], [], 0
        for s in sets:
            stop = start + len(s)
            breakdowns.append(
                type(breakdown)(
                    breakdown.scores[start:stop],
                    breakdown.weights,
                    breakdown.feasibility[start:stop],
                    breakdown.utility[start:stop],
                )
            )
            seen.append(stats.frontier_seen[start:stop])
            start = stop
        # A viewpoint from which no structure is in view inspects nothing, and stereo
        # odometry fails on open water: keep such views out while others exist.
        in_view = np.isfinite(stats.closest_occupied)
        if in_view.any():
            start = 0
            for k, s in enumerate(sets):
                stop = start + len(s)
                breakdowns[k] = type(breakdown)(
                    breakdowns[k].scores,
                    breakdowns[k].weights,
                    breakdowns[k].feasibility,
                    np.where(in_view[start:stop], breakdowns[k].utility, 0.0),
                )
                start = stop
        suggestions = top_suggestions(engine.cycle, sets, breakdowns, seen, engine.autonomy.suggestions_per_set)
        suggestions = [
            s for s in suggestions if s.breakdown["feasibility"] > 0 and (s.utility > 0 or not in_view.any())
        ]
        information = max((s.frontier_seen for s in suggestions), default=0)
        return suggestions, information

    def informative(self, engine: AutonomyEngine, information: int, suggestions: list[Suggestion]) -> bool:
        """The best suggestion sees enough frontier voxels."""
        return information >= engine.autonomy.min_frontier_seen


class ClassicFrontier:
    """Yamauchi's frontier exploration (see the module docstring)."""

    name: StrategyName = "classic_frontier"
    shared = False
    frontier_rule: Literal["surface", "classic"] | None = "classic"

    def candidate_sets(self, engine: AutonomyEngine, occupied: FloatArray) -> list[ViewpointSet]:
        """One viewpoint per frontier region."""
        clusters = engine.map.frontier_clusters()
        return [self._views(engine, clusters) if clusters else _empty_frontier_set()]

    def _views(self, engine: AutonomyEngine, clusters: list[FrontierCluster]) -> ViewpointSet:
        """Yamauchi's goals: stand at a frontier region, on its free side, looking into the unknown.

        Connected frontier voxels are split into regions of at most
        ``_FRONTIER_REGION`` metres (a camera's view of open water is one connected
        frontier otherwise); each region's heading follows the mean direction to its
        unknown neighbours. The vehicle is kept back from the region on its free side,
        at the first of a few growing distances where it is clear of the (possibly
        obstacle) unknown.
        """
        view = engine.map.view
        frontier = engine.map_settings.frontier
        centres, normals = [], []
        for cluster in clusters:
            _, directions = unknown_side(view, cluster.indices, frontier)
            cells = np.floor(cluster.points / _FRONTIER_REGION).astype(np.int64)
            _, labels = np.unique(cells, axis=0, return_inverse=True)
            for label in range(labels.max() + 1):
                members = labels.ravel() == label
                if members.sum() < frontier.min_cluster_size:
                    continue
                direction = directions[members].sum(axis=0)
                if np.linalg.norm(direction) < 1e-9:
                    continue
                centres.append(cluster.points[members].mean(axis=0))
                normals.append(direction / np.linalg.norm(direction))
        if not centres:
            return _empty_frontier_set()
        centre, normal = np.array(centres), np.array(normals)
        horizontal = np.linalg.norm(normal[:, :2], axis=1)
        yaws = np.where(horizontal > 1e-6, np.arctan2(normal[:, 1], normal[:, 0]), 0.0)
        clear = engine.clearance_radius
        positions = centre - clear * normal
        pending = np.ones(len(centre), dtype=bool)
        world = engine.motion.planner.planning_world
        for back in clear * np.array([1.0, 1.5, 2.0, 3.0]):
            candidates = centre[pending] - back * normal[pending]
            ok = ~np.asarray(world.in_collision_batch(candidates, yaws[pending]), dtype=bool)
            index = np.flatnonzero(pending)[ok]
            positions[index] = candidates[ok]
            pending[index] = False
            if not pending.any():
                break
        return ViewpointSet("frontier", np.column_stack([positions, yaws]), centre)

    def rank(self, engine: AutonomyEngine, sets: list[ViewpointSet]) -> tuple[list[Suggestion], int]:
        """The nearest frontier regions first."""
        frontier = sets[-1]
        if len(frontier) == 0:
            return [], 0
        distance = np.linalg.norm(frontier.poses[:, :3] - engine.estimate.eta[:3], axis=1)
        order = np.argsort(distance, kind="stable")[: engine.autonomy.suggestions_per_set]
        suggestions = [
            Suggestion(
                f"c{engine.cycle}-frontier-{k}",
                "frontier",
                frontier.poses[i].copy(),
                frontier.targets[i].copy(),
                float(1.0 / (1.0 + distance[i])),
                {"distance": float(distance[i])},
                0,
            )
            for k, i in enumerate(order)
        ]
        return suggestions, engine.autonomy.min_frontier_seen  # informative while a frontier is left

    def informative(self, engine: AutonomyEngine, information: int, suggestions: list[Suggestion]) -> bool:
        """A frontier region is left to go to."""
        return information >= engine.autonomy.min_frontier_seen and bool(suggestions)


class GreedyNbv:
    """Receding-horizon next-best-view (see the module docstring)."""

    name: StrategyName = "greedy_nbv"
    shared = False
    frontier_rule: Literal["surface", "classic"] | None = None

    def candidate_sets(self, engine: AutonomyEngine, occupied: FloatArray) -> list[ViewpointSet]:
        """Local and global viewpoints."""
        return _local_and_global(engine, occupied)

    def rank(self, engine: AutonomyEngine, sets: list[ViewpointSet]) -> tuple[list[Suggestion], int]:
        """The one view of best ``gain * exp(-lambda * distance)``."""
        poses = np.concatenate([s.poses for s in sets]) if sets else np.empty((0, 4))
        if len(poses) == 0:
            return [], 0
        origins, directions = engine.sensor.rays(poses)
        view = engine.map.view
        result = view.cast(origins, directions, engine.sensor.settings.max_range, record=True)
        gain = view.seen_counts(
            result, np.repeat(np.arange(len(poses)), engine.sensor.rays_per_view), len(poses)
        ).unknown
        distance = np.linalg.norm(poses[:, :3] - engine.estimate.eta[:3], axis=1)
        score = gain * np.exp(-_NBV_DISTANCE_WEIGHT * distance) * (engine.feasibility(poses[:, 3]) > 0)
        best = int(np.argmax(score))
        targets = np.concatenate([s.targets for s in sets])
        suggestion = Suggestion(
            f"c{engine.cycle}-nbv-0",
            "local",
            poses[best].copy(),
            targets[best].copy(),
            float(score[best] / max(score.max(), 1e-9)),
            {"gain": float(gain[best])},
            int(gain[best]),
        )
        return [suggestion], int(gain[best])

    def informative(self, engine: AutonomyEngine, information: int, suggestions: list[Suggestion]) -> bool:
        """The best view would see enough unknown voxels."""
        return information >= engine.autonomy.min_frontier_seen


_STRATEGIES: dict[str, type[SharedAutonomy] | type[ClassicFrontier] | type[GreedyNbv]] = {
    cls.name: cls for cls in (SharedAutonomy, ClassicFrontier, GreedyNbv)
}


def make_strategy(name: StrategyName) -> Strategy:
    """The strategy of that name."""
    return _STRATEGIES[name]()
