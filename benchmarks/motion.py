"""Benchmark of the safe motion layer: OMPL RRT* paths, ruckig trajectories, re-checks.

Standard problem: a 5 m radius pile (0.2 m voxels), start and goal on opposite sides
9 m from its axis, yaw change of pi. Plus the gravity-base scenario map (structure
surface from the scene). Prints one JSON object.
"""

from __future__ import annotations

import json
import logging
import math
import os
import platform
import time
from typing import Any

import numpy as np

from merrow.config import load_scenario
from merrow.control.checked_trajectory import build_checked_trajectory
from merrow.control.trajectory import RuckigTrajectory
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.mapping.collision import CollisionSettings, CollisionWorld
from merrow.planner.path_types import PlannerSettings
from merrow.planner.paths import PathPlanner
from merrow.sim.scene import Scene

RES = 0.2
MARGIN = 0.3


FIRST_SOLUTION: dict[str, Any] = {"stop_at_first_solution": True, "simplification_time": 0.0, "time_budget": 1.0}
"""Time to a first solution: stop there, no simplification."""
SHORT_RUN: dict[str, Any] = {"time_budget": 0.5, "simplification_time": 0.3}
"""The path quality of a short run: 0.5 s of RRT* and 0.3 s of simplification."""


def wall_clock_settings(**fields: Any) -> PlannerSettings:
    """Planner settings bounded by time budgets only (no iteration caps): what this benchmark times.

    Facing is off (``face_travel_distance=0``) so a path's yaw is what RRT* found.
    """
    return PlannerSettings(
        simplification_rounds=None,
        max_iterations=None,
        iterations_after_solution=None,
        face_travel_distance=0.0,
        **fields,
    )


def pile_points(radius: float = 5.0, z0: float = 0.0, z1: float = 20.0) -> np.ndarray:
    th = np.linspace(0.0, 2 * np.pi, int(2 * np.pi * radius / 0.1), endpoint=False)
    t, z = np.meshgrid(th, np.arange(z0, z1, 0.1))
    return np.stack([radius * np.cos(t).ravel(), radius * np.sin(t).ravel(), z.ravel()], axis=1)


def analytic_optimum(
    world: CollisionWorld, d: float, yaw_change: float, yaw_scale: float, margin: float
) -> tuple[float, float]:
    """Shortest path around the padded pile: tangent lines plus arc, yaw as a fourth axis.

    The padded radius is the outermost voxel face plus half the vehicle's shorter side
    plus the margin (a lower bound: the voxel surface is not a perfect circle).
    """
    centers = world.obstacle_centers
    r_vox = float(np.max(np.linalg.norm(centers[:, :2], axis=1))) + 0.5 * RES
    padded = r_vox + 0.5 * float(np.min(world.vehicle_size[:2])) + margin
    xy = 2 * math.sqrt(d * d - padded * padded) + padded * (math.pi - 2 * math.acos(padded / d))
    return math.hypot(xy, yaw_scale * yaw_change), xy


def sampled_collisions(
    planner: PathPlanner, world: CollisionWorld, waypoints: np.ndarray, limits: object
) -> tuple[int, int, int, bool]:
    checked = build_checked_trajectory(waypoints, limits, planner)  # type: ignore[arg-type]
    traj = checked.trajectory
    pos, _, _ = traj.sample_many(traj.check_times())
    coal_hits = int(np.count_nonzero(world.in_collision_batch(pos[:, :3], pos[:, 3])))
    cross = world.fcl_cross_check(pos[:, :3], pos[:, 3])
    return coal_hits, int(len(pos)), int(cross.disagreements.size), checked.valid


