"""The simulated DVL: beam geometry, bottom lock within range, noise and dropouts, and what it does for the EKF."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from merrow.config import ScenarioConfig, load_scenario
from merrow.control.pd import PdController
from merrow.estimation.ekf import ekf_at_start
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.sim.dvl import Dvl, beam_directions
from merrow.sim.references import Orbit
from merrow.sim.sensor_settings import DvlSettings
from merrow.sim.simulator import Simulator, SimulatorSettings


def test_janus_beams_are_unit_vectors_at_the_beam_angle() -> None:
    beams = beam_directions(25.0)
    np.testing.assert_allclose(np.linalg.norm(beams, axis=1), 1.0)
    np.testing.assert_allclose(np.degrees(np.arccos(beams[:, 2])), 25.0)
    np.testing.assert_allclose(beams.sum(axis=0)[:2], 0.0, atol=1e-12)  # opposed pairs


def test_bottom_lock_only_within_range_of_the_seabed() -> None:
    dvl = Dvl(DvlSettings(max_range=20.0, dropout_probability=0.0), 30.0, np.random.default_rng(0))
    nu = np.array([0.3, -0.1, 0.05, 0.0, 0.0, 0.0])
    near = np.array([0.0, 0.0, 15.0, 0.0, 0.0, 0.0])  # 15 m up: slant range 15 / cos(22.5) = 16.2 m
    np.testing.assert_allclose(dvl.beam_ranges(near), 15.0 / math.cos(math.radians(22.5)))
    sample = dvl.measure(0.0, near, nu)
    assert sample is not None
    assert np.all(np.abs(sample.velocity - nu[:3]) < 5 * np.sqrt(sample.variance))
    assert dvl.measure(0.2, np.array([0.0, 0.0, 9.0, 0.0, 0.0, 0.0]), nu) is None  # 21 m up: out of range
    # pitched 30 deg nose down 17 m up: the two aft beams lose the seabed, two beams are too few
    pitched = np.array([0.0, 0.0, 13.0, 0.0, math.radians(-30.0), 0.0])
    ranges = dvl.beam_ranges(pitched)
    assert np.sum(ranges <= 20.0) == 2
    assert dvl.measure(0.4, pitched, nu) is None
    assert Dvl(DvlSettings(), None, np.random.default_rng(0)).measure(0.0, near, nu) is None  # no seabed


def test_noise_matches_the_reported_variance_and_dropouts_happen() -> None:
    settings = DvlSettings(noise_std=0.01, noise_fraction=0.0, dropout_probability=0.2)
    dvl = Dvl(settings, 30.0, np.random.default_rng(4))
    eta, nu = np.array([0.0, 0.0, 20.0, 0.0, 0.0, 0.0]), np.array([0.2, 0.1, 0.0, 0.0, 0.0, 0.0])
    samples = [dvl.measure(0.2 * k, eta, nu) for k in range(2000)]
    got = [s for s in samples if s is not None]
    assert 0.15 < 1.0 - len(got) / len(samples) < 0.25
    errors = np.array([s.velocity - nu[:3] for s in got])
    variance = got[0].variance
    np.testing.assert_allclose(errors.var(axis=0), variance, rtol=0.15)
    assert variance[0] > variance[2]  # the beams are steep: the vertical is measured best


@pytest.fixture(scope="module")
def monopile() -> ScenarioConfig:
    scenario = load_scenario(LAUNCH_CONFIGS_DIR / "scenarios" / "monopile.yaml")
    return replace(scenario, initial_pose=replace(scenario.initial_pose, position=(-8.0, 0.0, 20.0), rpy_deg=(0, 0, 0)))


def test_the_simulator_publishes_dvl_samples_and_logs_the_lock(monopile: ScenarioConfig) -> None:
    assert monopile.sensors.dvl is not None
    sim = Simulator(monopile, settings=SimulatorSettings(depth_camera=False, scene=False, contact=False))
    sim.setup()
    log = sim.run(2.0)
    assert log.dvl.size == 10 and log.dvl["locked"].sum() >= 8
    assert "dvl_velocity" in log.arrays()


@pytest.mark.slow
def test_the_dvl_bounds_the_drift_when_visual_odometry_is_lost(monopile: ScenarioConfig) -> None:
    # One run of the perturbed vehicle on a circle (PD on the true state); two filters fed the same
    # messages, VO off in both (open water), the DVL fused in one.
    orbit = Orbit([0.0, 0.0], 8.0, 20.0, 0.3, start_angle=math.pi, revolutions=1.0)
    monopile = replace(monopile, truth=replace(monopile.truth, mismatch="perturbed"))
    sim = Simulator(monopile, seed=1, settings=SimulatorSettings(depth_camera=False, scene=False, contact=False))
    sim.controller = PdController(sim.model, monopile.vehicle.pd)
    est = monopile.vehicle.estimator
    blind = replace(est, visual_odometry=replace(est.visual_odometry, enabled=False))
    filters = {
        "dvl": ekf_at_start(monopile.initial_pose.pose, sim.model, blind),
        "no_dvl": ekf_at_start(
            monopile.initial_pose.pose, sim.model, replace(blind, dvl=replace(blind.dvl, enabled=False))
        ),
    }
    sim.setup()
    distance, previous = 0.0, None
    for _ in range(int(round(60.0 / sim.dt))):
        r = sim.step(orbit)
        for ekf in filters.values():
            ekf.control_input(r.t, sim.model.thruster_matrix @ r.thrust)
            for message in r.messages:
                ekf.process(message)
        if previous is not None:
            distance += float(np.linalg.norm(r.eta[:3] - previous))
        previous = r.eta[:3].copy()
    error = {name: float(np.linalg.norm(ekf.x[:3] - sim.state.eta[:3])) for name, ekf in filters.items()}
    assert filters["dvl"].status.accepted.get("dvl", 0) > 250
    assert error["dvl"] < 0.02 * distance  # 2 % of the distance over 18 m
    assert error["dvl"] < 0.2 * error["no_dvl"]
