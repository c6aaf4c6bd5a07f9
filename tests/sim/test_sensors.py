"""IMU, pressure, AHRS and visual-odometry models: statistics as configured, seeded."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from merrow.config import load_scenario
from merrow.control.vehicle_model import GRAVITY
from merrow.frames import Pose, rotation_matrix, wrap_angle
from merrow.launch_configs import __file__ as configs_init
from merrow.sim.ahrs import Ahrs
from merrow.sim.imu import Imu
from merrow.sim.pressure import PressureSensor
from merrow.sim.sensor_settings import AhrsSettings, ImuSettings, PressureSettings, VisualOdometrySettings
from merrow.sim.simulator import Simulator, SimulatorSettings
from merrow.sim.visual_odometry import VisualOdometry
from merrow.types import CameraIntrinsics, DepthFrame

ZERO6 = np.zeros(6)


def imu_samples(
    config: ImuSettings, eta: np.ndarray, nu: np.ndarray, nu_dot: np.ndarray, n: int, seed: int = 1
) -> tuple[Imu, np.ndarray, np.ndarray]:
    imu = Imu(config, np.random.default_rng(seed))
    gyro = np.empty((n, 3))
    accel = np.empty((n, 3))
    for i in range(n):
        sample = imu.measure(i / config.rate, eta, nu, nu_dot)
        gyro[i], accel[i] = sample.angular_velocity, sample.specific_force
    return imu, gyro, accel


def test_imu_at_rest_reads_gravity_and_zero_rate_plus_bias() -> None:
    config = ImuSettings(
        rate=100.0,
        gyro_bias_random_walk=0.0,
        accel_bias_random_walk=0.0,
        gyro_bias_initial_std=0.01,
        accel_bias_initial_std=0.05,
    )
    n = 20000
    imu, gyro, accel = imu_samples(config, ZERO6, ZERO6, ZERO6, n)
    gyro_std = config.gyro_noise_density * math.sqrt(config.rate)
    accel_std = config.accel_noise_density * math.sqrt(config.rate)
    assert np.abs(imu.gyro_bias).max() > 1e-4  # the test must see a bias
    assert np.abs(gyro.mean(axis=0) - imu.gyro_bias).max() < 5 * gyro_std / math.sqrt(n)
    assert np.abs(
        accel.mean(axis=0) - (np.array([0.0, 0.0, -GRAVITY]) + imu.accel_bias)
    ).max() < 5 * accel_std / math.sqrt(n)
    assert gyro.std(axis=0) == pytest.approx([gyro_std] * 3, rel=0.05)
    assert accel.std(axis=0) == pytest.approx([accel_std] * 3, rel=0.05)


def test_imu_tilted_and_turning() -> None:
    config = ImuSettings(
        gyro_noise_density=0.0,
        accel_noise_density=0.0,
        gyro_bias_initial_std=0.0,
        accel_bias_initial_std=0.0,
        gyro_bias_random_walk=0.0,
        accel_bias_random_walk=0.0,
    )
    eta = np.array([0, 0, 10, 0.2, -0.1, 1.0])
    nu = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.3])  # surging while turning: centripetal acceleration
    _, gyro, accel = imu_samples(config, eta, nu, ZERO6, 1)
    expected = np.cross(nu[3:], nu[:3]) - rotation_matrix(eta[3:]).T @ np.array([0, 0, GRAVITY])
    assert np.allclose(gyro[0], nu[3:])
    assert np.allclose(accel[0], expected)
    assert accel[0][1] == pytest.approx(0.15 + GRAVITY * math.cos(-0.1) * math.sin(0.2) * -1)


@pytest.mark.slow
def test_imu_bias_random_walk_grows_as_configured() -> None:
    config = ImuSettings(
        rate=50.0,
        gyro_bias_initial_std=0.0,
        accel_bias_initial_std=0.0,
        gyro_bias_random_walk=1e-3,
        accel_bias_random_walk=2e-3,
    )
    duration, n_runs = 20.0, 150
    finals = []
    for seed in range(n_runs):
        imu = Imu(config, np.random.default_rng(seed))
        for i in range(int(duration * config.rate) + 1):
            imu.measure(i / config.rate, ZERO6, ZERO6, ZERO6)
        finals.append(np.concatenate([imu.gyro_bias, imu.accel_bias]))
    finals = np.array(finals)
    assert finals[:, :3].std() == pytest.approx(1e-3 * math.sqrt(duration), rel=0.12)
    assert finals[:, 3:].std() == pytest.approx(2e-3 * math.sqrt(duration), rel=0.12)


def test_imu_is_deterministic_per_seed() -> None:
    config = ImuSettings()
    a = imu_samples(config, ZERO6, ZERO6, ZERO6, 50, seed=5)[2]
    b = imu_samples(config, ZERO6, ZERO6, ZERO6, 50, seed=5)[2]
    c = imu_samples(config, ZERO6, ZERO6, ZERO6, 50, seed=6)[2]
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_pressure_noise_as_configured() -> None:
    sensor = PressureSensor(PressureSettings(rate=10.0, noise_std=0.05), np.random.default_rng(2))
    eta = np.array([3.0, 4.0, 17.5, 0.0, 0.0, 0.0])
    readings = np.array([sensor.measure(i * 0.1, eta).depth for i in range(10000)])
    assert readings.mean() == pytest.approx(17.5, abs=5 * 0.05 / 100)
    assert readings.std() == pytest.approx(0.05, rel=0.05)
    assert sensor.measure(0.0, eta).variance == pytest.approx(0.05**2)


def test_ahrs_noise_and_heading_bias_as_configured() -> None:
    config = AhrsSettings(rate=10.0, roll_pitch_noise_deg=0.5, heading_noise_deg=2.0, heading_bias_deg=1.0)
    eta = np.array([1.0, 2.0, 15.0, 0.1, -0.2, 0.7])
    ahrs = Ahrs(config, np.random.default_rng(4))
    n = 10000
    rpy = np.array([ahrs.measure(0.1 * i, eta).rpy for i in range(n)])
    std = np.radians([0.5, 0.5, 2.0])
    assert abs(ahrs.heading_bias) > 1e-3  # the test must see a bias
    assert np.abs(rpy.mean(axis=0) - (eta[3:] + [0.0, 0.0, ahrs.heading_bias])).max() < 5 * std.max() / math.sqrt(n)
    assert rpy.std(axis=0) == pytest.approx(std, rel=0.05)
    assert np.allclose(ahrs.measure(0.0, eta).covariance, np.diag(std**2))
    # the bias is drawn once per unit, with the configured spread over units
    biases = np.array([Ahrs(config, np.random.default_rng(seed)).heading_bias for seed in range(400)])
    assert biases.std() == pytest.approx(math.radians(1.0), rel=0.12)


def test_ahrs_heading_is_wrapped_and_seeded() -> None:
    config = AhrsSettings(heading_bias_deg=0.0)
    eta = np.array([0.0, 0.0, 10.0, 0.0, 0.0, math.pi - 1e-3])
    yaw = np.array([Ahrs(config, np.random.default_rng(seed)).measure(0.0, eta).rpy[2] for seed in range(200)])
    assert np.all((-math.pi <= yaw) & (yaw < math.pi))
    assert (yaw < 0).any() and (yaw > 0).any()  # readings on both sides of +-pi
    assert np.abs(wrap_angle(yaw - eta[5])).max() < 5 * math.radians(2.0)
    a = Ahrs(config, np.random.default_rng(7)).measure(0.0, eta).rpy
    b = Ahrs(config, np.random.default_rng(7)).measure(0.0, eta).rpy
    c = Ahrs(config, np.random.default_rng(8)).measure(0.0, eta).rpy
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_the_simulator_samples_and_logs_the_ahrs_at_its_rate() -> None:
    base = load_scenario(Path(configs_init).parent / "scenarios" / "monopile.yaml")
    scenario = replace(base, sensors=replace(base.sensors, ahrs=AhrsSettings(rate=5.0)))
    sim = Simulator(
        scenario, None, None, seed=3, settings=SimulatorSettings(depth_camera=False, scene=False, contact=False)
    )
    sim.setup()
    log = sim.run(2.0)
    assert log.ahrs.size == 10
    assert np.allclose(log.ahrs["t"], np.arange(10) * 0.2)
    error = wrap_angle(log.ahrs["rpy"] - log.states["eta"][::20, 3:6])
    assert np.abs(error[:, :2]).max() < 5 * math.radians(0.5)
    assert np.abs(error[:, 2] - sim.ahrs.heading_bias).max() < 5 * math.radians(2.0)
    assert "ahrs_rpy" in log.arrays()


def straight_run_error(config: VisualOdometrySettings, seed: int, steps: int, step_length: float) -> Pose:
    """Integrate VO over a straight run north at depth 10 m; return the final estimate."""
    vo = VisualOdometry(config, np.random.default_rng(seed))
    estimate = Pose(np.array([0.0, 0.0, 10.0]))
    vo.measure(0.0, estimate.eta)
    for k in range(1, steps + 1):
        sample = vo.measure(k / config.rate, [k * step_length, 0.0, 10.0, 0.0, 0.0, 0.0])
        assert sample is not None and sample.valid
        estimate = estimate.compose(sample.delta)
    return estimate


def test_visual_odometry_translation_drift_as_configured() -> None:
    config = VisualOdometrySettings(
        rate=5.0, translation_noise=0.01, translation_noise_floor=0.002, rotation_noise=0.0, dropout_probability=0.0
    )
    steps, step_length, runs = 100, 0.1, 80
    errors = np.array(
        [
            straight_run_error(config, seed, steps, step_length).position - [steps * step_length, 0.0, 10.0]
            for seed in range(runs)
        ]
    )
    per_keyframe = config.translation_noise * step_length + config.translation_noise_floor
    expected = math.sqrt(steps) * per_keyframe
    assert errors.std() == pytest.approx(expected, rel=0.15)
    assert np.abs(errors.mean(axis=0)).max() < 4 * expected / math.sqrt(runs)


def test_visual_odometry_heading_drift_as_configured() -> None:
    config = VisualOdometrySettings(
        rate=5.0, translation_noise=0.0, translation_noise_floor=0.0, rotation_noise=0.003, dropout_probability=0.0
    )
    steps, runs = 100, 80
    yaw = np.array([straight_run_error(config, seed, steps, 0.1).yaw for seed in range(runs)])
    assert yaw.std() == pytest.approx(math.sqrt(steps) * 0.003, rel=0.15)


def depth_frame(depth_value: float, valid_fraction: float) -> DepthFrame:
    k = CameraIntrinsics.from_fov(40, 30, math.radians(80))
    depth = np.full((30, 40), np.nan)
    depth.flat[: int(round(valid_fraction * depth.size))] = depth_value
    return DepthFrame(0.0, Pose(), k, depth, 10.0)


def test_visual_odometry_fails_on_empty_or_too_close_views() -> None:
    config = VisualOdometrySettings(min_valid_fraction=0.1, min_distance=0.5, dropout_probability=0.0)
    vo = VisualOdometry(config, np.random.default_rng(0))
    assert vo.measure(0.0, ZERO6, depth_frame(3.0, 1.0)) is None
    assert vo.measure(0.2, [0.1, 0, 0, 0, 0, 0], depth_frame(3.0, 1.0)).valid
    assert not vo.measure(0.4, [0.2, 0, 0, 0, 0, 0], depth_frame(3.0, 0.05)).valid
    assert not vo.measure(0.6, [0.3, 0, 0, 0, 0, 0], depth_frame(0.3, 1.0)).valid
    after = vo.measure(0.8, [0.4, 0, 0, 0, 0, 0], depth_frame(3.0, 0.5))
    assert after.valid and after.t_previous == pytest.approx(0.6)  # restarted at the failed frame
    assert after.delta.position[0] == pytest.approx(0.1, abs=0.02)


def test_visual_odometry_dropouts_seeded() -> None:
    config = VisualOdometrySettings(dropout_probability=0.3)

    def validity(seed: int) -> np.ndarray:
        vo = VisualOdometry(config, np.random.default_rng(seed))
        vo.measure(0.0, ZERO6)
        return np.array([vo.measure(0.2 * k, [0.05 * k, 0, 0, 0, 0, 0]).valid for k in range(1, 3001)])

    a = validity(11)
    assert 1.0 - a.mean() == pytest.approx(0.3, abs=0.03)
    assert np.array_equal(a, validity(11)) and not np.array_equal(a, validity(12))


def test_visual_odometry_covariance_matches_noise() -> None:
    config = VisualOdometrySettings(translation_noise=0.02, translation_noise_floor=0.001, rotation_noise=0.004)
    vo = VisualOdometry(config, np.random.default_rng(0))
    vo.measure(0.0, ZERO6)
    sample = vo.measure(0.2, [0.3, 0.4, 0, 0, 0, 0])
    sigma = 0.02 * 0.5 + 0.001
    assert np.allclose(np.diag(sample.covariance), [sigma**2] * 3 + [0.004**2] * 3)


def test_visual_odometry_without_noise_reports_the_true_relative_pose() -> None:
    config = VisualOdometrySettings(
        translation_noise=0.0, translation_noise_floor=0.0, rotation_noise=0.0, dropout_probability=0.0
    )
    vo = VisualOdometry(config, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    previous = np.r_[rng.uniform(-5, 5, 3), rng.uniform(-0.5, 0.5, 2), rng.uniform(-3, 3)]
    vo.measure(0.0, previous)
    for k in range(1, 30):
        current = np.r_[rng.uniform(-5, 5, 3), rng.uniform(-0.5, 0.5, 2), rng.uniform(-3, 3)]
        sample = vo.measure(0.2 * k, current)
        truth = Pose.from_eta(previous).inverse().compose(Pose.from_eta(current))
        assert np.allclose(sample.delta.position, truth.position, atol=1e-12)
        assert np.allclose(sample.delta.rotation, truth.rotation, atol=1e-12)
        assert Pose.from_eta(previous).compose(sample.delta).position == pytest.approx(current[:3])
        previous = current
