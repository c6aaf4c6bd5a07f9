"""Which viewpoints the motion layer can fly to, and the goal flown for each.

The planner plans only through known-free water, and most viewpoints a generator draws
(around the structure, along frontier normals) lie in water no sensor has cleared yet.
For such a viewpoint the goal flown is a stepping stone: the farthest pose the planner
accepts on the line from the vehicle to it (the edge of the known-free space on the way
there), facing the viewpoint, i.e. into the unknown, so the camera clears the way on
arrival.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from merrow.frames import FloatArray, wrap_angle
from merrow.mapping.dense_view import VoxelState
from merrow.mapping.occupancy import OccupancyMap
from merrow.planner.paths import PathPlanner
from merrow.planner.suggestions import Suggestion
from merrow.planner.viewpoints import ViewpointSet

__all__ = ["FlownGoals", "flown_goal", "flyable_sets", "near_any", "unseen_goal_steps", "viewpoint_for"]

_STONE_SAMPLES = 12  # poses tried on the line from the vehicle to a viewpoint in unknown water
_STONE_MIN_TRAVEL = 1.0  # m: a stepping stone closer to the vehicle than this is not used...
_STONE_MIN_TURN = math.radians(40.0)  # rad: ...but for turning on the spot by at least half the camera's view

FlownGoals = list[tuple[str, FloatArray, FloatArray]]
"""Per viewpoint set: its source, the viewpoints kept (N, 4) and the goals flown for them (N, 4)."""


def near_any(poses: FloatArray, goals: Sequence[FloatArray], radius: float) -> np.ndarray:
    """Which poses (N, 4) have their position within ``radius`` (m) of one of ``goals``."""
    if not goals or radius <= 0 or len(poses) == 0:
        return np.zeros(len(poses), dtype=bool)
    centres = np.array([g[:3] for g in goals], dtype=float)
    return np.any(np.linalg.norm(poses[:, None, :3] - centres[None, :, :], axis=2) < radius, axis=1)


def flyable_sets(
    sets: Sequence[ViewpointSet],
    planner: PathPlanner,
    occupancy_map: OccupancyMap,
    pose: FloatArray,
    excluded: Callable[[FloatArray], np.ndarray],
) -> tuple[list[ViewpointSet], FlownGoals]:
    """The viewpoint sets, keeping only viewpoints the motion layer can fly to.

    The returned sets hold the viewpoints themselves (what they will see is what they
    are worth); the goals flown for them are returned alongside (see :func:`flown_goal`).
    A viewpoint with no valid goal, or whose goal ``excluded`` marks (flown or refused
    already, near another vehicle's), is dropped.

    Args:
        sets: The strategy's viewpoint sets.
        planner: The path planner whose rules (bounds, depth limits, margin plus its
            padding) a goal flown must pass.
        occupancy_map: The map (stepping stones behind mapped structure are dropped).
        pose: The vehicle's estimated ``[x, y, z, roll, pitch, yaw]`` (NED m, rad).
        excluded: Which goals (N, 4) must not be flown.

    Returns:
        The kept viewpoint sets and, per set, the goals flown for them.
    """
    position = pose[:3]
    world = planner.planning_world
    reachable = getattr(world, "reachable", None)  # optional part of a PlanningWorld

    def invalid(poses: FloatArray) -> np.ndarray:
        # Cheap tests first; the (padded) collision query only for what passes them.
        p = poses[:, :3]
        mask = np.any(p < planner.bounds_min, axis=1) | np.any(p > planner.bounds_max, axis=1)
        if reachable is not None:
            mask[~mask] = ~np.asarray(reachable(p[~mask], position), dtype=bool)
        if (~mask).any():
            mask[~mask] = np.asarray(world.in_collision_batch(p[~mask], poses[~mask, 3]), dtype=bool)
        return mask

    out = []
    flown_parts: FlownGoals = []
    for views in sets:
        flown = views.poses.copy()
        bad = invalid(flown) if len(views) else np.zeros(0, dtype=bool)
        if bad.any():
            flown[bad] = _stepping_stones(views.poses[bad], position, float(pose[5]), invalid)
            bad = ~np.all(np.isfinite(flown), axis=1)
            bad[~bad] = _behind_structure(occupancy_map, flown[~bad], views.poses[~bad])
        bad = bad | excluded(np.nan_to_num(flown))
        keep = np.all((views.poses[:, :3] >= planner.bounds_min) & (views.poses[:, :3] <= planner.bounds_max), axis=1)
        keep &= ~bad
        out.append(views.subset(keep))
        flown_parts.append((views.source, views.poses[keep], flown[keep]))
    return out, flown_parts


def _stepping_stones(
    poses: FloatArray, position: FloatArray, heading: float, invalid: Callable[[FloatArray], np.ndarray]
) -> FloatArray:
    """For each viewpoint (N, 4), the farthest valid pose on its line from ``position``, facing it.

    Poses closer than ``_STONE_MIN_TRAVEL`` to the vehicle are not used (they would
    repeat where it is), except the vehicle's own position when facing the viewpoint
    turns it (from ``heading``, rad) by more than ``_STONE_MIN_TURN``: turning on the
    spot is always safe (the water around the body is carved free at any heading) and
    the camera then clears the water towards the viewpoint. Rows without a valid pose
    are nan.
    """
    fractions = np.linspace(1.0, 0.0, _STONE_SAMPLES)  # from the viewpoint back to the vehicle
    line = poses[:, :3] - position
    points = position + fractions[None, :, None] * line[:, None, :]
    travel = np.linalg.norm(points - position, axis=2)
    # Facing the viewpoint (into the unknown); its own heading when it lies straight above / below.
    facing = np.where(np.hypot(line[:, 0], line[:, 1]) > 0.5, np.arctan2(line[:, 1], line[:, 0]), poses[:, 3])
    yaws = np.broadcast_to(facing[:, None], travel.shape)
    flat = np.concatenate([points.reshape(-1, 3), yaws.reshape(-1, 1)], axis=1)
    turn = np.abs(wrap_angle(facing - heading))
    usable = travel >= _STONE_MIN_TRAVEL
    usable[:, -1] = turn > _STONE_MIN_TURN
    ok = (~invalid(flat)).reshape(travel.shape) & usable
    rows = np.flatnonzero(ok.any(axis=1))
    first = np.argmax(ok, axis=1)
    out = np.full((len(poses), 4), np.nan)
    out[rows, :3] = points[rows, first[rows]]
    out[rows, 3] = facing[rows]
    return out


def _behind_structure(occupancy_map: OccupancyMap, stones: FloatArray, viewpoints: FloatArray) -> np.ndarray:
    """Which viewpoints lie behind mapped structure seen from their stepping stone (N,).

    A stepping stone leads on towards its viewpoint; one behind a mapped surface (e.g.
    in a structure's unseen inside) cannot be reached that way.
    """
    out = np.zeros(len(stones), dtype=bool)
    line = viewpoints[:, :3] - stones[:, :3]
    length = np.linalg.norm(line, axis=1)
    moved = length > 1e-9
    if moved.any():
        cast = occupancy_map.view.cast(stones[moved, :3], line[moved], length[moved])
        out[moved] = cast.hit & (cast.hit_state == VoxelState.OCCUPIED)
    return out


def flown_goal(flown_parts: FlownGoals, suggestion: Suggestion) -> Suggestion:
    """The suggestion with its goal replaced by the goal flown for its viewpoint (see :func:`flyable_sets`)."""
    for source, views, flown in flown_parts:
        if source != suggestion.source:
            continue
        match = np.flatnonzero(np.all(views == suggestion.goal, axis=1))
        if len(match):
            goal = flown[match[0]]
            return suggestion if np.array_equal(goal, suggestion.goal) else replace(suggestion, goal=goal.copy())
    return suggestion


def viewpoint_for(flown_parts: FlownGoals, goal: FloatArray) -> FloatArray | None:
    """The position (3,) of the viewpoint whose stepping stone ``goal`` is, or None (it is a viewpoint itself)."""
    for _, views, flown in flown_parts:
        match = np.flatnonzero(np.all(flown == goal, axis=1))
        if len(match) and not np.array_equal(views[match[0]], goal):
            return views[match[0], :3].copy()
    return None


def unseen_goal_steps(goal: FloatArray, here: FloatArray, edge: FloatArray | None) -> list[tuple[FloatArray, str]]:
    """What to fly, best first, for a goal ``[x, y, z, yaw]`` in water no sensor has cleared.

    The edge of the cleared water towards it (``edge``, facing it) if there is one, then a
    turn on the spot at ``here`` to face it; each with a few words for the log.
    """
    towards = np.asarray(goal[:3], dtype=float) - here[:3]
    turn = np.array([*here[:3], math.atan2(towards[1], towards[0])])
    steps = [(edge, "flying to its edge")] if edge is not None else []
    return [*steps, (turn, "turning to face it")]
