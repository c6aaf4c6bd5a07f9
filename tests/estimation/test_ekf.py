"""EKF: consistency (NEES), current estimate, VO dropout and outliers, AHRS, bad and late input."""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from merrow.config import ScenarioConfig, load_scenario
from merrow.control.allocation import ThrusterAllocator
from merrow.control.vehicle_model import GRAVITY, VehicleModel
from merrow.estimation.ekf import NavigationEkf, ekf_at_start
from merrow.estimation.sensors import DvlSample, PositionFixSample
from merrow.estimation.settings import EkfSettings, InitialUncertainty, SensorSettings
from merrow.frames import Pose, wrap_angle
from merrow.launch_configs import __file__ as _configs_init
from merrow.sim.simulator import Simulator, SimulatorSettings
from merrow.sim.truth import nothing_perturbed
from merrow.types import AttitudeSample, ImuSample, PressureDepthSample, VisualOdometrySample

SCENARIO = Path(_configs_init).parent / "scenarios" / "monopile.yaml"
CURRENT = (0.4, -0.2, 0.0)


def _scenario(yaw_deg: float = 0.0) -> ScenarioConfig:
    base = load_scenario(SCENARIO)
    return replace(
        base,
        current=replace(base.current, velocity=CURRENT),
        initial_pose=replace(base.initial_pose, position=(-8.0, 0.0, 20.0), rpy_deg=(0.0, 0.0, yaw_deg)),
    )


def _nominal(scenario: ScenarioConfig) -> ScenarioConfig:
    """The scenario with the simulator flying the vehicle file exactly (no truth mismatch), without a DVL."""
    return replace(
        scenario, truth=replace(scenario.truth, mismatch="none"), sensors=replace(scenario.sensors, dvl=None)
    )


def _truth_run(scenario: ScenarioConfig, seed: int, duration: float, wrench=(25.0, 8.0, 0.0, 0.0, 0.0, 0.6)):
    """Open-loop motion under a constant wrench (a drifting circle); returns the steps and the wrench."""
    sim = Simulator(
        scenario, None, None, seed=seed, settings=SimulatorSettings(depth_camera=False, scene=False, contact=False)
    )
    model = sim.model
    w = np.array(wrench, dtype=float)
    w[2] += model.buoyancy - model.weight
    thrust = ThrusterAllocator(model.thruster_matrix, model.thrust_min, model.thrust_max).allocate(w).thrust
    sim.set_thrust(thrust)
    sim.setup()
    steps = [sim.step() for _ in range(int(round(duration / sim.dt)))]
    return steps, model.thruster_matrix @ thrust, sim


def _feed(ekf: NavigationEkf, steps, tau, keep=lambda m: True, every=None):
    ekf.control_input(0.0, tau)
    out = []
    for r in steps:
        for m in r.messages:
            if keep(m):
                ekf.process(m)
        if every is not None and every(r):
            out.append((r, ekf.estimate(r.t), ekf.P))
    return out


def _error(r, est) -> np.ndarray:
    e = np.concatenate([est.eta[:6] - r.eta[:6], est.nu[:3] - r.nu[:3]])
    e[3:6] = wrap_angle(e[3:6])
    return e


@pytest.fixture(scope="module")
def scenario() -> ScenarioConfig:
    return _scenario()


@pytest.fixture(scope="module")
def model(scenario) -> VehicleModel:
    return VehicleModel(scenario.vehicle, scenario.water.density)


@pytest.fixture(scope="module")
def run(scenario):
    return _truth_run(scenario, seed=11, duration=60.0)


