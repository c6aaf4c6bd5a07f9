"""Mapping speed: insertion, incremental frontier update, collision checks, dense ray casting,
per-view counts (also of every visited voxel, the greedy NBV gain) and frontier clustering.

Scene: a 3 m radius pile (trimesh cylinder) in the monopile scenario's bounds, seen
by the project's 160x120 depth camera (80 degree horizontal field of view, 10 m
range) from two rings of poses, 2-4 m ("close") and 4-7 m ("far") from its surface;
resolution 0.2 m. Every timed figure is the best of three passes (the machine is
shared; the load average at the end is reported). Prints one JSON object.
"""

from __future__ import annotations

import json
import os
import platform
import time

import numpy as np
import octomap
import trimesh

from merrow.frames import OPTICAL_TO_MOUNT, Pose
from merrow.mapping.collision import CollisionSettings, CollisionWorld
from merrow.mapping.frontier import FrontierSettings
from merrow.mapping.occupancy import MapSettings, OccupancyMap
from merrow.types import CameraIntrinsics, DepthFrame

RADIUS = 3.0
CENTER = np.array([0.0, 0.0, 22.0])
SETTINGS = MapSettings(
    resolution=0.2,
    max_range=10.0,
    bounds_min=(-12.0, -12.0, 14.0),
    bounds_max=(12.0, 12.0, 29.6),
    frontier=FrontierSettings(min_cluster_size=1),
)
INTRINSICS = CameraIntrinsics.from_fov(160, 120, np.radians(80.0))


def _frames(n: int, standoff: tuple[float, float]) -> list[DepthFrame]:
    mesh = trimesh.creation.cylinder(radius=RADIUS, height=20.0, sections=128)
    mesh.apply_translation(CENTER)
    optical = INTRINSICS.ray_directions()
    frames = []
    for k in range(n):
        angle = 2.0 * np.pi * k / n
        dist = RADIUS + standoff[0] + (standoff[1] - standoff[0]) * (k % 3) / 2.0
        pos = [dist * np.cos(angle), dist * np.sin(angle), 20.0 + (k % 4)]
        pose = Pose(pos, [0.0, 0.1 * ((k % 3) - 1), angle + np.pi])
        world = optical @ OPTICAL_TO_MOUNT.T @ pose.rotation.T
        loc, ray, _ = mesh.ray.intersects_location(np.tile(pose.position, (len(world), 1)), world, multiple_hits=False)
        rng = np.full(len(world), np.inf)
        np.minimum.at(rng, ray, np.linalg.norm(loc - pose.position, axis=1))
        depth = rng * optical[:, 2]
        depth[~(rng <= 10.0)] = np.nan
        frames.append(DepthFrame(0.0, pose, INTRINSICS, depth.reshape(120, 160), 10.0))
    return frames


