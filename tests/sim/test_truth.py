"""The simulated vehicle apart from its file: the exact nominal case, seeded draws, thrusters, tether, MPC."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from merrow.config import ScenarioConfig, load_scenario
from merrow.control.mpc import MPCController
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.sim.references import Orbit, default_orbit
from merrow.sim.simulator import Simulator, SimulatorSettings
from merrow.sim.truth import TetherSettings, TruthSettings, draw_truth, nothing_perturbed
from merrow.wiring import make_controller

OPEN_WATER = SimulatorSettings(depth_camera=False, scene=False, contact=False)
# Nothing but the plant: every spread, the lag, the deadband and the gains off.
EXACT = nothing_perturbed()


@pytest.fixture(scope="module")
def monopile() -> ScenarioConfig:
    return load_scenario(LAUNCH_CONFIGS_DIR / "scenarios" / "monopile.yaml")


def _nominal(scenario: ScenarioConfig) -> ScenarioConfig:
    return replace(
        scenario, truth=replace(scenario.truth, mismatch="none"), sensors=replace(scenario.sensors, dvl=None)
    )


def test_no_mismatch_flies_the_vehicle_file_as_before(monopile: ScenarioConfig) -> None:
    # Recorded with the simulator before the truth block existed (PD on the true state, seed 3, 4 s of
    # the default orbit), when vehicle files had instant thrusters: mismatch none must give the same run.
    scenario = _nominal(monopile)
    scenario = replace(scenario, vehicle=replace(scenario.vehicle, thruster_lag=0.0))
    sim = Simulator(scenario, seed=3, settings=SimulatorSettings(depth_camera=False))
    sim.controller = make_controller("pd", scenario, sim.model)
    sim.setup()
    log = sim.run(4.0, default_orbit(scenario))
    assert sim.plant is sim.model
    expected = [-9.928513843440179, -1.1684502489537762, 20.0, -5.454684800327359e-15, 2.6307714118183012e-15]
    expected += [0.09645344429457915, 0.006724839949353376, -0.3019108062751677, -1.7921362370948515e-15]
    expected += [1.2440477726588715e-16, -1.877216569523925e-16, 0.030110338644339655]
    np.testing.assert_allclose(np.concatenate([sim.state.eta, sim.state.nu]), expected, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(
        log.imu["specific_force"][-1], [0.03527239547400392, 0.016508397105217298, -9.782285700102936], atol=1e-12
    )


def test_no_mismatch_flies_the_vehicle_files_thruster_lag(monopile: ScenarioConfig) -> None:
    still = replace(monopile, current=replace(monopile.current, velocity=(0.0, 0.0, 0.0)))
    lag = still.vehicle.thruster_lag
    assert lag > 0.0  # the shipped BlueROV2 Heavy's T200s
    sim, _ = _surge(still, replace(still.truth, mismatch="none"), 10.0, 0.3)
    assert sim.plant is sim.model and sim.truth.thruster_lag == lag
    np.testing.assert_allclose(sim._force[:4], 10.0 * (1.0 - math.exp(-0.3 / lag)), rtol=1e-6)


def test_draws_are_seeded_bounded_and_reported(monopile: ScenarioConfig) -> None:
    vehicle, rho = monopile.vehicle, monopile.water.density
    settings = replace(monopile.truth, mismatch="perturbed")  # the file's spreads
    a = draw_truth(settings, vehicle, rho, 5)
    assert a.summary() == draw_truth(settings, vehicle, rho, 5).summary()
    b = draw_truth(settings, vehicle, rho, 6)
    assert a.vehicle.linear_damping != b.vehicle.linear_damping
    assert (
        draw_truth(replace(settings, seed=9), vehicle, rho, 5).summary()
        == draw_truth(replace(settings, seed=9), vehicle, rho, 6).summary()
    )
    for draw in (a, b):
        summary = draw.summary()
        for key, spread in (
            ("added_mass_factors", settings.added_mass),
            ("linear_damping_factors", settings.linear_damping),
        ):
            factors = np.asarray(summary[key])
            assert np.all(np.abs(factors - 1.0) <= spread) and np.ptp(factors) > 0
        assert abs(draw.vehicle.mass / vehicle.mass - 1.0) <= settings.mass
        # net buoyancy moves by the offset only, not by the mass change
        nominal_net = (rho * vehicle.displaced_volume - vehicle.mass) * 9.81
        assert abs(summary["net_buoyancy_n"] - nominal_net) <= settings.buoyancy_offset * vehicle.mass * 9.81 + 1e-9
        lag = summary["thruster_lag_s"]
        assert settings.thruster_lag is None  # around the vehicle file's
        assert abs(lag / vehicle.thruster_lag - 1.0) <= settings.thruster_lag_spread
        forward, reverse = np.asarray(summary["thrust_forward_gains"]), np.asarray(summary["thrust_reverse_gains"])
        assert not np.allclose(forward, reverse)  # asymmetric
    normal = draw_truth(replace(settings, distribution="normal"), vehicle, rho, 5).summary()
    assert np.all(np.abs(np.asarray(normal["linear_damping_factors"]) - 1.0) <= 2.5 * settings.linear_damping)
    none = draw_truth(replace(settings, mismatch="none"), vehicle, rho, 5)
    assert none.vehicle is vehicle and none.summary() == {"mismatch": "none"}
    assert not none.ideal_thrusters  # the file's lag
    assert draw_truth(EXACT, vehicle, rho, 5).ideal_thrusters
    assert not draw_truth(replace(EXACT, thruster_deadband=0.3), vehicle, rho, 5).ideal_thrusters


def test_bad_truth_settings_are_rejected_naming_the_field() -> None:
    with pytest.raises(ValueError, match="mismatch"):
        TruthSettings(mismatch="wild")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="linear_damping"):
        TruthSettings(linear_damping=-0.1)
    with pytest.raises(ValueError, match="thruster_lag"):
        TruthSettings(thruster_lag=math.nan)
    with pytest.raises(ValueError, match="tension"):
        TetherSettings(tension=-1.0)


def _surge(
    scenario: ScenarioConfig, truth: TruthSettings, thrust: float, duration: float = 1.0
) -> tuple[Simulator, float]:
    sim = Simulator(replace(_nominal(scenario), truth=truth), settings=OPEN_WATER)
    sim.setup()
    forces = np.zeros(sim.model.n_thrusters)
    forces[:4] = thrust  # the four vectored thrusters together: pure surge
    sim.set_thrust(forces)
    sim.run(duration)
    return sim, float(sim.state.nu[0])


def test_thruster_lag_deadband_and_gains_shape_the_thrust(monopile: ScenarioConfig) -> None:
    still = replace(monopile, current=replace(monopile.current, velocity=(0.0, 0.0, 0.0)))
    _, exact = _surge(still, EXACT, 10.0, 0.3)
    lagged_sim, lagged = _surge(still, replace(EXACT, thruster_lag=0.2), 10.0, 0.3)
    # a 0.2 s lag gives about 1 - 0.2 / 0.3 * (1 - e^-1.5) = 0.48 of the impulse after 0.3 s
    assert 0.35 < lagged / exact < 0.6
    np.testing.assert_allclose(lagged_sim._force[:4], 10.0 * (1.0 - math.exp(-1.5)), rtol=1e-6)
    _, dead = _surge(still, replace(EXACT, thruster_deadband=2.0), 1.5)
    assert abs(dead) < 1e-9
    _, exact_slow = _surge(still, EXACT, 1.5)
    assert exact_slow > 1e-3
    gains_sim, _ = _surge(still, replace(EXACT, thrust_gain=0.3), 10.0, 0.05)
    expected = gains_sim.truth.produced(gains_sim._thrust)
    np.testing.assert_allclose(gains_sim._force, expected)
    assert not np.allclose(expected[:4], gains_sim._thrust[:4])


def test_a_tether_pulls_towards_its_anchor(monopile: ScenarioConfig) -> None:
    still = replace(monopile, current=replace(monopile.current, velocity=(0.0, 0.0, 0.0)))
    start = np.array(still.initial_pose.position)
    anchor = (start[0] + 20.0, start[1], 0.0)
    free, _ = _surge(still, EXACT, 0.0, 5.0)
    tethered, _ = _surge(still, replace(EXACT, tether=TetherSettings(anchor=anchor, tension=5.0)), 0.0, 5.0)
    moved = tethered.state.eta[:3] - free.state.eta[:3]
    assert moved[0] > 0.05  # towards the anchor's north
    assert moved[2] < 0.0  # and up


def _orbit_rms(scenario: ScenarioConfig, seed: int) -> tuple[float, float]:
    orbit = Orbit([0.0, 0.0], 8.0, 20.0, 0.3, start_angle=math.pi, revolutions=0.4)
    sim = Simulator(scenario, seed=seed, settings=replace(OPEN_WATER, controller_rate=10.0))
    sim.controller = MPCController(sim.model, scenario.vehicle.mpc, trajectory=orbit)
    sim.setup()
    errors = []
    for _ in range(int(round(40.0 / sim.dt))):
        r = sim.step(orbit)
        if r.t >= 10.0:
            errors.append(float(np.linalg.norm(r.eta[:3] - orbit.sample(r.t).position[:3])))
    return float(np.sqrt(np.mean(np.square(errors)))), max(errors)


@pytest.mark.slow
def test_the_mpc_tracks_a_perturbed_vehicle_worse_but_within_bounds(monopile: ScenarioConfig) -> None:
    # The MPC sees the true state and current (no estimator): what is left is the model mismatch.
    start = replace(monopile.initial_pose, position=(-8.0, 0.0, 20.0), rpy_deg=(0.0, 0.0, 0.0))
    scenario = replace(monopile, initial_pose=start, sensors=replace(monopile.sensors, dvl=None))
    matched, _ = _orbit_rms(replace(scenario, truth=replace(scenario.truth, mismatch="none")), 1)
    scenario = replace(scenario, truth=replace(scenario.truth, mismatch="perturbed"))  # the file's spreads
    for seed in (1, 2):
        rms, worst = _orbit_rms(scenario, seed)
        # within a tenth of the runtime monitor's 1 m tracking bound, and the mismatch shows
        assert worst < 0.1
        assert rms > 10.0 * matched