@pytest.mark.slow
def test_nees_is_within_the_chi_square_bounds_on_average(scenario, model) -> None:
    runs, dof = 6, 9
    nees = []
    nominal = _nominal(scenario)  # IMU, VO and depth as the test was designed: no DVL
    for seed in range(runs):
        steps, tau, _ = _truth_run(nominal, seed=100 + seed, duration=40.0)
        ekf = ekf_at_start(scenario.initial_pose.pose, model)
        samples = _feed(ekf, steps, tau, every=lambda r: r.t >= 5.0 and abs(r.t % 1.0) < 1e-6)
        assert ekf.status.accepted["ahrs"] > 300  # consistent with the AHRS fused (the default)
        idx = [0, 1, 2, 3, 4, 5, 6, 7, 8]
        nees.append(
            [float(_error(r, est) @ np.linalg.solve(p[np.ix_(idx, idx)], _error(r, est))) for r, est, p in samples]
        )
    mean_nees = float(np.mean(np.mean(nees, axis=0)))
    low, high = chi2.ppf([0.025, 0.975], runs * dof) / runs
    logging.getLogger(__name__).info("mean NEES %.2f, bounds [%.2f, %.2f]", mean_nees, low, high)
    assert low <= mean_nees <= high, (mean_nees, low, high)


def test_current_estimate_converges(run, scenario, model) -> None:
    steps, tau, _ = run
    ekf = ekf_at_start(scenario.initial_pose.pose, model)
    _feed(ekf, steps, tau)
    error = ekf.estimate(steps[-1].t).current_ned - np.array(CURRENT)
    assert np.linalg.norm(error) < 0.05
    assert np.sqrt(np.trace(ekf.P[15:18, 15:18])) < 0.05


def test_the_model_update_predicts_from_the_lagged_thrust(scenario, model) -> None:
    # The simulated thrusters follow the command with an 80 ms first-order lag and are
    # otherwise the vehicle file's. Predicting from the command, the model update is off by
    # the whole missing thrust in the first tenths of a second after the step and goes
    # beyond its gate, and the current it corrects takes the error for a while; predicting
    # from the lagged thrust none does. Updates beyond the gate are fused (inflated), never
    # counted as rejected.
    lag_only = replace(nothing_perturbed(), thruster_lag=0.08)
    still = replace(scenario.current, velocity=(0.0, 0.0, 0.0))  # an unknown current would mask the lag
    steps, tau, sim = _truth_run(replace(_nominal(scenario), truth=lag_only, current=still), seed=11, duration=5.0)
    assert sim.truth.thruster_lag == pytest.approx(0.08)
    inflated = {}
    for lag in (0.0, 0.08):
        # the file is exact here: without its considered errors the model update's gate is tight
        exact_model = EkfSettings(model_thrust_lag=lag, model_damping_uncertainty=0.0, model_force_uncertainty=0.0)
        ekf = ekf_at_start(scenario.initial_pose.pose, model, exact_model)
        _feed(ekf, steps, tau)
        assert "model" not in ekf.status.gated
        inflated[lag] = ekf.status.inflated.get("model", 0)
    assert inflated[0.0] > 10 and inflated[0.08] == 0, inflated  # measured: 99 and 0


@pytest.mark.slow
def test_the_current_covariance_covers_a_damping_error_of_the_vehicle_file(scenario) -> None:
    # The simulator flies the file; the filter's model has 30 % more surge, sway and heave
    # damping (a file as good as published figures are). The current then takes up the model
    # error: a consistent filter says so in its covariance instead of claiming the current
    # to a few mm/s.
    steps, tau, _ = _truth_run(_nominal(scenario), seed=11, duration=60.0)
    v = scenario.vehicle
    more = np.array([1.3, 1.3, 1.3, 1.0, 1.0, 1.0])
    drawn = replace(
        v,
        linear_damping=tuple(np.asarray(v.linear_damping) * more),
        quadratic_damping=tuple(np.asarray(v.quadratic_damping) * more),
    )
    wrong = VehicleModel(drawn, scenario.water.density)
    nees, errors = {}, {}
    for name, settings in (
        ("considered", EkfSettings()),
        ("ignored", EkfSettings(model_damping_uncertainty=0.0, model_force_uncertainty=0.0)),
    ):
        ekf = ekf_at_start(scenario.initial_pose.pose, wrong, settings)
        samples = _feed(ekf, steps, tau, every=lambda r: r.t >= 40.0 and abs(r.t % 1.0) < 1e-6)
        e = np.array([est.current_ned - np.array(CURRENT) for _, est, _ in samples])
        covariances = [p[15:18, 15:18] for _, _, p in samples]
        nees[name] = float(np.mean([x @ np.linalg.solve(c, x) for x, c in zip(e, covariances, strict=True)]))
        errors[name] = float(np.mean(np.linalg.norm(e, axis=1)))
    assert errors["ignored"] > 0.02, errors  # the error is real
    # measured: NEES 0.15 considered (cautious: the error is a bound, not a draw), 36 ignored
    assert nees["considered"] < chi2.ppf(0.95, 3), nees
    assert nees["ignored"] > 3.0 * chi2.ppf(0.95, 3), nees


