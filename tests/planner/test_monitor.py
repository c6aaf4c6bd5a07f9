"""Safe motion on the estimated state: the runtime monitor, checked stops, arrival tolerances, look-ahead."""

from __future__ import annotations

import math

import numpy as np

from merrow.config import load_vehicle
from merrow.control.checked_trajectory import check_trajectory
from merrow.control.trajectory import MotionLimits, brake_trajectory
from merrow.control.vehicle_model import VehicleModel
from merrow.frames import Pose
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.mapping.collision import CollisionSettings, CollisionWorld
from merrow.mapping.dense_view import DenseView, VoxelState
from merrow.planner.engine import AutonomyEngine
from merrow.planner.lookahead import Lookahead, LookaheadSettings, stopping_distance
from merrow.planner.operators import NoOperator
from merrow.planner.path_types import PlannerSettings
from merrow.planner.paths import PathPlanner
from merrow.planner.replanning import MotionMode, ReplanSettings, SafeMotion
from merrow.planner.settings import AutonomySettings, MappingSettings, MotionSettings
from merrow.types import Bounds, CameraIntrinsics, ReferenceSample, VehicleState

VEHICLE = load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml")
MODEL = VehicleModel(VEHICLE)
RES = 0.2
MARGIN = 0.3
QUIET = AutonomySettings(timeout=1e6, low_information_cycles=10_000, local_samples=10, global_samples=0)
NO_LOOKAHEAD = LookaheadSettings(enabled=False)


def _block(lo: list[float], hi: list[float]) -> np.ndarray:
    axes = [np.arange(a, b, RES / 2) for a, b in zip(lo, hi, strict=True)]
    return np.stack(np.meshgrid(*axes), -1).reshape(-1, 3)


def _engine(motion: MotionSettings) -> AutonomyEngine:
    """An engine at (0, 0, 5) in a 20 x 20 x 8 m volume whose water within 6 m of the start is known free.

    Unknown space is an obstacle: without the cleared water, every goal away from the start is refused.
    """
    start = VehicleState(eta=np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0]))
    engine = AutonomyEngine(
        QUIET,
        MappingSettings(),
        motion,
        operator=NoOperator(),
        model=MODEL,
        intrinsics=CameraIntrinsics.from_fov(16, 12, np.radians(80.0)),
        camera_mount=Pose([0.2, 0.0, 0.0]),
        bounds=Bounds(min=(-10.0, -10.0, 1.0), max=(10.0, 10.0, 9.0)),
        start=start,
        seed=3,
    )
    engine.map.mark_free_box(np.array([0.0, 0.0, 5.0]), np.array([6.0, 6.0, 3.0]))
    return engine


def _state(position: np.ndarray, yaw: float = 0.0, velocity: np.ndarray | None = None) -> VehicleState:
    eta = np.array([position[0], position[1], position[2], 0.0, 0.0, yaw])
    nu = np.zeros(6)
    if velocity is not None:
        c, s = math.cos(yaw), math.sin(yaw)
        nu[:3] = [c * velocity[0] + s * velocity[1], -s * velocity[0] + c * velocity[1], velocity[2]]
    return VehicleState(eta=eta, nu=nu)


def _events(engine: AutonomyEngine, what: str) -> list[str]:
    return [e.detail for e in engine.state.events if e.what == what]