def main() -> None:
    sets = {"close": _frames(24, (2.0, 4.0)), "far": _frames(24, (4.0, 7.0))}
    clouds_by_set = {k: [(f.points_world(), f.camera_pose.position) for f in v] for k, v in sets.items()}
    clouds = clouds_by_set["close"] + clouds_by_set["far"]
    n_points = sum(len(c[0]) for c in clouds)

    # Insertion (dedup per voxel + OctoMap + dense mirror), frontiers timed apart.
    best: dict[str, float] = {}
    frontier_ms: list[float] = []
    for _ in range(3):
        for name, series in clouds_by_set.items():
            m = OccupancyMap(SETTINGS)
            insert_s = 0.0
            for points, origin in series:
                t0 = time.perf_counter()
                result = m.insert_point_cloud(points, origin, update_frontiers=False)
                t1 = time.perf_counter()
                m.update_frontiers(result.changed)
                t2 = time.perf_counter()
                insert_s += t1 - t0
                frontier_ms.append((t2 - t1) * 1e3)
            best[name] = min(best.get(name, np.inf), insert_s)
    points_by_set = {k: sum(len(c[0]) for c in v) for k, v in clouds_by_set.items()}
    # The map used below: both rings inserted.
    m = OccupancyMap(SETTINGS)
    for points, origin in clouds:
        m.insert_point_cloud(points, origin)

    # OctoMap alone on the raw points, for reference.
    octomap_s = np.inf
    for _ in range(3):
        tree = octomap.OcTree(SETTINGS.resolution)
        t0 = time.perf_counter()
        for points, origin in clouds:
            tree.insertPointCloud(points, origin, maxrange=SETTINGS.max_range)
        octomap_s = min(octomap_s, time.perf_counter() - t0)

    # Collision checks of the vehicle box against the map's collision octree.
    world = CollisionWorld([0.6, 0.5, 0.4], CollisionSettings(margin=0.3, unknown_margin=1.0))
    t0 = time.perf_counter()
    world.update_from_map(m, vehicle_positions=[c[1] for c in clouds])
    rebuild_ms = (time.perf_counter() - t0) * 1e3
    rng = np.random.default_rng(0)
    n_checks = 50_000
    r = rng.uniform(2.0, 8.0, n_checks)
    th = rng.uniform(0.0, 2.0 * np.pi, n_checks)
    positions = np.stack([r * np.cos(th), r * np.sin(th), rng.uniform(15.0, 29.0, n_checks)], axis=1)
    yaws = rng.uniform(-np.pi, np.pi, n_checks)
    batch_s = single_s = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        hits = world.in_collision_batch(positions, yaws)
        batch_s = min(batch_s, time.perf_counter() - t0)
        t0 = time.perf_counter()
        for p, y in zip(positions[:20_000], yaws[:20_000], strict=True):
            world.in_collision(p, y)
        single_s = min(single_s, time.perf_counter() - t0)

    # Dense-view ray casting: 300 candidate viewpoints x 400 rays, 10 m range.
    n_views, n_rays = 300, 400
    vr = rng.uniform(4.0, 9.0, n_views)
    vt = rng.uniform(0.0, 2.0 * np.pi, n_views)
    view_pos = np.stack([vr * np.cos(vt), vr * np.sin(vt), rng.uniform(17.0, 27.0, n_views)], axis=1)
    look = CENTER - view_pos
    look /= np.linalg.norm(look, axis=1, keepdims=True)
    dirs = np.repeat(look, n_rays, axis=0) + rng.normal(0.0, 0.35, (n_views * n_rays, 3))
    origins = np.repeat(view_pos, n_rays, axis=0)
    m.view.cast(origins[:1000], dirs[:1000], 10.0)  # warm-up
    cast_s = cast_cpu_s = np.inf
    for _ in range(3):
        t0, c0 = time.perf_counter(), time.process_time()
        cast = m.view.cast(origins, dirs, 10.0)
        cast_s, cast_cpu_s = min(cast_s, time.perf_counter() - t0), min(cast_cpu_s, time.process_time() - c0)
    t0 = time.perf_counter()
    counts = m.view.seen_counts(cast, np.repeat(np.arange(n_views), n_rays), n_views)
    count_ms = (time.perf_counter() - t0) * 1e3
    # The greedy next-best-view gain: every visited voxel recorded, unknown ones counted.
    record_s = unknown_s = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        recorded = m.view.cast(origins, dirs, 10.0, record=True)
        t1 = time.perf_counter()
        unknown = m.view.seen_counts(recorded, np.repeat(np.arange(n_views), n_rays), n_views).unknown
        record_s, unknown_s = min(record_s, t1 - t0), min(unknown_s, time.perf_counter() - t1)
    # Frontier clustering of the map (26-connectivity, the engine's setting).
    cluster_s = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        clusters = m.frontier_clusters()
        cluster_s = min(cluster_s, time.perf_counter() - t0)

    out = {
        "insert_points_per_s": n_points / sum(best.values()),
        "insert_points_per_s_close": points_by_set["close"] / best["close"],
        "insert_points_per_s_far": points_by_set["far"] / best["far"],
        "insert_points_per_frame_close": points_by_set["close"] / 24,
        "insert_points_per_frame_far": points_by_set["far"] / 24,
        "insert_ms_per_frame": sum(best.values()) / len(clouds) * 1e3,
        "octomap_alone_points_per_s": n_points / octomap_s,
        "frontier_update_ms": float(np.median(frontier_ms)),
        "frontier_update_ms_max": float(np.max(frontier_ms)),
        "frontier_count": m.frontier_count,
        "collision_checks_per_s": n_checks / batch_s,
        "collision_single_checks_per_s": 20_000 / single_s,
        "collision_hit_fraction": float(hits.mean()),
        "collision_rebuild_ms": rebuild_ms,
        "collision_obstacle_voxels": int(len(world.obstacle_centers)),
        "raycast_voxel_steps_per_s": cast.total_steps / cast_s,
        "raycast_rays": int(len(dirs)),
        "raycast_ms": cast_s * 1e3,
        "raycast_cpu_ms": cast_cpu_s * 1e3,  # process CPU time: less sensitive to a loaded machine
        "raycast_hit_fraction": float(cast.hit.mean()),
        "seen_counts_ms": count_ms,
        "raycast_record_ms": record_s * 1e3,
        "seen_counts_record_ms": unknown_s * 1e3,
        "recorded_voxels": int(recorded.voxels.size),
        "mean_unknown_seen_per_view": float(unknown.mean()),
        "frontier_clusters_ms": cluster_s * 1e3,
        "frontier_clusters": len(clusters),
        "mean_frontier_seen_per_view": float(counts.frontier.mean()),
        "resolution_m": SETTINGS.resolution,
        "max_range_m": SETTINGS.max_range,
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "nproc": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "python": platform.python_version(),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