def test_without_the_model_the_current_stays_unknown(run, scenario, model) -> None:
    steps, tau, _ = run
    ekf = ekf_at_start(scenario.initial_pose.pose, model, EkfSettings(use_model=False))
    _feed(ekf, steps, tau)
    assert np.allclose(ekf.estimate(steps[-1].t).current_ned, 0.0)  # nothing else observes it


@pytest.mark.slow
def test_vo_dropout_grows_the_covariance_and_the_filter_recovers(scenario, model) -> None:
    # On the vehicle the filter's model describes, no DVL: with the shipped perturbed vehicle and its
    # DVL (seed 11) the growth with VO between 10 and 20 s is 0.040 m and the gap adds 0.051 m.
    steps, tau, _ = _truth_run(_nominal(scenario), seed=11, duration=60.0)

    def keep(m) -> bool:
        return not (isinstance(m, VisualOdometrySample) and 20.0 < m.t <= 30.0)

    # inertial dead reckoning through the gap (the model keeps to the current), so that
    # the uncertainty grows clearly and the recovery is VO's doing
    settings = EkfSettings(model_corrects_without_vo=("current",))
    ekf = ekf_at_start(scenario.initial_pose.pose, model, settings)
    record = _feed(ekf, steps, tau, keep=keep, every=lambda r: abs(r.t % 10.0) < 1e-6)
    by_time = {round(r.t): (r, est, p) for r, est, p in record}
    pos_sd = {t: math.sqrt(np.trace(p[:2, :2])) for t, (_, _, p) in by_time.items()}
    vel_sd = {t: math.sqrt(np.trace(p[6:9, 6:9])) for t, (_, _, p) in by_time.items()}
    # during the dropout the horizontal position uncertainty grows much faster than with VO
    assert pos_sd[30] - pos_sd[20] > 3.0 * (pos_sd[20] - pos_sd[10])
    assert vel_sd[30] > 2.0 * vel_sd[20]
    # after it VO is fused again (no lock-out) and the velocity uncertainty comes back down
    assert vel_sd[50] < 0.5 * vel_sd[30]
    assert ekf.status.gated.get("visual_odometry", 0) <= 3
    r, est, p = by_time[50]
    error = _error(r, est)
    assert np.all(np.abs(error[:3]) < 4.0 * np.sqrt(np.diag(p)[:3]) + 1e-3)


@pytest.mark.slow
def test_an_injected_vo_outlier_is_rejected(run, scenario, model) -> None:
    steps, tau, _ = run
    ekf = ekf_at_start(scenario.initial_pose.pose, model)
    injected = []

    def corrupt(m):
        if isinstance(m, VisualOdometrySample) and abs(m.t - 30.0) < 1e-6:
            injected.append(m.t)
            return replace(m, delta=Pose(m.delta.position + np.array([0.5, 0.0, 0.0]), m.delta.rpy))
        return m

    ekf.control_input(0.0, tau)
    before_gated = None
    for r in steps:
        for m in r.messages:
            m2 = corrupt(m)
            if m2 is not m:
                before_gated = ekf.status.gated.get("visual_odometry", 0)
                x_before = ekf.x
            ekf.process(m2)
            if m2 is not m:
                assert ekf.status.gated.get("visual_odometry", 0) == before_gated + 1
                assert np.linalg.norm(ekf.x[:3] - x_before[:3]) < 1e-9  # the state did not move
    assert injected
    error = ekf.estimate(steps[-1].t).eta[:3] - steps[-1].eta[:3]
    assert np.all(np.abs(error) < 3.0 * np.sqrt(np.diag(ekf.P)[:3]))


