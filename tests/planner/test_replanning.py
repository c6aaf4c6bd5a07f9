"""Replanning when the map changes: re-validate, replan with velocity continuity, or stop and hold."""

from __future__ import annotations

import numpy as np

from merrow.config import load_vehicle
from merrow.control.checked_trajectory import check_trajectory
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.mapping.collision import CollisionSettings, CollisionWorld
from merrow.planner.path_types import PlannerSettings
from merrow.planner.paths import PathPlanner
from merrow.planner.replanning import MotionMode, ReplanSettings, SafeMotion

VEHICLE = load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml")
RES = 0.2


def cylinder_points(radius: float, z0: float, z1: float) -> np.ndarray:
    """Points on the surface of a vertical cylinder about the z axis (NED, m)."""
    th = np.linspace(0.0, 2 * np.pi, int(2 * np.pi * radius / (RES / 2)), endpoint=False)
    zs = np.arange(z0, z1, RES / 2)
    t, zz = np.meshgrid(th, zs)
    return np.stack([radius * np.cos(t).ravel(), radius * np.sin(t).ravel(), zz.ravel()], axis=1)


def block(lo: list[float], hi: list[float]) -> np.ndarray:
    axes = [np.arange(a, b, RES / 2) for a, b in zip(lo, hi, strict=True)]
    return np.stack(np.meshgrid(*axes), -1).reshape(-1, 3)


def make_motion(
    points: np.ndarray,
    low: list[float],
    high: list[float],
    seed: int,
    simplification_time: float,
    replan_budget: float | None,
) -> tuple[CollisionWorld, SafeMotion]:
    """Safe motion over the map of ``points`` in the box ``low``..``high`` (iteration-bounded, seeded plans)."""
    world = CollisionWorld.from_points(points, RES, VEHICLE.size, CollisionSettings(margin=0.3, unknown_margin=1.0))
    planner = PathPlanner(
        world,
        low,
        high,
        PlannerSettings(
            time_budget=30.0,
            max_iterations=5000,
            iterations_after_solution=100,
            simplification_time=simplification_time,
            seed=seed,
            simplification_rounds=None,
            face_travel_distance=0.0,
        ),
    )
    return world, SafeMotion(planner, VEHICLE.limits, ReplanSettings(time_budget=replan_budget))


def open_water() -> tuple[CollisionWorld, SafeMotion]:
    """Open water with something far away (a non-empty map); replanning without a time budget."""
    far = block([20, 20, 1], [20.4, 20.4, 1.4])
    return make_motion(far, [-10, -10, 1], [25, 25, 10], seed=4, simplification_time=0.1, replan_budget=None)


def around_the_pile() -> tuple[CollisionWorld, SafeMotion]:
    """A 3 m pile from 0 to 12 m depth; replanning within 0.2 s."""
    pile = cylinder_points(3.0, 0.0, 12.0)
    return make_motion(pile, [-9, -9, 0.5], [9, 9, 11.5], seed=2, simplification_time=0.3, replan_budget=0.2)


def test_obstacle_on_the_path_triggers_replan_with_velocity_continuity() -> None:
    world, motion = open_water()
    first = motion.set_goal(0.0, [8.0, 0.0, 5.0, 0.0], [-8.0, 0.0, 5.0, 0.0])
    assert first.mode is MotionMode.FOLLOWING and first.replanned
    old = first.trajectory
    assert old is not None and len(first.path.waypoints) == 2  # free water: straight line
    # Nothing changed: no replanning.
    assert not motion.update(5.0).replanned
    # A block appears across the straight line ahead of the vehicle.
    world.set_obstacles(np.vstack([world.obstacle_centers, block([1.0, -2.0, 3.0], [2.0, 2.0, 7.0])]), RES)
    assert not check_trajectory(old, motion.planner, t_from=10.0).valid
    t = 10.0
    before = old.sample(t)
    update = motion.update(t)
    assert update.replanned and update.mode is MotionMode.FOLLOWING, update.reason
    new = update.trajectory
    assert new is not None and new is not old
    after = new.sample(t)
    np.testing.assert_allclose(after.position, before.position, atol=1e-9)
    np.testing.assert_allclose(after.velocity, before.velocity, atol=1e-9)
    assert check_trajectory(new, motion.planner, t_from=t).valid
    pos, _, _ = new.sample_many(new.check_times(t_from=t))
    cross = world.fcl_cross_check(pos[:, :3], pos[:, 3])
    assert cross.agree and cross.n_collisions == 0
    np.testing.assert_allclose(new.sample(new.end_time).position[:3], [8.0, 0.0, 5.0], atol=1e-6)
    assert motion.update(new.end_time + 1.0).mode is MotionMode.ARRIVED


