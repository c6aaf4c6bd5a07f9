"""The parts built from their own settings in plain Python: no YAML, no launch-config schema."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from merrow.control.mpc import MPCController, MPCSettings
from merrow.control.trajectory import VehicleLimits
from merrow.control.vehicle_model import ThrusterSpec, VehicleModel, VehicleParameters
from merrow.estimation.ekf import NavigationEkf
from merrow.estimation.sensors import PositionFixSample
from merrow.estimation.settings import EkfSettings, InitialUncertainty, SensorSettings
from merrow.types import ImuSample, PressureDepthSample, ReferenceSample, VehicleState

GRAVITY_UP = np.array([0.0, 0.0, -9.81])  # specific force of a vehicle at rest, level (FRD)


def test_planner_from_plain_python() -> None:
    from merrow.mapping.collision import CollisionSettings, CollisionWorld
    from merrow.planner.path_types import PlannerSettings
    from merrow.planner.paths import PathPlanner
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
    planner = PathPlanner.from_bounds(
        world, Bounds(min=(-6.0, -6.0, 0.0), max=(6.0, 6.0, 10.0)), PlannerSettings(seed=3)
    )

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
    poses = np.concatenate(
        [np.linspace(p, q, 50) for p, q in zip(result.waypoints[:-1], result.waypoints[1:], strict=True)]
    )
    assert not np.any(world.in_collision_batch(poses[:, :3], poses[:, 3]))
    distance_to_surface = np.hypot(poses[:, 0], poses[:, 1]) - radius
    assert distance_to_surface.min() > margin + 0.5 * min(vehicle_size[:2]) - resolution


def _vehicle() -> VehicleParameters:
    """A small vectored six-thruster vehicle, written out by hand."""
    s = 0.7071
    thrusters = (
        ThrusterSpec("h_front_right", (0.15, 0.11, 0.0), (s, -s, 0.0), 40.0, 30.0),
        ThrusterSpec("h_front_left", (0.15, -0.11, 0.0), (s, s, 0.0), 40.0, 30.0),
        ThrusterSpec("h_rear_right", (-0.15, 0.11, 0.0), (s, s, 0.0), 40.0, 30.0),
        ThrusterSpec("h_rear_left", (-0.15, -0.11, 0.0), (s, -s, 0.0), 40.0, 30.0),
        ThrusterSpec("v_right", (0.0, 0.2, 0.0), (0.0, 0.0, 1.0), 40.0, 30.0),
        ThrusterSpec("v_left", (0.0, -0.2, 0.0), (0.0, 0.0, 1.0), 40.0, 30.0),
    )
    return VehicleParameters(
        name="plain",
        source="test",
        estimated=True,
        mass=13.5,
        displaced_volume=13.5 / 1025.0,
        center_of_buoyancy=(0.0, 0.0, -0.01),
        inertia=(0.26, 0.23, 0.37),
        added_mass=(6.4, 7.1, 18.7, 0.19, 0.14, 0.22),
        linear_damping=(13.7, 13.7, 33.0, 0.5, 0.8, 0.5),
        quadratic_damping=(141.0, 217.0, 190.0, 1.2, 0.5, 1.5),
        size=(0.46, 0.58, 0.26),
        thrusters=thrusters,
        limits=VehicleLimits(
            velocity=(0.6, 0.6, 0.4, 0.6), acceleration=(0.3, 0.3, 0.2, 0.4), jerk=(0.6, 0.6, 0.4, 0.8)
        ),
    )


def test_mpc_from_plain_python_pushes_towards_an_offset_reference() -> None:
    model = VehicleModel(_vehicle())
    settings = MPCSettings(horizon=15, dt=0.1, terminal_factor=3.0, max_position_error=1.5, qp_solver="hpipm")
    mpc = MPCController(model, settings)
    rk4 = model.casadi_rk4_step()
    target = np.array([1.0, 0.0, 5.0, 0.0])
    reference = ReferenceSample(0.0, target, np.zeros(4), np.zeros(4))
    x = np.zeros(12)
    x[2] = 5.0
    for k in range(30):
        t = k * settings.dt
        thrust = mpc.step(t, VehicleState(t, x[:6].copy(), x[6:].copy(), np.zeros(3)), reference)
        assert thrust.shape == (model.n_thrusters,) and np.all(np.isfinite(thrust))
        assert np.all(thrust >= model.thrust_min - 1e-9) and np.all(thrust <= model.thrust_max + 1e-9)
        if k == 0:
            assert (model.thruster_matrix @ thrust)[0] > 5.0  # surge towards +x
        x = np.asarray(rk4(x, model.thruster_matrix @ thrust, np.zeros(3), settings.dt)).ravel()
    assert mpc.status.mode == "mpc" and mpc.status.failures == 0
    assert 0.5 < x[0] < 1.3  # most of the way there in 3 s
    assert abs(x[2] - 5.0) < 0.1 and abs(x[5]) < 0.05


def test_ekf_from_plain_python_moves_towards_a_position_fix() -> None:
    model = VehicleModel(_vehicle())
    settings = EkfSettings(
        model_accel_std=0.2,
        vo_timeout=2.0,
        position_fix=SensorSettings(noise_scale=2.0),
        pressure=SensorSettings(noise_std=(0.01,)),
        initial=InitialUncertainty(position=0.5),
    )
    ekf = NavigationEkf(model, settings, initial_eta=(0.0, 0.0, 5.0, 0.0, 0.0, 0.0))
    for k in range(101):
        ekf.process(ImuSample(0.01 * k, np.zeros(3), GRAVITY_UP))
    sd_before = np.sqrt(np.diag(ekf.P)[:3])
    fix = np.array([0.6, -0.4, 5.3])
    ekf.process(PositionFixSample(1.0, fix, np.eye(3) * 0.01**2))
    estimate = ekf.estimate(1.0).eta[:3]
    assert ekf.status.accepted == {"position_fix": 1} and ekf.status.imu_samples == 100
    # measured std 0.02 m (scaled by 2) against a prior of about 0.5 m: nearly at the fix
    assert np.all(np.abs(estimate - fix) < 0.01)
    assert np.all(np.sqrt(np.diag(ekf.P)[:3]) < 0.1 * sd_before)
    ekf.process(PressureDepthSample(1.0, 5.25, 1.0))  # its own variance is replaced by noise_std
    assert ekf.status.accepted["pressure"] == 1
    assert abs(ekf.estimate(1.0).eta[2] - 5.27) < 0.02


@pytest.mark.slow  # a fresh interpreter imports every part
def test_the_parts_do_not_load_the_launch_config_schema() -> None:
    code = (
        "import sys\n"
        "import merrow.control.mpc, merrow.control.pd, merrow.estimation.ekf\n"
        "app = [m for m in sys.modules if m.split('.')[:2] in "
        "(['merrow', 'config'], ['merrow', 'wiring'], ['merrow', 'mission'])]\n"
        "assert not app, app\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