def test_bad_input_is_rejected_and_counted_and_the_state_stays_finite(scenario, model) -> None:
    ekf = ekf_at_start(scenario.initial_pose.pose, model)
    level = np.array([0.0, 0.0, -9.81])
    ekf.process(ImuSample(0.0, np.zeros(3), level))
    ekf.process(ImuSample(0.01, np.zeros(3), level))
    ekf.process(ImuSample(0.02, np.array([np.nan, 0.0, 0.0]), level))
    ekf.process(ImuSample(0.015, np.zeros(3), level))  # older than the filter: negative dt
    ekf.process(ImuSample(5.0, np.zeros(3), level))  # a big time jump
    singular = np.zeros((6, 6))
    ekf.process(VisualOdometrySample(5.0, 4.8, Pose(), singular))
    ekf.process(ImuSample(5.01, np.zeros(3), level))
    ekf.process(VisualOdometrySample(5.2, 5.01, Pose(), np.full((6, 6), np.nan)))
    ekf.process(PressureDepthSample(5.2, float("nan"), 0.01))
    ekf.control_input(5.2, np.array([np.inf, 0, 0, 0, 0, 0]))
    rejected = ekf.status.rejected
    assert rejected["imu_non_finite"] == 1
    assert rejected["imu_out_of_order"] == 1
    assert rejected["imu_time_jump"] == 1
    assert rejected["pressure_bad"] == 1 and rejected["control_input"] == 1
    assert rejected.get("vo_bad_covariance", 0) + ekf.status.vo_unmatched == 2
    assert np.all(np.isfinite(ekf.x)) and np.all(np.isfinite(ekf.P))
    assert np.all(np.linalg.eigvalsh(ekf.P[:18, :18]) > 0)
    with pytest.raises(TypeError):
        ekf.process("not a message")  # type: ignore[arg-type]


def test_a_late_measurement_is_fused_at_its_own_time(run, scenario, model) -> None:
    steps, tau, _ = run
    steps = steps[:1500]
    in_order = ekf_at_start(scenario.initial_pose.pose, model)
    _feed(in_order, steps, tau)
    late = ekf_at_start(scenario.initial_pose.pose, model)
    late.control_input(0.0, tau)
    held: list[PressureDepthSample] = []
    for r in steps:
        for m in r.messages:
            if isinstance(m, PressureDepthSample) and abs(m.t - 10.0) < 1e-6:
                held.append(m)  # arrives 0.3 s late
                continue
            late.process(m)
        if held and r.t >= 10.3 - 1e-9:
            late.process(held.pop())
    dropped = ekf_at_start(scenario.initial_pose.pose, model)
    _feed(dropped, steps, tau, keep=lambda m: not (isinstance(m, PressureDepthSample) and abs(m.t - 10.0) < 1e-6))
    assert late.status.late_fused == 1
    # fused at its time: the result of in-order processing, while dropping it makes a difference
    assert np.abs(dropped.x - in_order.x).max() > 1e-6
    assert np.allclose(late.x, in_order.x, rtol=0.0, atol=1e-10)
    assert np.allclose(late.P, in_order.P, rtol=0.0, atol=1e-12)


def test_a_measurement_older_than_the_history_is_dropped(scenario, model) -> None:
    ekf = ekf_at_start(scenario.initial_pose.pose, model, EkfSettings(history_length=0.5))
    level = np.array([0.0, 0.0, -9.81])
    for k in range(200):
        ekf.process(ImuSample(0.01 * k, np.zeros(3), level))
    x = ekf.x
    ekf.process(PressureDepthSample(0.5, 25.0, 0.01))
    assert ekf.status.too_late == 1 and np.array_equal(ekf.x, x)


