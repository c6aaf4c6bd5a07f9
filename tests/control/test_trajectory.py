"""ruckig trajectories through waypoints: limits, continuity, yaw unwrapping, corner fallback."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merrow.config import load_vehicle
from merrow.control.checked_trajectory import build_checked_trajectory, check_trajectory
from merrow.control.trajectory import MotionLimits, RuckigTrajectory, TrajectoryError, brake_trajectory
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.types import ReferenceSample, Trajectory

LIMITS = load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml").limits
LIM = MotionLimits.from_config(LIMITS)


def dense(traj: RuckigTrajectory, n: int = 20000) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t = np.linspace(traj.start_time, traj.end_time, n)
    p, v, a = traj.sample_many(t)
    return t, p, v, a


def test_limits_continuity_and_waypoints() -> None:
    rng = np.random.default_rng(4)
    wps = np.cumsum(rng.uniform(-3, 3, (11, 4)), axis=0)
    traj = RuckigTrajectory.from_waypoints(wps, LIMITS, start_time=5.0)
    assert isinstance(traj, Trajectory)
    assert traj.start_time == 5.0 and traj.duration > 0
    t, p, v, a = dense(traj)
    assert np.all(np.abs(v) <= LIM.velocity * 1.01)
    assert np.all(np.abs(a) <= LIM.acceleration * 1.01)
    jerk = np.abs(np.diff(a, axis=0)) / np.diff(t)[:, None]
    assert np.all(jerk <= LIM.jerk * 1.01)
    # Continuous position and velocity (no jumps between segments).
    dt = t[1] - t[0]
    assert np.max(np.abs(np.diff(p, axis=0))) <= np.max(LIM.velocity) * dt * 1.01
    assert np.max(np.abs(np.diff(v, axis=0))) <= np.max(LIM.acceleration) * dt * 1.01
    # Every waypoint is passed exactly at a segment boundary; the end holds at rest.
    bounds = traj.segment_times()
    for k, w in enumerate(wps[1:], start=1):
        np.testing.assert_allclose(traj.sample(bounds[k]).position, traj.nodes[k], atol=1e-9)
        assert math.isclose(math.remainder(traj.nodes[k][3] - w[3], 2 * math.pi), 0.0, abs_tol=1e-9)
        np.testing.assert_allclose(traj.nodes[k][:3], w[:3])
    end = traj.sample(traj.end_time + 10.0)
    np.testing.assert_allclose(end.velocity, 0.0, atol=1e-12)
    np.testing.assert_allclose(end.position[:3], wps[-1, :3], atol=1e-9)
    # Blending passes some interior waypoints with non-zero velocity.
    assert np.any(np.abs(traj.node_velocities[1:-1]) > 0.05)


def test_blended_is_faster_than_stop_and_go() -> None:
    wps = np.array([[0, 0, 5, 0], [4, 0.5, 5, 0], [8, 0, 5.5, 0.3], [12, 1, 5, 0.3]], float)
    blended = RuckigTrajectory.from_waypoints(wps, LIMITS)
    stopping = RuckigTrajectory.from_waypoints(wps, LIMITS, stop_at=[True, True, True, True])
    assert blended.duration < 0.9 * stopping.duration
    # Stop-and-go segments follow the straight lines between waypoints exactly.
    _, p, _, _ = dense(stopping, 4000)
    for k in range(3):
        a, b = wps[k], wps[k + 1]
        seg = p[(p[:, 0] >= a[0]) & (p[:, 0] <= b[0])]
        d = b[:3] - a[:3]
        rel = seg[:, :3] - a[:3]
        off = rel - np.outer(rel @ d / (d @ d), d)
        assert np.max(np.linalg.norm(off, axis=1)) < 1e-6


def test_yaw_is_unwrapped_shortest_turn() -> None:
    wps = np.array([[0, 0, 5, 3.0], [1, 0, 5, -3.0], [2, 0, 5, 3.0]])
    traj = RuckigTrajectory.from_waypoints(wps, LIMITS)
    _, p, _, _ = dense(traj, 2000)
    assert np.max(p[:, 3]) - np.min(p[:, 3]) < 2 * math.pi - 6.0 + 1e-6  # turned through pi, not through 0


def test_moving_start_keeps_velocity_continuity() -> None:
    start = ReferenceSample(
        2.0, np.array([0.0, 0.0, 5.0, 0.0]), np.array([0.4, -0.2, 0.1, 0.2]), np.array([0.05, 0.0, 0.0, 0.0])
    )
    traj = RuckigTrajectory.from_waypoints(np.array([[0, 0, 5, 0], [3, 3, 6, 1.0]]), LIMITS, start=start)
    s = traj.sample(2.0)
    np.testing.assert_allclose(s.position, start.position)
    np.testing.assert_allclose(s.velocity, start.velocity)
    np.testing.assert_allclose(s.acceleration, start.acceleration, atol=1e-12)
    brake = brake_trajectory(traj.sample(3.0), LIMITS)
    end = brake.sample(brake.end_time)
    np.testing.assert_allclose(end.velocity, 0.0, atol=1e-9)
    _, _, v, a = dense(brake, 2000)
    assert np.all(np.abs(a) <= LIM.acceleration * 1.01)


class _BoxChecker:
    """Forbids an axis-aligned box region (stands in for a collision world)."""

    def __init__(self, lo: list[float], hi: list[float]) -> None:
        self.lo, self.hi = np.array(lo), np.array(hi)

    def in_collision_batch(self, positions: np.ndarray, yaws: np.ndarray) -> np.ndarray:
        p = np.asarray(positions)
        return np.all((p >= self.lo) & (p <= self.hi), axis=1)


class _InsideCorner:
    """Forbids the inside of the corner of the path (0,0) -> (1,4) -> (5,5) (1 mm tolerance)."""

    def in_collision_batch(self, positions: np.ndarray, yaws: np.ndarray) -> np.ndarray:
        x, y = np.asarray(positions)[:, 0], np.asarray(positions)[:, 1]
        right_of_first = 4.0 * x - y > 1e-3
        below_second = 4.0 + (x - 1.0) / 4.0 - y > 1e-3
        return right_of_first & below_second & (x < 5) & (y > 0)


def test_corner_cut_falls_back_to_stop_at_waypoint() -> None:
    wps = np.array([[0, 0, 5, 0], [1, 4, 5, 0], [5, 5, 5, 0]], float)
    checker = _InsideCorner()
    blended = RuckigTrajectory.from_waypoints(wps, LIMITS)
    assert abs(blended.node_velocities[1, 0]) > 0 and abs(blended.node_velocities[1, 1]) > 0
    assert not check_trajectory(blended, checker).valid  # blending cuts the corner
    checked = build_checked_trajectory(wps, LIMITS, checker)
    assert checked.valid and checked.stopped_nodes == (1,)
    assert checked.attempts == 2
    # Without an obstacle the blended trajectory is kept.
    free = build_checked_trajectory(wps, LIMITS, _BoxChecker([100, 100, 100], [101, 101, 101]))
    assert free.valid and free.stopped_nodes == () and free.trajectory.duration < checked.trajectory.duration


def test_moving_start_towards_obstacle_brakes_first() -> None:
    # Moving at 0.6 m/s in +x, the goal is to the side: the direct segment swings into
    # the region x > 0.74, y > 0.3; braking first and then going straight does not.
    start = ReferenceSample(0.0, np.array([0.0, 0.0, 5.0, 0.0]), np.array([0.6, 0.0, 0.0, 0.0]), np.zeros(4))
    wps = np.array([[0, 0, 5, 0], [0.5, 4, 5, 0]], float)
    checker = _BoxChecker([0.74, 0.3, 0], [10, 10, 10])
    checked = build_checked_trajectory(wps, LIMITS, checker, start=start)
    assert checked.valid and checked.braked
    np.testing.assert_allclose(checked.trajectory.sample(0.0).velocity, start.velocity)
    wall = _BoxChecker([0.5, -10, 0], [10, 10, 10])  # too close to stop in time
    assert not build_checked_trajectory(wps, LIMITS, wall, start=start).valid


def test_bad_input_raises_clear_errors() -> None:
    with pytest.raises(TrajectoryError, match="waypoints"):
        RuckigTrajectory.from_waypoints(np.zeros((3, 3)), LIMITS)
    with pytest.raises(TrajectoryError, match="finite"):
        RuckigTrajectory.from_waypoints(np.array([[0, 0, 0, 0], [1, np.nan, 0, 0]]), LIMITS)
    with pytest.raises(TrajectoryError, match="velocity"):
        MotionLimits(np.array([1, 1, 1, -1.0]), np.ones(4), np.ones(4))


def test_single_waypoint_holds() -> None:
    traj = RuckigTrajectory.from_waypoints(np.array([[1.0, 2.0, 3.0, 0.5]]), LIMITS, start_time=1.0)
    s = traj.sample(4.0)
    np.testing.assert_allclose(s.position, [1, 2, 3, 0.5])
    np.testing.assert_allclose(s.velocity, 0.0)


def test_a_segment_speed_cap_bounds_the_speed_of_that_segment_only() -> None:
    # A blended path of three straight pieces; the middle one is capped at 0.15 m/s.
    wps = np.array([[0.0, 0.0, 5.0, 0.0], [4.0, 0.0, 5.0, 0.0], [6.0, 1.0, 5.0, 0.0], [10.0, 1.0, 5.0, 0.0]])
    middle = (wps[1], wps[2])

    def cap(a: np.ndarray, b: np.ndarray, lim: MotionLimits) -> float:
        return 0.15 if np.allclose(a[:3], middle[0][:3]) and np.allclose(b[:3], middle[1][:3]) else math.inf

    free = RuckigTrajectory.from_waypoints(wps, LIMITS)
    capped = RuckigTrajectory.from_waypoints(wps, LIMITS, speed_cap=cap)
    times = capped.segment_times()
    inside = np.linspace(times[1], times[2], 2000)
    _, v, _ = capped.sample_many(inside)
    assert np.max(np.linalg.norm(v[:, :3], axis=1)) <= 0.15 * (1 + 1e-6)
    # The other pieces still reach the vehicle's speed, and the capped path ends where it should.
    _, v_all, _ = capped.sample_many(np.linspace(capped.start_time, capped.end_time, 4000))
    assert np.max(np.linalg.norm(v_all[:, :3], axis=1)) > 0.55
    np.testing.assert_allclose(capped.sample(capped.end_time).position, wps[-1], atol=1e-6)
    _, v_free, _ = free.sample_many(np.linspace(free.segment_times()[1], free.segment_times()[2], 2000))
    assert np.max(np.linalg.norm(v_free[:, :3], axis=1)) > 0.3  # uncapped, the middle piece is faster
    assert capped.duration > free.duration