def test_the_monitor_stops_and_replans_from_the_estimate_when_it_leaves_the_reference() -> None:
    engine = _engine(MotionSettings(lookahead=NO_LOOKAHEAD))
    engine.tick(0.0, _state(np.array([0.0, 0.0, 5.0])))
    engine.go(np.array([5.0, 0.0, 5.0, 0.0]))
    assert engine.motion.mode is MotionMode.FOLLOWING
    on_track = engine.motion.reference(2.0)
    assert on_track is not None
    verdict = engine.monitor(2.0, _state(on_track.position[:3]))
    assert verdict is not None and not verdict.violated and engine.state.monitor_stops == 0
    # The estimate jumps 1.5 m to the side of the reference (a current, a bad fix).
    ref = engine.motion.reference(2.5)
    assert ref is not None
    pushed = ref.position[:3] + np.array([0.0, 1.5, 0.0])
    verdict = engine.monitor(2.5, _state(pushed, velocity=ref.velocity[:3]))
    assert verdict is not None and verdict.tracking_exceeded
    assert engine.state.monitor_stops == 1 and engine.state.tracking_violations == 1
    assert engine.motion.mode is MotionMode.HOLDING
    stop = engine.motion.trajectory
    assert stop is not None
    # The stop starts where the vehicle is (the estimate), not on the reference.
    np.testing.assert_allclose(stop.sample(2.5).position[:3], pushed, atol=1e-9)
    assert _events(engine, "monitor") and not _events(engine, "safety")
    # Once stopped, the motion is planned again from the estimate.
    t = stop.end_time + 0.5
    estimate = stop.sample(t).position[:3] + np.array([0.0, 0.4, 0.0])
    engine.tick(t, _state(estimate))
    assert any("after a monitor stop" in d for d in _events(engine, "replan"))
    assert engine.motion.mode is MotionMode.FOLLOWING
    new = engine.motion.trajectory
    assert new is not None
    np.testing.assert_allclose(new.sample(t).position[:3], estimate, atol=1e-9)
    np.testing.assert_allclose(new.sample(new.end_time).position[:3], [5.0, 0.0, 5.0], atol=1e-6)


def _wall_motion() -> tuple[CollisionWorld, SafeMotion]:
    wall = _block([3.0, -3.0, 3.0], [3.4, 3.0, 7.0])
    world = CollisionWorld.from_points(wall, RES, VEHICLE.size, CollisionSettings(margin=MARGIN))
    planner = PathPlanner(world, [-10, -10, 1], [10, 10, 9], PlannerSettings(seed=1, face_travel_distance=0.0))
    return world, SafeMotion(planner, VEHICLE.limits, ReplanSettings(time_budget=1.0))