def test_dvl_and_position_fix_share_the_update_interface(scenario, model) -> None:
    ekf = ekf_at_start(scenario.initial_pose.pose, model)
    level = np.array([0.0, 0.0, -9.81])
    for k in range(100):
        ekf.process(ImuSample(0.01 * k, np.zeros(3), level))
    sd_pos = np.sqrt(np.diag(ekf.P)[:3])
    ekf.process(PositionFixSample(0.99, np.array([-8.0, 0.0, 20.0]), np.eye(3) * 0.01**2))
    assert np.all(np.sqrt(np.diag(ekf.P)[:3]) < 0.5 * sd_pos)
    sd_vel = np.sqrt(np.diag(ekf.P)[6:9])
    ekf.process(DvlSample(0.99, np.zeros(3), np.full(3, 0.005**2)))
    assert np.all(np.sqrt(np.diag(ekf.P)[6:9]) < 0.5 * sd_vel)
    assert ekf.status.accepted["position_fix"] == 1 and ekf.status.accepted["dvl"] == 1
    ekf.process(PositionFixSample(1.0, np.array([-3.0, 0.0, 20.0]), np.eye(3) * 0.01**2))  # 5 m off
    assert ekf.status.gated["position_fix"] == 1


def test_yaw_is_wrapped_through_plus_minus_pi(model) -> None:
    scenario = _scenario(yaw_deg=178.0)
    steps, tau, _ = _truth_run(scenario, seed=3, duration=20.0, wrench=(10.0, 0.0, 0.0, 0.0, 0.0, -0.8))
    assert min(r.eta[5] for r in steps) < -3.0 and max(r.eta[5] for r in steps) > 3.0  # the truth crosses pi
    ekf = ekf_at_start(scenario.initial_pose.pose, model)
    samples = _feed(ekf, steps, tau, every=lambda r: True)
    yaw_errors = [abs(float(wrap_angle(est.eta[5] - r.eta[5]))) for r, est, _ in samples]
    assert max(yaw_errors) < 0.05
    assert all(-math.pi <= est.eta[5] < math.pi for _, est, _ in samples)
    assert ekf.status.gated.get("visual_odometry", 0) <= 2


def _without_ahrs(settings: EkfSettings | None = None) -> EkfSettings:
    s = settings or EkfSettings()
    return replace(s, ahrs=replace(s.ahrs, enabled=False))


@pytest.mark.slow
def test_without_vo_the_attitude_stays_bounded_and_the_position_error_grows_smoothly(scenario, model) -> None:
    # VO off for the whole minute: IMU, pressure depth, AHRS and the vehicle model only (no DVL), on
    # the vehicle the model describes: on the shipped perturbed vehicle (seed 12, its DVL fused) the
    # errors leave the 4.5-sigma bound
    steps, tau, sim = _truth_run(_nominal(scenario), seed=12, duration=60.0)
    no_vo = lambda m: not isinstance(m, VisualOdometrySample)  # noqa: E731
    every = lambda r: abs(r.t % 1.0) < 1e-6  # noqa: E731
    default = _feed(ekf_at_start(scenario.initial_pose.pose, model), steps, tau, keep=no_vo, every=every)
    errors = np.array([_error(r, est) for r, est, _ in default])
    sds = np.array([np.sqrt(np.diag(p)[:9]) for _, _, p in default])
    ahrs = scenario.sensors.ahrs
    # roll and pitch within a few AHRS sigmas all the time; the heading within its bias and noise
    assert np.abs(errors[1:, 3:5]).max() < 3.0 * math.radians(ahrs.roll_pitch_noise_deg)
    assert np.abs(errors[1:, 5]).max() < abs(sim.ahrs.heading_bias) + 3.0 * math.radians(
        ahrs.heading_noise_deg
    ) / math.sqrt(10.0)
    # the compass bias is not averaged away: the heading is never believed better than about it
    assert sds[-1, 5] > 0.5 * math.radians(ahrs.heading_bias_deg)
    # position: smooth growth (the unknown current), covered by the filter's own uncertainty
    position = np.linalg.norm(errors[:, :3], axis=1)
    assert np.all(np.abs(errors[1:, :9]) < 4.5 * sds[1:])
    assert position[-1] < 20.0
    assert np.abs(np.diff(position)).max() < 0.5  # m per s: no jumps, no acceleration
    # without the AHRS the tilt is worse
    without_ahrs = _feed(
        ekf_at_start(scenario.initial_pose.pose, model, _without_ahrs()), steps, tau, keep=no_vo, every=every
    )
    tilt_without = np.abs([_error(r, est)[3:5] for r, est, _ in without_ahrs]).max()
    assert np.abs(errors[1:, 3:5]).max() < 0.5 * tilt_without
    # with neither the AHRS nor the model's velocity it is free inertial navigation: tilt
    # error times gravity, integrated twice, runs away
    inertial = _without_ahrs(EkfSettings(model_corrects_without_vo=("current",)))
    free = _feed(ekf_at_start(scenario.initial_pose.pose, model, inertial), steps, tau, keep=no_vo, every=every)
    assert np.linalg.norm(_error(*free[-1][:2])[:3]) > 5.0 * position[-1]