def main() -> None:
    logging.basicConfig(level=logging.WARNING)
    scenario = load_scenario(LAUNCH_CONFIGS_DIR / "scenarios" / "gravity_base.yaml")
    vehicle = scenario.vehicle
    out: dict[str, object] = {
        "platform": platform.platform(),
        "nproc": os.cpu_count(),
        "python": platform.python_version(),
    }

    # --- standard problem: opposite sides of a 5 m radius pile ---------------------
    world = CollisionWorld.from_points(
        pile_points(), RES, vehicle.size, CollisionSettings(margin=MARGIN, unknown_margin=1.0)
    )
    lo, hi = [-12.0, -12.0, 1.0], [12.0, 12.0, 19.0]
    start, goal = np.array([-9.0, 0.0, 10.0, 0.0]), np.array([9.0, 0.0, 10.0, math.pi])
    defaults = wall_clock_settings(**SHORT_RUN)
    optimum, optimum_xy = analytic_optimum(world, 9.0, math.pi, defaults.yaw_scale, MARGIN)
    # The planner's own checks use the margin plus the planning padding.
    optimum_padded, _ = analytic_optimum(world, 9.0, math.pi, defaults.yaw_scale, MARGIN + defaults.planning_padding)

    first_ms = []
    for seed in range(1, 31):
        planner = PathPlanner(
            world,
            lo,
            hi,
            wall_clock_settings(seed=seed, **FIRST_SOLUTION),
        )
        r = planner.plan(start, goal)
        if r.solved:
            first_ms.append(r.planning_time * 1e3)
    out["rrtstar_first_solution_ms_median"] = float(np.median(first_ms))
    out["rrtstar_first_solution_ms_p90"] = float(np.percentile(first_ms, 90))
    out["rrtstar_first_solution_success"] = f"{len(first_ms)}/30"

    runs: dict[str, list] = {"rrtstar": [], "informed_rrtstar": [], "bitstar": []}
    checks_per_s, motions_per_s = [], []
    collisions = samples = disagreements = 0
    invalid_trajectories = 0
    for name, seeds in (("rrtstar", range(1, 8)), ("informed_rrtstar", range(1, 4)), ("bitstar", range(1, 4))):
        for seed in seeds:
            planner = PathPlanner(
                world,
                lo,
                hi,
                wall_clock_settings(planner=name, seed=seed, **SHORT_RUN),
            )
            r = planner.plan(start, goal)
            if not r.solved:
                continue
            runs[name].append(r)
            if name == "rrtstar":
                checks_per_s.append(r.pose_checks / r.planning_time)
                motions_per_s.append(r.motion_checks / r.planning_time)
            c, n, d, valid = sampled_collisions(planner, world, r.waypoints, vehicle.limits)
            collisions, samples, disagreements = collisions + c, samples + n, disagreements + d
            invalid_trajectories += int(not valid)
    # Reference optimum: the best of a long run (RRT*, 4 s + 1 s simplification) and every run above.
    long_planner = PathPlanner(
        world,
        lo,
        hi,
        wall_clock_settings(planner="rrtstar", seed=11, time_budget=4.0, simplification_time=1.0),
    )
    long = long_planner.plan(start, goal)
    best = min([long.length] + [r.length for rs in runs.values() for r in rs])
    out["reference_length_long_run"] = long.length
    out["reference_length_best_seen"] = best
    out["analytic_lower_bound_length"] = optimum
    out["analytic_lower_bound_length_xy"] = optimum_xy
    out["analytic_lower_bound_length_planning_margin"] = optimum_padded
    for name, rs in runs.items():
        lengths = np.array([r.length for r in rs])
        key = "path_length_ratio" if name == "rrtstar" else f"path_length_ratio_{name}"
        out[key] = float(np.median(lengths) / best)
        out[f"{key}_vs_analytic"] = float(np.median(lengths) / optimum)
        out[f"{key}_vs_analytic_planning_margin"] = float(np.median(lengths) / optimum_padded)
        out[f"{key}_max"] = float(np.max(lengths) / best)
        out[f"{name}_runs"] = len(rs)
    out["planner_collision_checks_per_s"] = float(np.median(checks_per_s))
    out["planner_motion_checks_per_s"] = float(np.median(motions_per_s))

    # --- trajectory generation ------------------------------------------------------
    rng = np.random.default_rng(0)
    times, checked_times = [], []
    for _ in range(200):
        wps = np.cumsum(rng.uniform(-3, 3, (10, 4)), axis=0)
        t0 = time.perf_counter()
        RuckigTrajectory.from_waypoints(wps, vehicle.limits)
        times.append(time.perf_counter() - t0)
    path = runs["rrtstar"][0].waypoints
    check_planner = PathPlanner(world, lo, hi)
    for _ in range(10):
        t0 = time.perf_counter()
        build_checked_trajectory(path, vehicle.limits, check_planner)
        checked_times.append(time.perf_counter() - t0)
    out["trajectory_ms_10_waypoints"] = float(np.median(times) * 1e3)
    out["trajectory_ms_10_waypoints_p99"] = float(np.percentile(times, 99) * 1e3)
    out["checked_trajectory_ms_pile_path"] = float(np.median(checked_times) * 1e3)

    # --- gravity-base scenario map --------------------------------------------------
    scene = Scene.from_scenario(scenario)
    surface = scene.surface_samples(0.1, scenario.bounds)
    seabed = scenario.water.depth if scenario.water.seabed else None
    gb_world = CollisionWorld.from_points(
        surface.points, RES, vehicle.size, CollisionSettings(margin=MARGIN, unknown_margin=1.0)
    )
    x0 = np.array([*scenario.initial_pose.position, 0.0])
    goals = [
        [13.0, 0.0, 32.0, math.pi],
        [0.0, 12.0, 40.0, -math.pi / 2],
        [9.0, -9.0, 36.0, 2.4],
        [-2.0, -13.0, 29.0, math.pi / 2],
    ]
    gb_first, gb_solved, gb_lengths = [], 0, []
    for i, g in enumerate(goals):
        planner = PathPlanner.from_bounds(
            gb_world,
            scenario.bounds,
            seabed_depth=seabed,
            settings=wall_clock_settings(seed=i + 1, **FIRST_SOLUTION),
        )
        r = planner.plan(x0, g)
        if r.solved:
            gb_first.append(r.planning_time * 1e3)
        planner = PathPlanner.from_bounds(
            gb_world,
            scenario.bounds,
            seabed_depth=seabed,
            settings=wall_clock_settings(seed=i + 1, **SHORT_RUN),
        )
        r = planner.plan(x0, g)
        if r.solved:
            gb_solved += 1
            gb_lengths.append(r.length_xyz)
            c, n, d, valid = sampled_collisions(planner, gb_world, r.waypoints, vehicle.limits)
            collisions, samples, disagreements = collisions + c, samples + n, disagreements + d
            invalid_trajectories += int(not valid)
    out["gravity_base_obstacle_voxels"] = int(len(gb_world.obstacle_centers))
    out["gravity_base_rrtstar_first_solution_ms_median"] = float(np.median(gb_first)) if gb_first else None
    out["gravity_base_solved"] = f"{gb_solved}/{len(goals)}"
    out["gravity_base_path_lengths_m"] = gb_lengths
    out["sampled_trajectory_collisions"] = collisions
    out["sampled_trajectory_points_checked"] = samples
    out["sampled_trajectory_fcl_disagreements"] = disagreements
    out["trajectories_failing_recheck"] = invalid_trajectories
    print(json.dumps(out))


if __name__ == "__main__":
    main()