def test_a_stop_never_enters_the_margin_when_one_that_stays_out_exists() -> None:
    world, motion = _wall_motion()
    # Pushed into the margin of the wall ahead, drifting towards it; it came from further back.
    start = ReferenceSample(0.0, np.array([2.6, 0.0, 5.0, 0.0]), np.array([0.05, 0.0, 0.0, 0.0]), np.zeros(4))
    assert world.clearance(start.position[:3], 0.0) > 0 and world.in_collision(start.position[:3], 0.0)
    plain = brake_trajectory(start, motion.limits)
    assert not check_trajectory(plain, motion.planner).valid  # the plain brake stays in the margin
    came_from = [np.array([2.6 - 0.2 * k, 0.0, 5.0, 0.0]) for k in range(1, 15)]
    update = motion.emergency_stop(start, came_from)
    assert update.safe and update.mode is MotionMode.HOLDING, update.reason
    assert "retreat" in update.reason
    stop = update.trajectory
    assert stop is not None
    times = stop.check_times()
    pos, _, _ = stop.sample_many(times)
    inside = np.asarray(world.in_collision_batch(pos[:, :3], pos[:, 3]))
    # It only ever leaves the margin, and ends out of it.
    assert inside[0] and not inside[-1] and np.all(np.diff(inside.astype(int)) <= 0)
    clearances = [world.clearance(p[:3], p[3]) for p in pos[:: max(1, len(pos) // 30)]]
    assert np.all(np.diff(clearances) >= -1e-6) or min(clearances) >= world.clearance(start.position[:3], 0.0) - 0.02


def test_without_a_safe_stop_the_least_penetrating_one_is_flown_and_logged() -> None:
    engine = _engine(MotionSettings(lookahead=NO_LOOKAHEAD, collision=CollisionSettings(margin=MARGIN)))
    engine.tick(0.0, _state(np.array([0.0, 0.0, 5.0])))
    engine.world.set_obstacles(_block([3.0, -3.0, 3.0], [3.4, 3.0, 7.0]), RES)
    # Flying at the wall at full speed just outside the margin, no way back known.
    estimate = _state(np.array([2.35, 0.0, 5.0]), velocity=np.array([0.6, 0.0, 0.0]))
    start = ReferenceSample(1.0, np.array([2.35, 0.0, 5.0, 0.0]), np.array([0.6, 0.0, 0.0, 0.0]), np.zeros(4))
    candidates = engine.motion.stop_candidates(start)
    assert not any(check_trajectory(c, engine.motion.planner).valid for _, c in candidates)
    engine.go(np.array([0.0, 4.0, 5.0, 0.0]))
    verdict = engine.monitor(1.0, estimate)
    assert verdict is not None and verdict.violated
    assert engine.state.safety_events == 1 and _events(engine, "safety")
    stop = engine.motion.trajectory
    assert stop is not None
    # The full brake goes least far into the wall's margin.
    depth = [engine.motion._penetration(c) for _, c in candidates]
    assert min(depth) == engine.motion._penetration(stop)
    assert "brake at 1 of the deceleration" in _events(engine, "safety")[0]


def _run_to_end(engine: AutonomyEngine, offset: np.ndarray, t0: float, seconds: float) -> float:
    t = t0
    while t < t0 + seconds:
        t += 0.5
        ref = engine.motion.reference(t)
        position = (ref.position[:3] if ref is not None else engine.estimate.eta[:3]) + offset
        yaw = float(ref.position[3]) if ref is not None else 0.0
        engine.tick(t, _state(position, yaw))
    return t


def test_a_goal_reached_only_to_a_metre_is_retried_then_dropped_not_counted_as_arrived() -> None:
    engine = _engine(MotionSettings(lookahead=NO_LOOKAHEAD, arrival_retries=1, arrival_timeout=4.0))
    engine.tick(0.0, _state(np.array([0.0, 0.0, 5.0])))
    engine.go(np.array([2.0, 0.0, 5.0, 0.0]))
    _run_to_end(engine, np.array([0.0, 1.0, 0.0]), 0.0, 60.0)
    assert not _events(engine, "arrived")
    assert len(_events(engine, "retry")) == 1 and len(_events(engine, "dropped")) == 1
    assert "1.00 m" in _events(engine, "dropped")[0] and engine.state.goals_dropped == 1
    assert engine.state.active_goal is None


def test_a_goal_reached_within_the_tolerances_counts_as_arrived() -> None:
    engine = _engine(MotionSettings(lookahead=NO_LOOKAHEAD, arrival_timeout=4.0))
    engine.tick(0.0, _state(np.array([0.0, 0.0, 5.0])))
    engine.go(np.array([2.0, 0.0, 5.0, 0.0]))
    _run_to_end(engine, np.array([0.0, 0.3, 0.0]), 0.0, 30.0)
    assert len(_events(engine, "arrived")) == 1 and not _events(engine, "dropped")


def test_the_margin_grows_with_the_position_sigma_in_steps() -> None:
    engine = _engine(MotionSettings(lookahead=NO_LOOKAHEAD, sigma_gain=2.0, margin_step=0.1))
    base = engine.motion_settings.collision.margin
    engine.tick(0.0, _state(np.array([0.0, 0.0, 5.0])))
    assert engine.margin == base and engine.motion.planner.world is engine.world
    lost = _state(np.array([0.0, 0.0, 5.0]))
    lost.position_covariance = np.diag([0.12**2, 0.05**2, 0.01])
    engine.tick(0.5, lost)
    assert math.isclose(engine.margin, base + 0.3)  # 2 * 0.12 = 0.24 rounded up to 0.3
    assert math.isclose(engine.motion.planner.world.settings.margin, base + 0.3)  # type: ignore[attr-defined]
    lost.position_covariance = np.diag([0.13**2, 0.05**2, 0.01])
    world = engine.motion.planner.world
    engine.tick(1.0, lost)
    assert engine.motion.planner.world is world  # same step: nothing rebuilt


def _view(free_until: float, axis: int = 0) -> DenseView:
    """A map whose water is known free where coordinate ``axis`` < ``free_until`` (m) and unknown beyond."""
    view = DenseView([-5.0, -5.0, 0.0], [15.0, 5.0, 10.0], RES)
    n = view.shape[axis]
    idx = np.zeros((n, 3), dtype=int)
    idx[:, axis] = np.arange(n)
    centres = view.index_to_center(idx)[:, axis]
    sel: list[object] = [slice(None)] * 3
    sel[axis] = centres < free_until
    view.state[tuple(sel)] = VoxelState.FREE
    return view


def _free_motion(view: DenseView) -> SafeMotion:
    world = CollisionWorld.from_points(
        _block([12, 3, 1], [12.4, 3.4, 1.4]), RES, VEHICLE.size, CollisionSettings(margin=MARGIN)
    )
    planner = PathPlanner(world, [-4, -4, 1], [14, 4, 9], PlannerSettings(seed=1, face_travel_distance=0.0))
    lookahead = Lookahead(view, VEHICLE.size, lambda: MARGIN, LookaheadSettings(latency=0.5))
    return SafeMotion(planner, VEHICLE.limits, ReplanSettings(time_budget=1.0), lookahead)


def test_the_speed_cap_keeps_the_stopping_distance_inside_the_free_distance() -> None:
    free_until = 1.0
    motion = _free_motion(_view(free_until))
    update = motion.set_goal(0.0, [8.0, 0.0, 5.0, 0.0], [0.0, 0.0, 5.0, 0.0])
    assert update.mode is MotionMode.FOLLOWING, update.reason
    traj = update.trajectory
    assert traj is not None
    _, vel, _ = traj.sample_many(np.linspace(traj.start_time, traj.end_time, 2000))
    speed = float(np.max(np.linalg.norm(vel[:, :3], axis=1)))
    lim = MotionLimits.from_config(VEHICLE.limits)
    free = free_until - (0.5 * VEHICLE.size[0] + MARGIN)  # ahead of the front face with its margin
    assert stopping_distance(speed, lim.acceleration[0], lim.jerk[0], 0.5) <= free + 1e-6
    assert speed > 0.8 * 0.35  # capped, not stopped: about 0.35 m/s for 0.47 m of free water
    # With all of the water seen, the same goal is flown at full speed.
    fast = _free_motion(_view(14.0)).set_goal(0.0, [8.0, 0.0, 5.0, 0.0], [0.0, 0.0, 5.0, 0.0]).trajectory
    assert fast is not None
    _, vel, _ = fast.sample_many(np.linspace(fast.start_time, fast.end_time, 2000))
    full = float(np.max(np.linalg.norm(vel[:, :3], axis=1)))
    assert full > 0.59 and stopping_distance(full, lim.acceleration[0], lim.jerk[0], 0.5) > free


def test_unseen_water_beside_the_swept_box_does_not_cap_the_speed_but_in_its_way_does() -> None:
    # A vehicle turned 45 degrees descends: the corners of its silhouette's bounding square lie
    # beside the swept box, a column of unseen water there is never reached.
    view = _view(-100.0)
    view.state[...] = VoxelState.FREE
    lookahead = Lookahead(view, VEHICLE.size, lambda: MARGIN, LookaheadSettings(latency=0.5))
    limits = MotionLimits.from_config(VEHICLE.limits)
    start, goal = np.array([5.0, 0.0, 3.0, math.pi / 4]), np.array([5.0, 0.0, 6.0, math.pi / 4])
    clear = lookahead.speed_cap(start, goal, limits)
    half = 0.5 * np.asarray(VEHICLE.size[:2]) + MARGIN
    corner = float(np.sum(half)) / math.sqrt(2.0)  # the bounding square's corner, (a + b) / sqrt 2
    beside = view.index_of(np.array([[5.0 + corner, corner, z] for z in np.arange(2.0, 8.0, RES / 2)]))
    view.state[tuple(beside.T)] = VoxelState.UNKNOWN
    assert lookahead.speed_cap(start, goal, limits) == clear
    below = view.index_of(np.array([[5.0, 0.0, 4.4]]))  # 1.4 m below the centre, in the way
    view.state[tuple(below.T)] = VoxelState.UNKNOWN
    capped = lookahead.speed_cap(start, goal, limits)
    top = float(view.index_to_center(below)[0, 2]) - 0.5 * RES
    free = top - (3.0 + 0.5 * VEHICLE.size[2] + lookahead.unknown_clearance())
    assert capped < clear
    assert stopping_distance(capped, limits.acceleration[2], limits.jerk[2], 0.5) <= free + 1e-6


def test_a_short_move_into_unseen_water_faces_its_direction_of_travel() -> None:
    motion = _free_motion(_view(0.4, axis=1))  # beside the vehicle (+y) nothing has been seen
    update = motion.set_goal(0.0, [0.0, 2.0, 5.0, 0.0], [0.0, 0.0, 5.0, 0.0])
    assert update.mode is MotionMode.FOLLOWING, update.reason
    traj = update.trajectory
    assert traj is not None
    pos, vel, _ = traj.sample_many(np.linspace(traj.start_time, traj.end_time, 400))
    moving = np.linalg.norm(vel[:, :2], axis=1) > 0.02
    heading = np.arctan2(vel[moving, 1], vel[moving, 0])
    tolerance = LookaheadSettings().facing_tolerance
    off = np.abs(np.angle(np.exp(1j * (pos[moving, 3] - heading))))
    assert np.all(off <= tolerance + 1e-3)  # looking where it goes, the camera's view around it
    # It turns no further than it must towards the travel heading (pi/2) from the goal heading (0).
    np.testing.assert_allclose(pos[moving, 3], 0.5 * math.pi - tolerance, atol=1e-3)
    np.testing.assert_allclose(traj.sample(traj.end_time).position, [0.0, 2.0, 5.0, 0.0], atol=1e-6)


def test_a_short_sideways_move_through_known_free_water_keeps_its_heading() -> None:
    view = _view(-100.0)
    view.state[...] = VoxelState.FREE
    motion = _free_motion(view)
    traj = motion.set_goal(0.0, [0.0, 2.0, 5.0, 0.0], [0.0, 0.0, 5.0, 0.0]).trajectory
    assert traj is not None
    pos, _, _ = traj.sample_many(np.linspace(traj.start_time, traj.end_time, 200))
    np.testing.assert_allclose(pos[:, 3], 0.0, atol=1e-9)


def test_a_sideways_move_along_a_seen_wall_keeps_its_heading_but_not_beside_unseen_water() -> None:
    # Facing the wall (+x) and sliding along it (+y): the mapped wall within the margin is seen.
    view = _view(-100.0)
    view.state[...] = VoxelState.FREE
    wall = view.index_of(
        np.array([[0.7, y, z] for y in np.arange(-3.0, 3.0, RES / 2) for z in np.arange(3.0, 7.0, RES / 2)])
    )
    view.state[tuple(wall.T)] = VoxelState.OCCUPIED
    lookahead = Lookahead(view, VEHICLE.size, lambda: MARGIN, LookaheadSettings(latency=0.5))
    path = np.array([[0.0, -1.0, 5.0, 0.0], [0.0, 1.0, 5.0, 0.0]])
    assert lookahead.face_travel(path) is path
    view.state[tuple(wall.T)] = VoxelState.UNKNOWN  # the same voxels, never seen
    turned = lookahead.face_travel(path)
    assert len(turned) > 2 and np.isclose(turned[1, 3], 0.5 * math.pi - LookaheadSettings().facing_tolerance)


def test_an_estimate_drifting_into_the_margin_is_stopped_on_a_retreat_along_the_way_it_came() -> None:
    engine = _engine(MotionSettings(lookahead=NO_LOOKAHEAD, collision=CollisionSettings(margin=MARGIN)))
    engine.tick(0.0, _state(np.array([0.0, 0.0, 5.0])))
    engine.world.set_obstacles(_block([3.0, -3.0, 3.0], [3.4, 3.0, 7.0]), RES)
    t = 0.0
    for x in np.arange(1.0, 2.45, 0.1):  # drifting towards the wall: the monitor keeps the way
        t += 0.5
        verdict = engine.monitor(t, _state(np.array([x, 0.0, 5.0]), velocity=np.array([0.05, 0.0, 0.0])))
        assert verdict is not None and not verdict.in_margin
    assert engine.state.monitor_stops == 0
    verdict = engine.monitor(t + 0.5, _state(np.array([2.6, 0.0, 5.0]), velocity=np.array([0.05, 0.0, 0.0])))
    assert verdict is not None and verdict.in_margin and verdict.entered_margin
    assert engine.state.estimated_clearance_violations == 1 and engine.state.monitor_stops == 1
    assert engine.state.safety_events == 0 and "retreat" in _events(engine, "monitor")[0]
    stop = engine.motion.trajectory
    assert stop is not None
    end = stop.sample(stop.end_time).position
    assert not engine.world.in_collision(end[:3], float(end[3]))