@pytest.mark.slow
def test_the_ahrs_bounds_the_heading_drift_over_200_m(scenario, model) -> None:
    steps, tau, sim = _truth_run(scenario, seed=5, duration=380.0)
    eta = np.array([r.eta for r in steps])
    assert np.linalg.norm(np.diff(eta[:, :3], axis=0), axis=1).sum() > 200.0
    every = lambda r: abs(r.t % 10.0) < 1e-6  # noqa: E731
    yaw = {}
    for name, settings in (("ahrs", None), ("vo_only", _without_ahrs())):
        record = _feed(ekf_at_start(scenario.initial_pose.pose, model, settings), steps, tau, every=every)
        yaw[name] = np.abs([_error(r, est)[5] for r, est, _ in record])
    bound = abs(sim.ahrs.heading_bias) + math.radians(1.0)
    assert yaw["ahrs"].max() < bound  # bounded by the compass, not growing with the distance
    assert yaw["ahrs"][-1] < yaw["vo_only"][-1]
    assert np.sqrt(np.mean(yaw["ahrs"] ** 2)) < np.sqrt(np.mean(yaw["vo_only"] ** 2))


def test_ahrs_input_is_checked_and_can_be_disabled(scenario, model) -> None:
    level = np.array([0.0, 0.0, -9.81])
    cov = np.diag(np.radians([0.5, 0.5, 2.0]) ** 2)
    ekf = ekf_at_start(scenario.initial_pose.pose, model)
    for k in range(20):
        ekf.process(ImuSample(0.01 * k, np.zeros(3), level))
    sd = np.sqrt(np.diag(ekf.P)[3:6])
    ekf.process(AttitudeSample(0.19, np.array([0.001, -0.001, 0.0]), cov))
    assert ekf.status.accepted["ahrs"] == 1
    assert np.all(np.sqrt(np.diag(ekf.P)[3:5]) < 0.6 * sd[:2])
    ekf.process(AttitudeSample(0.19, np.array([0.5, 0.0, 0.0]), cov))  # 0.5 rad off in roll
    assert ekf.status.gated["ahrs"] == 1
    ekf.process(AttitudeSample(0.19, np.array([np.nan, 0.0, 0.0]), cov))
    ekf.process(AttitudeSample(0.19, np.zeros(3), np.zeros((3, 3))))
    assert ekf.status.rejected["ahrs_bad"] == 2
    # a heading just below +pi against a state at 0: wrapped, not a 2 pi residual
    turned = ekf_at_start(_scenario(yaw_deg=180.0).initial_pose.pose, model)
    turned.process(AttitudeSample(0.0, np.array([0.0, 0.0, math.pi - 0.01]), cov))
    assert turned.status.accepted["ahrs"] == 1
    off = ekf_at_start(scenario.initial_pose.pose, model, _without_ahrs())
    off.process(AttitudeSample(0.0, np.zeros(3), cov))
    assert off.status.ignored == 1 and not off.status.accepted


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: EkfSettings(gate_probability=1.5), "gate_probability"),
        (lambda: EkfSettings(model_corrects=("nonsense",)), "model_corrects"),
        (lambda: EkfSettings(model_corrects_without_vo=("nonsense",)), "model_corrects_without_vo"),
        (lambda: EkfSettings(model_corrects=("current", "damping_scale")), "model_corrects"),  # considered only
        (lambda: EkfSettings(model_damping_uncertainty=-0.1), "model_damping_uncertainty"),
        (lambda: EkfSettings(vo_timeout=-1.0), "vo_timeout"),
        (lambda: EkfSettings(model_accel_std=math.nan), "model_accel_std"),
        (lambda: EkfSettings(gyro_noise_density=-1e-4), "gyro_noise_density"),
        (lambda: EkfSettings(model_iterations=0), "model_iterations"),
        (lambda: EkfSettings(visual_odometry=SensorSettings(components=(True, False, True))), "visual_odometry"),
        (lambda: SensorSettings(noise_scale=0.0), "noise_scale"),
        (lambda: SensorSettings(noise_std=(0.1, -0.1, 0.1)), "noise_std"),
        (lambda: InitialUncertainty(heading_bias=0.0), "heading_bias"),
        (lambda: InitialUncertainty(current=(0.3, 0.3)), "current"),
    ],
)
def test_settings_are_validated_naming_the_field(make, field: str) -> None:
    with pytest.raises(ValueError, match=f"^{field}: "):
        make()


