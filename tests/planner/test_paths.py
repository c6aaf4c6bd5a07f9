"""OMPL path planning over the collision world: around a cylinder, through a gap, typed goal errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from merrow.config import load_vehicle
from merrow.control.checked_trajectory import build_checked_trajectory
from merrow.control.trajectory import MotionLimits
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.mapping.collision import CollisionSettings, CollisionWorld
from merrow.planner.path_types import DepthLimits, PathStatus, PlannerSettings
from merrow.planner.paths import PathPlanner

VEHICLE = load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml")
RES = 0.2


def cylinder_points(radius: float, z0: float, z1: float, center: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    th = np.linspace(0.0, 2 * np.pi, int(2 * np.pi * radius / (RES / 2)), endpoint=False)
    z = np.arange(z0, z1, RES / 2)
    t, zz = np.meshgrid(th, z)
    return np.stack(
        [center[0] + radius * np.cos(t).ravel(), center[1] + radius * np.sin(t).ravel(), zz.ravel()], axis=1
    )


def wall_with_gap(x: float, gap_y: tuple[float, float], gap_z: tuple[float, float], extent: float = 8.0) -> np.ndarray:
    y, z = np.meshgrid(np.arange(-extent, extent, RES / 2), np.arange(0.0, 12.0, RES / 2))
    y, z = y.ravel(), z.ravel()
    keep = ~((y > gap_y[0]) & (y < gap_y[1]) & (z > gap_z[0]) & (z < gap_z[1]))
    return np.stack([np.full(keep.sum(), x), y[keep], z[keep]], axis=1)


@pytest.fixture(scope="module")
def pile_world() -> CollisionWorld:
    return CollisionWorld.from_points(
        cylinder_points(3.0, 0.0, 12.0), RES, VEHICLE.size, CollisionSettings(margin=0.3, unknown_margin=1.0)
    )


def plan_settings(**changes: object) -> PlannerSettings:
    """Short planning bounded by iterations (so the machine's load cannot change it), without facing the travel.

    ``changes`` override these (e.g. a seeded plan with other caps). The wall-clock budgets are guards only.
    """
    base: dict[str, object] = {
        "time_budget": 60.0,
        "simplification_time": 20.0,
        "simplification_rounds": 2,
        "max_iterations": 800,
        "iterations_after_solution": 100,
        "face_travel_distance": 0.0,
    }
    return PlannerSettings(**(base | changes))  # type: ignore[arg-type]


def pile_planner(world: CollisionWorld, planner_settings: PlannerSettings, **kwargs: object) -> PathPlanner:
    """A planner over the 16 x 16 x 12 m box around the pile."""
    return PathPlanner(world, [-8, -8, 0], [8, 8, 12], planner_settings, **kwargs)  # type: ignore[arg-type]


def sampled_trajectory_is_safe(
    planner: PathPlanner, world: CollisionWorld, waypoints: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    checked = build_checked_trajectory(waypoints, VEHICLE.limits, planner)
    assert checked.valid, checked.check
    traj = checked.trajectory
    times = traj.check_times()
    pos, vel, acc = traj.sample_many(times)
    # Independent python-fcl octree check of every sampled point.
    cross = world.fcl_cross_check(pos[:, :3], pos[:, 3])
    assert cross.agree, cross.disagreements[:5]
    assert cross.n_collisions == 0
    assert np.all(pos[:, :3] >= planner.bounds_min - 1e-9) and np.all(pos[:, :3] <= planner.bounds_max + 1e-9)
    lim = MotionLimits.from_config(VEHICLE.limits)
    assert np.all(np.abs(vel) <= lim.velocity * 1.01)
    assert np.all(np.abs(acc) <= lim.acceleration * 1.01)
    dense = np.linspace(traj.start_time, traj.end_time, 20000)
    _, _, a = traj.sample_many(dense)
    jerk = np.abs(np.diff(a, axis=0)) / np.diff(dense)[:, None]
    assert np.all(jerk <= lim.jerk * 1.01)
    np.testing.assert_allclose(pos[-1], waypoints[-1], atol=1e-6)
    return pos, vel


def test_path_around_cylinder_is_collision_free_at_margin(pile_world: CollisionWorld) -> None:
    planner = pile_planner(
        pile_world,
        plan_settings(max_iterations=600, seed=2),
        seabed_depth=None,
    )
    start, goal = np.array([-6.0, 0.0, 6.0, 0.0]), np.array([6.0, 0.0, 6.0, math.pi])
    result = planner.plan(start, goal)
    assert result.status is PathStatus.SOLVED, result.message
    assert result.first_solution_time is not None and result.first_solution_time <= result.planning_time
    np.testing.assert_allclose(result.waypoints[0], start)
    np.testing.assert_allclose(result.waypoints[-1, :3], goal[:3])
    assert abs(math.remainder(result.waypoints[-1, 3] - goal[3], 2 * math.pi)) < 1e-9
    assert planner.path_valid(result.waypoints)
    # The straight line crosses the pile: the path must go around it (analytic lower bound).
    padded = 3.0 + 0.5 * min(VEHICLE.size[:2]) + 0.3
    arc = 2 * math.sqrt(36 - padded**2) + padded * (math.pi - 2 * math.acos(padded / 6))
    assert arc * 0.999 < result.length_xyz < arc * 1.25
    assert result.state_checks > 0 and result.motion_checks > 0
    sampled_trajectory_is_safe(planner, pile_world, result.waypoints)


def test_path_through_gap() -> None:
    world = CollisionWorld.from_points(
        wall_with_gap(0.0, (1.0, 3.0), (4.0, 6.0)), RES, VEHICLE.size, CollisionSettings(margin=0.2, unknown_margin=1.0)
    )
    planner = PathPlanner(
        world,
        [-5, -7, 0.5],
        [5, 7, 11],
        plan_settings(max_iterations=5000, iterations_after_solution=100, seed=5),
    )
    result = planner.plan([-3.0, -2.0, 8.0, 0.0], [3.0, -2.0, 2.0, 0.5])
    assert result.status is PathStatus.SOLVED, result.message
    w = result.waypoints
    # Where the path crosses the wall plane it is inside the gap.
    i = int(np.flatnonzero(np.diff(np.sign(w[:, 0])) != 0)[0])
    f = -w[i, 0] / (w[i + 1, 0] - w[i, 0])
    crossing = w[i] + f * (w[i + 1] - w[i])
    assert 1.0 < crossing[1] < 3.0 and 4.0 < crossing[2] < 6.0
    sampled_trajectory_is_safe(planner, world, w)


def test_goal_errors_are_typed_with_alternative(pile_world: CollisionWorld) -> None:
    planner = pile_planner(
        pile_world,
        plan_settings(),
        seabed_depth=None,
    )
    start = [-6.0, 0.0, 6.0, 0.0]
    # Looking at the pile from too close: inside the margin.
    inside = planner.plan(start, [3.2, 0.0, 6.0, math.pi])
    assert inside.status is PathStatus.GOAL_IN_COLLISION and inside.waypoints.shape == (0, 4)
    alt = inside.alternative_goal
    assert alt is not None and planner.is_valid(alt)
    assert (
        alt[0] > 3.2 and abs(alt[1]) < 1e-9 and abs(math.remainder(alt[3] - math.pi, 2 * math.pi)) < 1e-9
    )  # backed off along the view
    assert planner.plan(start, alt).solved
    out = planner.plan(start, [20.0, 0.0, 6.0, 0.0])
    assert out.status is PathStatus.GOAL_OUT_OF_BOUNDS
    assert planner.plan([0.0, 3.0, 6.0, 0.0], [6.0, 0.0, 6.0, 0.0]).status is PathStatus.START_INVALID
    with pytest.raises(ValueError, match="goal"):
        planner.plan(start, [1.0, 2.0, float("nan"), 0.0])
    with pytest.raises(ValueError, match="start"):
        planner.plan([1.0, 2.0], [6.0, 0.0, 6.0, 0.0])


def test_goal_in_unknown_told_apart_with_occupied_world(pile_world: CollisionWorld) -> None:
    occupied = CollisionWorld.from_points(
        cylinder_points(3.0, 0.0, 12.0), RES, VEHICLE.size, CollisionSettings(margin=0.3, unknown_margin=1.0)
    )
    unknown_block = np.stack(
        np.meshgrid(np.arange(5.0, 7.0, 0.1), np.arange(-1.0, 1.0, 0.1), np.arange(5.0, 7.0, 0.1)), -1
    ).reshape(-1, 3)
    world = CollisionWorld.from_points(
        np.vstack([occupied.obstacle_centers, unknown_block]),
        RES,
        VEHICLE.size,
        CollisionSettings(margin=0.3, unknown_margin=1.0),
    )
    planner = PathPlanner(
        world,
        [-8, -8, 0],
        [8, 8, 12],
        plan_settings(),
        occupied_world=occupied,
    )
    assert planner.plan([-6, 0, 6, 0], [6.0, 0.0, 6.0, 0.0]).status is PathStatus.GOAL_IN_UNKNOWN
    assert planner.plan([-6, 0, 6, 0], [3.3, 0.0, 6.0, 0.0]).status is PathStatus.GOAL_IN_COLLISION


def test_unreachable_goal_is_approximate() -> None:
    # Goal inside a closed hollow cylinder (a cage): valid pose, no way in.
    cage = np.vstack(
        [
            cylinder_points(2.0, 2.0, 10.0),
            *[
                np.stack([r * np.cos(t), r * np.sin(t), np.full_like(t, z)], 1)
                for z in (2.0, 9.9)
                for r in np.arange(0.0, 2.05, 0.1)
                for t in [np.linspace(0, 2 * np.pi, max(4, int(2 * np.pi * r / 0.1)), endpoint=False)]
            ],
        ]
    )
    world = CollisionWorld.from_points(cage, RES, VEHICLE.size, CollisionSettings(margin=0.2, unknown_margin=1.0))
    planner = PathPlanner(
        world,
        [-6, -6, 0.5],
        [6, 6, 11.5],
        plan_settings(max_iterations=400),
    )
    goal = [0.0, 0.0, 6.0, 0.0]
    assert planner.is_valid(goal)
    result = planner.plan([-5.0, 0.0, 6.0, 0.0], goal)
    assert result.status is PathStatus.APPROXIMATE
    assert result.goal_distance > 1.0 and planner.path_valid(result.waypoints)


def test_depth_limits_and_seabed_clearance(pile_world: CollisionWorld) -> None:
    settings = plan_settings(
        depth=DepthLimits(min_depth=4.0, seabed_clearance=2.0, max_depth=20.0), stop_at_first_solution=True
    )
    planner = pile_planner(pile_world, settings, seabed_depth=12.0)
    assert planner.bounds_min[2] == 4.0 and planner.bounds_max[2] == 10.0
    assert planner.plan([-6, 0, 6, 0], [6, 0, 2.0, 0]).status is PathStatus.GOAL_OUT_OF_BOUNDS
    assert planner.plan([-6, 0, 6, 0], [6, 0, 11.0, 0]).status is PathStatus.GOAL_OUT_OF_BOUNDS
    result = planner.plan([-6, 0, 4.5, 0], [6, 0, 9.5, 0])
    assert result.solved
    assert np.all(result.waypoints[:, 2] >= 4.0) and np.all(result.waypoints[:, 2] <= 10.0)
    with pytest.raises(ValueError, match="max_depth"):
        DepthLimits(min_depth=5.0, max_depth=3.0)


def test_seeded_plans_are_reproducible(pile_world: CollisionWorld) -> None:
    first = plan_settings(stop_at_first_solution=True, simplification_time=0.0, seed=7)
    capped = plan_settings(max_iterations=300, simplification_rounds=3, seed=7)
    results = []
    for settings in (first, capped):
        planner = pile_planner(pile_world, settings)
        a = planner.plan([-6, 0, 6, 0], [6, 0, 6, 1.0])
        b = planner.plan([-6, 0, 6, 0], [6, 0, 6, 1.0])
        assert a.solved and b.solved
        np.testing.assert_array_equal(a.waypoints, b.waypoints)
        results.append(a)
    other = pile_planner(pile_world, dataclasses.replace(first, seed=8)).plan([-6, 0, 6, 0], [6, 0, 6, 1.0])
    assert other.solved and not np.array_equal(other.waypoints, results[0].waypoints)


@pytest.mark.parametrize("name", ["informed_rrtstar", "bitstar"])
def test_informed_planners(pile_world: CollisionWorld, name: str) -> None:
    planner = pile_planner(
        pile_world,
        plan_settings(planner=name),
    )
    result = planner.plan([-6, 0, 6, 0], [6, 0, 6, math.pi])
    assert result.solved and result.planner == name
    assert planner.path_valid(result.waypoints)


def test_clearance_objective_keeps_away_from_the_pile(pile_world: CollisionWorld) -> None:
    base = plan_settings(max_iterations=400, simplification_time=0.0, seed=3)
    plain = pile_planner(pile_world, base).plan([-6, 0, 6, 0], [6, 0, 6, 0])
    careful_settings = dataclasses.replace(base, clearance_weight=5.0, clearance_reference=3.0)
    careful = pile_planner(pile_world, careful_settings).plan([-6, 0, 6, 0], [6, 0, 6, 0])
    assert plain.solved and careful.solved

    def min_radius(w: np.ndarray) -> float:
        s = np.linspace(0, 1, 50)[:, None]
        pts = np.vstack([a + s * (b - a) for a, b in zip(w[:-1, :2], w[1:, :2], strict=True)])
        return float(np.min(np.linalg.norm(pts, axis=1)))

    assert min_radius(careful.waypoints) > min_radius(plain.waypoints) + 0.3


def test_bad_settings_are_rejected() -> None:
    with pytest.raises(ValueError, match="planner"):
        plan_settings(planner="prm", time_budget=0.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="time_budget"):
        plan_settings(time_budget=0.0)


class _FailingWorld:
    """A collision world whose queries start failing after a few calls."""

    def __init__(self, world: CollisionWorld, fail_after: int) -> None:
        self._world = world
        self._calls = 0
        self._fail_after = fail_after

    def _tick(self) -> None:
        self._calls += 1
        if self._calls > self._fail_after:
            raise RuntimeError("sensor map lost")

    def in_collision(self, position: np.ndarray, yaw: float) -> bool:
        self._tick()
        return self._world.in_collision(position, yaw)

    def in_collision_batch(self, positions: np.ndarray, yaws: np.ndarray) -> np.ndarray:
        self._tick()
        return self._world.in_collision_batch(positions, yaws)

    def motion_samples(
        self, start: np.ndarray, start_yaw: float, end: np.ndarray, end_yaw: float
    ) -> tuple[np.ndarray, np.ndarray]:
        return self._world.motion_samples(start, start_yaw, end, end_yaw)

    def clearance(self, position: np.ndarray, yaw: float) -> float:
        return self._world.clearance(position, yaw)


def test_errors_inside_ompl_callbacks_come_back_typed(pile_world: CollisionWorld) -> None:
    planner = pile_planner(
        _FailingWorld(pile_world, fail_after=20),
        plan_settings(),
    )
    result = planner.plan([-6, 0, 6, 0], [6, 0, 6, 0])
    assert result.status is PathStatus.PLANNER_ERROR
    assert "sensor map lost" in result.message and result.waypoints.shape == (0, 4)


def test_start_inside_the_margin_backs_out_first(pile_world: CollisionWorld) -> None:
    planner = pile_planner(
        pile_world,
        plan_settings(),
        seabed_depth=None,
    )
    margin = pile_world.settings.margin
    # Clear of the pile but inside its margin: a disturbance pushed the vehicle there.
    radial = 3.0 + 0.5 * VEHICLE.size[0] + 0.5 * margin
    start = np.array([-radial, 0.0, 6.0, 0.0])
    assert pile_world.clearance(start[:3], 0.0) > 0 and not planner.is_valid(start)
    result = planner.plan(start, [-6.0, 0.0, 6.0, 0.0])
    assert result.solved and "backed out" in result.message
    np.testing.assert_allclose(result.waypoints[0], start)
    assert planner.is_valid(result.waypoints[1]) and np.linalg.norm(result.waypoints[1, :3] - start[:3]) <= 1.0 + 1e-9
    strict = pile_planner(
        pile_world,
        plan_settings(start_escape_distance=0.0),
        seabed_depth=None,
    )
    assert strict.plan(start, [-6.0, 0.0, 6.0, 0.0]).status is PathStatus.START_INVALID


def test_long_paths_face_the_direction_of_travel(pile_world: CollisionWorld) -> None:
    planner = pile_planner(
        pile_world,
        plan_settings(max_iterations=5000, iterations_after_solution=100, seed=3, face_travel_distance=3.0),
        seabed_depth=None,
    )
    start, goal = [-6.0, -6.0, 6.0, 0.0], [-6.0, 6.0, 6.0, math.pi]
    result = planner.plan(start, goal)
    assert result.solved and "facing the direction of travel" in result.message
    w = result.waypoints
    np.testing.assert_allclose(w[0], start)
    np.testing.assert_allclose(w[-1, :3], goal[:3])
    assert abs(math.remainder(w[-1, 3] - goal[3], 2 * math.pi)) < 1e-9
    for a, b in zip(w, w[1:], strict=False):
        step = b[:3] - a[:3]
        if np.linalg.norm(step[:2]) > 0.5:  # every travelling piece is flown nose first
            assert abs(math.remainder(math.atan2(step[1], step[0]) - a[3], 2 * math.pi)) < 1e-9
            assert a[3] == b[3]
    assert planner.path_valid(w)
    short = planner.plan(start, [-5.0, -6.0, 6.0, 1.0])
    assert "facing" not in short.message  # short moves keep their interpolated heading


def test_goal_in_unseen_water_is_refused_or_planned_to_the_edge_of_the_known_free_space() -> None:
    from merrow.mapping.occupancy import MapSettings, OccupancyMap
    from merrow.types import Bounds

    settings = MapSettings(bounds_min=(-8.0, -8.0, 0.0), bounds_max=(8.0, 8.0, 12.0))
    m = OccupancyMap(settings)
    start = np.array([-6.0, 0.0, 6.0, 0.0])
    # Rays without a return clear a fan 5 m ahead; a patch of wall off to the side is seen.
    yaw, pitch = np.meshgrid(np.radians(np.linspace(-40, 40, 81)), np.radians(np.linspace(-30, 30, 61)))
    fan = np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], axis=-1).reshape(-1, 3)
    patch = np.stack(np.meshgrid([-3.0], np.arange(1.5, 2.5, 0.05), np.arange(5.0, 7.0, 0.05)), axis=-1).reshape(-1, 3)
    m.insert_point_cloud(patch, start[:3], clear_points=start[:3] + 5.0 * fan)
    world = CollisionWorld(VEHICLE.size, CollisionSettings(margin=0.3))
    world.update_from_map(m, vehicle_positions=[start[:3]])
    planner = PathPlanner.from_bounds(
        world, Bounds(settings.bounds_min, settings.bounds_max), PlannerSettings(seed=3, face_travel_distance=0.0)
    )
    assert planner.plan(start, [-3.5, 0.0, 6.0, 0.0]).solved  # inside the cleared fan
    unseen = [2.0, 0.5, 6.0, 0.0]  # 8 m ahead: beyond where the rays cleared
    refused = planner.plan(start, unseen)
    assert refused.status is PathStatus.GOAL_IN_UNKNOWN and refused.waypoints.shape == (0, 4)
    edge = refused.alternative_goal
    assert edge is not None and planner.is_valid(edge)
    towards = np.asarray(unseen[:3]) - start[:3]
    assert abs(math.remainder(edge[3] - math.atan2(towards[1], towards[0]), 2 * math.pi)) < 1e-9  # facing it
    offset = edge[:3] - start[:3]
    assert np.linalg.norm(np.cross(offset, towards)) < 1e-6 * np.linalg.norm(towards)  # on the line there
    assert 2.0 < np.linalg.norm(offset) < 5.0
    # One step farther along the line is not valid any more: it is the edge.
    step = planner.settings.alternative_goal_step * towards / np.linalg.norm(towards)
    assert not planner.is_valid(np.array([*(edge[:3] + step), edge[3]]))
    flown = planner.plan(start, unseen, to_known_edge=True)
    assert flown.solved and flown.planned_goal is not None and np.allclose(flown.planned_goal, edge)
    assert np.allclose(flown.waypoints[-1], edge)
    # A goal next to the seen patch is in collision with structure, not in unknown space.
    assert planner.plan(start, [-3.4, 2.0, 6.0, 0.0]).status is PathStatus.GOAL_IN_COLLISION
