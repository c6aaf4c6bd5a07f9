"""Collision world: coal against python-fcl, swept checks, clearance, unknown policy."""

from __future__ import annotations

import numpy as np
import pytest

from merrow.mapping.collision import CollisionSettings, CollisionWorld
from merrow.mapping.dense_view import VoxelState
from merrow.mapping.occupancy import MapSettings, OccupancyMap
from merrow.planner.lookahead import Lookahead
from merrow.planner.path_types import PathStatus, PlannerSettings
from merrow.planner.paths import PathPlanner

VEHICLE = np.array([0.6, 0.5, 0.4])


def _shell_points(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    th = rng.uniform(0.0, 2.0 * np.pi, 30_000)
    z = rng.uniform(1.0, 9.0, 30_000)
    return np.stack([2.0 * np.cos(th), 2.0 * np.sin(th), z], axis=1)


@pytest.fixture(scope="module")
def world() -> CollisionWorld:
    return CollisionWorld.from_points(_shell_points(), 0.2, VEHICLE, CollisionSettings(margin=0.3, unknown_margin=1.0))


def test_coal_and_fcl_agree_on_random_poses(world: CollisionWorld) -> None:
    rng = np.random.default_rng(7)
    n = 1500
    r = rng.uniform(0.5, 3.5, n)
    th = rng.uniform(0.0, 2.0 * np.pi, n)
    positions = np.stack([r * np.cos(th), r * np.sin(th), rng.uniform(0.0, 10.0, n)], axis=1)
    yaws = rng.uniform(-np.pi, np.pi, n)
    check = world.fcl_cross_check(positions, yaws)
    assert check.n_poses == n and check.agree, f"disagree at {check.disagreements[:10]}"
    assert 0.2 * n < check.n_collisions < 0.8 * n  # both outcomes well represented


def test_box_against_a_single_voxel() -> None:
    w = CollisionWorld.from_points(
        [[2.1, 0.1, 0.1]], 0.2, [1.0, 1.0, 1.0], CollisionSettings(margin=0.3, unknown_margin=1.0)
    )
    # voxel spans x in [2.0, 2.2]; box half length 0.5 plus margin 0.3 reaches x + 0.8
    assert w.in_collision([1.25, 0.1, 0.1], 0.0)
    assert not w.in_collision([1.15, 0.1, 0.1], 0.0)
    assert w.in_collision([1.15, 0.1, 0.1], np.pi / 4)  # the turned corner reaches farther
    assert w.clearance([1.0, 0.1, 0.1], 0.0) == pytest.approx(0.5, abs=1e-6)
    assert w.clearance([2.0, 0.1, 0.1], 0.0) < 0.0
    assert CollisionWorld([1.0, 1.0, 1.0]).clearance([0.0, 0.0, 0.0], 0.0) == float("inf")


def test_batch_matches_single_queries(world: CollisionWorld) -> None:
    rng = np.random.default_rng(2)
    positions = rng.uniform([-3, -3, 0], [3, 3, 10], (200, 3))
    yaws = rng.uniform(-np.pi, np.pi, 200)
    batch = world.in_collision_batch(positions, yaws)
    assert np.array_equal(batch, [world.in_collision(p, y) for p, y in zip(positions, yaws, strict=True)])


def test_swept_check_catches_a_thin_wall_between_free_ends() -> None:
    ys, zs = np.meshgrid(np.arange(-3, 3, 0.1), np.arange(-3, 3, 0.1))
    wall = np.stack([np.full(ys.size, 0.1), ys.ravel(), zs.ravel()], axis=1)
    w = CollisionWorld.from_points(wall, 0.2, VEHICLE, CollisionSettings(margin=0.1, unknown_margin=1.0))
    start, end = np.array([-1.0, 0.0, 0.0]), np.array([1.2, 0.0, 0.0])
    assert not w.in_collision(start, 0.0) and not w.in_collision(end, 0.0)
    assert w.motion_in_collision(start, 0.0, end, 0.0)
    assert not w.motion_in_collision(start, 0.0, start + [0.0, 2.0, 0.0], 1.0)
    positions, yaws = w.motion_samples(start, 0.0, end, 3.0)
    assert np.max(np.linalg.norm(np.diff(positions, axis=0), axis=1)) <= w.swept_step + 1e-12
    assert w.swept_step == pytest.approx(0.05)
    assert np.max(np.abs(np.diff(yaws))) <= w.settings.swept_yaw_step + 1e-12


def test_unknown_is_an_obstacle_except_where_sensors_or_the_vehicle_cleared_it(
    cyl, small_settings: MapSettings, front_frame
) -> None:
    m = OccupancyMap(small_settings)
    vehicle_at = front_frame.camera_pose.position
    blind = CollisionWorld(VEHICLE, CollisionSettings(margin=0.3))
    blind.update_from_map(m, vehicle_positions=[vehicle_at])
    # Nothing seen yet: only the vehicle's own water is free.
    assert not blind.in_collision(vehicle_at, 0.0) and not blind.in_collision(vehicle_at, 0.8)
    assert blind.in_collision(vehicle_at + [1.5, 0.0, 0.0], 0.0)
    far = np.array([-7.0, 7.0, 0.0])  # unknown, far from everything: an obstacle too
    assert blind.in_collision(far, 0.0)
    m.insert_depth_frame(front_frame)
    strict = CollisionWorld(VEHICLE, CollisionSettings(margin=0.3))
    strict.update_from_map(m, vehicle_positions=[vehicle_at])
    behind = cyl.center + [0.0, cyl.radius + 0.3, 0.0]  # the unseen flank, close to the pile
    assert strict.in_collision(cyl.center, 0.0) and strict.in_collision(behind, 0.0) and strict.in_collision(far, 0.0)
    assert not strict.in_collision(vehicle_at, 0.0)
    assert not strict.in_collision(vehicle_at + [1.5, 0.0, 0.0], 0.0)  # seen free water, towards the pile
    assert strict.in_collision(cyl.center - [cyl.radius, 0.0, 0.0], 0.0)  # the seen surface
    assert strict.hits_occupied(cyl.center - [cyl.radius, 0.0, 0.0], 0.0)
    assert strict.hits_occupied(far, 0.0) is False  # blocked by unknown space, not by structure
    assert CollisionWorld.from_points([[0.0, 0.0, 0.0]], 0.2, VEHICLE).hits_occupied(far, 0.0) is None
    # The octree holds only the shell of unknown around the cleared water, not the whole volume.
    unknown = int((m.view.state == VoxelState.UNKNOWN).sum())
    assert len(strict.obstacle_centers) < unknown / 10
    # The former rule, kept by name: unknown only near the structure; and no unknown at all.
    near = CollisionWorld(VEHICLE, CollisionSettings(unknown="near_structure", margin=0.3, unknown_margin=1.0))
    near.update_from_map(m, vehicle_positions=[vehicle_at])
    lenient = CollisionWorld(VEHICLE, CollisionSettings(unknown="passable", margin=0.3))
    lenient.update_from_map(m)
    assert near.in_collision(behind, 0.0) and not near.in_collision(far, 0.0)
    assert not lenient.in_collision(cyl.center, 0.0) and not lenient.in_collision(behind, 0.0)
    with pytest.raises(ValueError, match="unknown"):
        CollisionSettings(unknown="maybe")  # type: ignore[arg-type]


def test_the_vehicle_water_is_free_at_every_heading(small_settings: MapSettings) -> None:
    m = OccupancyMap(small_settings)
    at = np.array([-4.0, 1.0, 5.0])
    world = CollisionWorld(VEHICLE, CollisionSettings(margin=0.5))
    world.update_from_map(m, vehicle_positions=[at])
    yaws = np.linspace(-np.pi, np.pi, 73)
    assert not world.in_collision_batch(np.tile(at, (len(yaws), 1)), yaws).any()
    assert world.in_collision(at + [0.0, 0.0, 1.0], 0.0)  # a metre below: never been there
    assert world.map_revision == m.revision


def _hollow_sphere_map(settings: MapSettings, centre: np.ndarray, radius: float) -> OccupancyMap:
    """A closed sphere surface seen from six sides; its inside stays unknown."""
    m = OccupancyMap(settings)
    rng = np.random.default_rng(3)
    normals = rng.normal(size=(40_000, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    for axis in np.vstack([np.eye(3), -np.eye(3)]):
        facing = normals @ axis > 0.3
        m.insert_point_cloud(centre + radius * normals[facing], centre + 5.0 * axis)
    return m


def test_water_enclosed_by_the_structure_is_unreachable_and_refused_by_the_planner(small_settings: MapSettings) -> None:
    centre = np.array([0.0, 0.0, 5.0])
    m = _hollow_sphere_map(small_settings, centre, 2.5)
    outside = centre + [-5.0, 0.0, 0.0]
    world = CollisionWorld(VEHICLE, CollisionSettings(unknown="near_structure", unknown_margin=0.6, margin=0.3))
    world.update_from_map(m, vehicle_positions=[outside])
    assert not world.in_collision(centre, 0.0)  # the unseen inside is passable water...
    assert not world.reachable([centre], outside)[0]  # ...but there is no way in
    assert world.reachable([outside + [0.0, 2.0, 0.0], [-7.0, 7.0, 0.0], [30.0, 0.0, 0.0]], outside).all()
    assert not world.reachable([centre + [-2.5, 0.0, 0.0]], outside)[0]  # on the surface: nowhere to be
    assert world.with_margin(0.8).reachable([centre], outside)[0] == world.reachable([centre], outside)[0]
    assert CollisionWorld(VEHICLE).reachable([centre], outside).all()  # no map yet: nothing is known
    planner = PathPlanner(
        world,
        small_settings.bounds_min,
        small_settings.bounds_max,
        PlannerSettings(
            max_iterations=50,
            seed=1,
            time_budget=0.5,
            simplification_time=0.3,
            simplification_rounds=None,
            iterations_after_solution=None,
            face_travel_distance=0.0,
        ),
    )
    refused = planner.plan([*outside, 0.0], [*centre, 0.0])
    assert refused.status is PathStatus.GOAL_UNREACHABLE and refused.state_checks == 0  # refused without a search


def test_bad_input_is_rejected() -> None:
    with pytest.raises(ValueError, match="vehicle_size"):
        CollisionWorld([1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="margin"):
        CollisionSettings(margin=-0.1, unknown_margin=1.0)
    w = CollisionWorld(VEHICLE, CollisionSettings(margin=0.3, unknown_margin=1.0))
    with pytest.raises(ValueError, match="shape"):
        w.in_collision_batch(np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="resolution"):
        w.set_obstacles(np.zeros((1, 3)), 0.0)
    with pytest.raises(ValueError, match="finite"):
        w.in_collision([np.nan, 0.0, 0.0], 0.0)
    with pytest.raises(ValueError, match="finite"):
        w.in_collision_batch(np.zeros((2, 3)), [0.0, np.inf])


def test_unknown_space_is_kept_at_the_unknown_clearance_and_structure_at_the_full_margin(
    small_settings: MapSettings,
) -> None:
    settings = CollisionSettings(margin=0.5, unknown_clearance=0.1)
    centre = np.array([0.0, 0.0, 5.0])
    seen = OccupancyMap(small_settings)
    seen.mark_free_box(centre, [2.0, 1.5, 1.5])  # cleared water, unknown beyond it
    wall = OccupancyMap(small_settings)
    wall.mark_free_box(centre, [2.0, 1.5, 1.5])
    free = seen.view.state[:, seen.view.index_of(centre)[0][1], seen.view.index_of(centre)[0][2]] == VoxelState.FREE
    edge = seen.view.origin[0] + (np.flatnonzero(free)[-1] + 1) * seen.view.resolution  # first unknown voxel's face
    ys, zs = np.meshgrid(np.arange(-1.4, 1.4, 0.1), np.arange(3.6, 6.4, 0.1))
    face = np.stack([np.full(ys.size, edge + 0.05), ys.ravel(), zs.ravel()], axis=1)
    wall.insert_point_cloud(face, centre)  # the same water, but structure at the edge
    hit = tuple(wall.view.index_of(np.array([edge + 0.05, 0.0, 5.0]))[0])
    assert wall.view.state[hit] == VoxelState.OCCUPIED and seen.view.state[hit] == VoxelState.UNKNOWN
    # The box front 0.3 m from the edge: outside the unknown clearance, inside the margin.
    at = np.array([edge - 0.5 * VEHICLE[0] - 0.3, 0.0, 5.0])
    worlds = {}
    for name, m in (("unknown", seen), ("structure", wall)):
        worlds[name] = CollisionWorld(VEHICLE, settings)
        worlds[name].update_from_map(m, vehicle_positions=[centre])
    assert not worlds["unknown"].in_collision(at, 0.0)
    assert worlds["structure"].in_collision(at, 0.0) and worlds["structure"].hits_occupied(at, 0.0)
    assert worlds["unknown"].in_collision(at + [0.25, 0.0, 0.0], 0.0)  # 0.05 m from unknown
    # The margin in force grows with the navigation error, the unknown clearance with it.
    grown = worlds["unknown"].with_margin(0.8)
    assert grown.settings.unknown_clearance == pytest.approx(0.4)
    assert grown.in_collision(at, 0.0)
    assert worlds["unknown"].with_margin(0.5).in_collision(at, 0.0) is False
    # The clearance counts against the margin: 0.3 m from unknown is 0.7 m of 0.5 m kept.
    assert worlds["unknown"].clearance(at, 0.0) == pytest.approx(0.3 + 0.4, abs=1e-6)
    assert worlds["structure"].clearance(at, 0.0) == pytest.approx(0.3, abs=1e-6)
    # The look-ahead's free distance follows the same rule.
    for name, m, expected in (("unknown", seen, 0.3 - 0.1), ("structure", wall, 0.3 - 0.5)):
        ahead = Lookahead(m.view, VEHICLE, lambda: 0.5, unknown_clearance=lambda: 0.1)
        assert ahead.free_distance(at, 0.0, np.array([1.0, 0.0, 0.0]), 5.0) == pytest.approx(expected, abs=1e-3), name