def test_bad_initial_pose_is_rejected() -> None:
    with pytest.raises(ValueError):
        NavigationEkf(VehicleModel(load_scenario(SCENARIO).vehicle), initial_eta=[0.0, 0.0, math.nan, 0.0, 0.0, 0.0])


def test_the_prediction_integrates_the_mean_of_two_gyro_readings(model) -> None:
    # A roll oscillation of 0.2 rad/s at 1.5 Hz, read at 100 Hz: each reading is the rate
    # at its own instant. Integrating the mean of two readings (trapezoid) follows the
    # angle to 3e-5 rad; holding one reading over the interval would be 1e-3 rad off,
    # ten times what a stereo keyframe resolves.
    ekf = NavigationEkf(model, EkfSettings(use_model=False), initial_eta=np.zeros(6), t0=0.0)
    amplitude, omega, dt = 0.2, 2.0 * math.pi * 1.5, 0.01
    errors = []
    for k in range(101):
        t = k * dt
        rate = amplitude * math.sin(omega * t)
        roll = amplitude / omega * (1.0 - math.cos(omega * t))
        gravity = np.array([0.0, math.sin(roll), math.cos(roll)]) * -GRAVITY  # f = -R^T g at rest
        ekf.process(ImuSample(t, np.array([rate, 0.0, 0.0]), gravity))
        errors.append(abs(ekf.x[3] - roll))
    assert max(errors) < 1e-4


def test_after_an_imu_gap_the_aiding_sensors_are_fused_again(scenario, model) -> None:
    # The IMU is silent from 10 to 12 s (longer than max_imu_gap) while the vehicle turns.
    # Nothing is known about the motion in the gap, so at its end the velocity and the
    # attitude grow with the position; the VO and AHRS samples after it are fused again,
    # not gated out for good against a stale state (during the gap nothing predicts them).
    steps, tau, _ = _truth_run(_nominal(scenario), seed=5, duration=20.0)
    ekf = ekf_at_start(scenario.initial_pose.pose, model)
    ekf.control_input(0.0, tau)
    sigma, gated = {}, {}
    for r in steps:
        for m in r.messages:
            if not (isinstance(m, ImuSample) and 10.0 < m.t < 12.0):
                ekf.process(m)
        if round(r.t, 2) in (9.99, 12.0, 13.0):
            sigma[round(r.t, 2)] = np.sqrt(np.diag(ekf.P))
            gated[round(r.t, 2)] = dict(ekf.status.gated)
    assert ekf.status.rejected["imu_time_jump"] == 1
    grown = sigma[12.0] / sigma[9.99]
    assert grown[6:9].min() > 5.0 and grown[3:6].min() > 2.0  # velocity and attitude grew (AHRS at 12 s)
    # a second after the gap (the AHRS has turned the heading back), nothing is gated
    assert ekf.status.gated == gated[13.0]
    assert ekf.status.accepted["visual_odometry"] >= 35
    error = _error(steps[-1], ekf.estimate(steps[-1].t))
    assert np.all(np.abs(error[3:6]) < math.radians(2.0))