def test_blocked_goal_brings_vehicle_to_a_safe_stop_and_hold() -> None:
    world, motion = open_water()
    motion.set_goal(0.0, [8.0, 0.0, 5.0, 0.0], [-8.0, 0.0, 5.0, 0.0])
    # The goal itself becomes occupied.
    world.set_obstacles(np.vstack([world.obstacle_centers, block([7.0, -1.0, 4.0], [9.0, 1.0, 6.0])]), RES)
    update = motion.update(6.0)
    assert update.mode is MotionMode.HOLDING and update.replanned
    assert "goal_in_collision" in update.reason
    brake = update.trajectory
    assert brake is not None and brake.braked
    end = brake.sample(brake.end_time + 5.0)
    np.testing.assert_allclose(end.velocity, 0.0, atol=1e-9)
    assert check_trajectory(brake, motion.planner).valid
    # Still blocked: holding continues without a change of map.
    assert not motion.update(8.0).replanned
    # The obstacle is gone again (map rebuilt): the goal is reached after all.
    world.set_obstacles(block([20, 20, 1], [20.4, 20.4, 1.4]), RES)
    resumed = motion.update(9.0)
    assert resumed.mode is MotionMode.FOLLOWING and resumed.replanned, resumed.reason
    np.testing.assert_allclose(resumed.trajectory.sample(9.0).position, brake.sample(9.0).position, atol=1e-9)
    np.testing.assert_allclose(
        resumed.trajectory.sample(resumed.trajectory.end_time).position[:3], [8.0, 0.0, 5.0], atol=1e-6
    )


def test_a_vehicle_pushed_into_the_margin_backs_out_and_goes_on() -> None:
    world, motion = around_the_pile()
    planner = motion.planner
    start = np.array([-(3.0 + 0.5 * VEHICLE.size[0] + 0.15), 0.0, 6.0, 0.0])
    assert world.clearance(start[:3], 0.0) > 0 and not planner.is_valid(start)
    update = motion.set_goal(0.0, [-7.0, 2.0, 6.0, 0.0], start)
    assert update.mode is MotionMode.FOLLOWING, update.reason
    trajectory = update.trajectory
    assert trajectory is not None
    times = trajectory.check_times()
    positions, _, _ = trajectory.sample_many(times)
    inside = np.asarray(planner.in_collision_batch(positions[:, :3], positions[:, 3]))
    # Only the first stretch (backing out) is inside the margin, and nothing touches the pile.
    assert inside[0] and not inside[-1] and np.all(np.diff(inside.astype(int)) <= 0)
    assert all(world.clearance(p[:3], p[3]) > 0 for p in positions[:: max(1, len(positions) // 40)])


def test_hold_brakes_to_a_stop_and_forgets_the_goal() -> None:
    _, motion = around_the_pile()
    assert motion.set_goal(0.0, [-7.0, 5.0, 6.0, 0.0], [-7.0, -5.0, 6.0, 0.0]).mode is MotionMode.FOLLOWING
    moving = motion.reference(4.0)
    assert moving is not None and np.linalg.norm(moving.velocity[:3]) > 0.1
    update = motion.hold(4.0)
    assert update.mode is MotionMode.HOLDING and motion.goal is None
    end = motion.reference(4.0 + update.trajectory.duration + 1.0)
    assert end is not None and np.allclose(end.velocity, 0.0, atol=1e-9)
    assert motion.update(60.0).mode is MotionMode.HOLDING  # no replanning towards the old goal
