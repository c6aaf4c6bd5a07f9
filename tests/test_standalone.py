"""The parts built from their own settings in plain Python: no YAML, no merrow.config."""

from __future__ import annotations

import numpy as np


def test_planner_from_plain_python() -> None:
    from merrow.mapping.collision import CollisionSettings, CollisionWorld
    from merrow.planner.paths import PathPlanner, PlannerSettings
    from merrow.types import Bounds

    # A vertical pile of radius 1.5 m at the origin, sampled finer than the voxels.
    resolution, radius = 0.2, 1.5
    angles = np.linspace(0.0, 2.0 * np.pi, 120, endpoint=False)
    depths = np.arange(0.0, 10.0, resolution / 2)
    a, z = np.meshgrid(angles, depths)
    pile = np.column_stack([radius * np.cos(a).ravel(), radius * np.sin(a).ravel(), z.ravel()])
    vehicle_size = (0.6, 0.5, 0.4)
    margin = 0.3
    world = CollisionWorld.from_points(pile, resolution, vehicle_size, CollisionSettings(margin=margin))
    planner = PathPlanner.from_bounds(world, Bounds(min=(-6.0, -6.0, 0.0), max=(6.0, 6.0, 10.0)), PlannerSettings(seed=3))

    start, goal = np.array([-4.0, 0.0, 5.0, 0.0]), np.array([4.0, 0.0, 5.0, 0.0])
    assert world.motion_in_collision(start[:3], 0.0, goal[:3], 0.0)  # the straight line is blocked
    result = planner.plan(start, goal)

    assert result.solved, result.message
    np.testing.assert_allclose(result.waypoints[0], start)
    np.testing.assert_allclose(result.waypoints[-1, :3], goal[:3])
    assert result.length_xyz > 8.0  # it goes around, not through
    assert planner.path_valid(result.waypoints)
    # Densely along the path the vehicle box grown by the margin is clear of the pile: its
    # centre stays at least the margin plus half the box's smaller side (less one voxel of
    # quantisation) from the surface.
    poses = np.concatenate([np.linspace(p, q, 50) for p, q in zip(result.waypoints[:-1], result.waypoints[1:])])
    assert not np.any(world.in_collision_batch(poses[:, :3], poses[:, 3]))
    distance_to_surface = np.hypot(poses[:, 0], poses[:, 1]) - radius
    assert distance_to_surface.min() > margin + 0.5 * min(vehicle_size[:2]) - resolution
