"""The closed-loop simulator: rates, determinism, contact episodes, control, estimator hook."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from merrow.config import ScenarioConfig, load_scenario
from merrow.control.pd import PdController, PdGains
from merrow.estimation.sensors import DvlSample
from merrow.frames import Pose, wrap_angle
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.sim.references import HoldPose, Orbit, default_orbit
from merrow.sim.simulator import Simulator, SimulatorSettings
from merrow.types import (
    AttitudeSample,
    DepthFrame,
    Estimator,
    ImuSample,
    PressureDepthSample,
    VehicleState,
    VisualOdometrySample,
)
from merrow.wiring import make_controller, make_estimator

NO_CAMERA = SimulatorSettings(depth_camera=False)


@pytest.fixture(scope="module")
def monopile() -> ScenarioConfig:
    return load_scenario(LAUNCH_CONFIGS_DIR / "scenarios" / "monopile.yaml")


@pytest.fixture(scope="module")
def gravity_base() -> ScenarioConfig:
    return load_scenario(LAUNCH_CONFIGS_DIR / "scenarios" / "gravity_base.yaml")


def _nominal(scenario: ScenarioConfig) -> ScenarioConfig:
    """The scenario with the simulator flying the vehicle file exactly (no truth mismatch)."""
    return replace(scenario, truth=replace(scenario.truth, mismatch="none"))


def test_sensor_rates_and_log_columns(monopile: ScenarioConfig) -> None:
    sim = Simulator(monopile)
    sim.setup()
    log = sim.run(2.0)
    assert log.states.size == 200
    assert np.allclose(np.diff(log.states["t"]), monopile.simulation.dt)
    assert log.imu.size == 200 and log.pressure.size == 20 and log.depth.size == 10
    assert log.visual_odometry.size == 9  # the first keyframe has nothing to compare with
    assert np.allclose(log.pressure["t"], np.arange(20) * 0.1)
    # Facing the pile from 7 m: the camera sees it and VO tracks (bar random dropouts).
    assert np.all(log.depth["valid_fraction"] > 0.2)
    assert log.visual_odometry["valid"].mean() > 0.5
    arrays = log.arrays()
    for key in (
        "t",
        "eta",
        "nu",
        "thrust",
        "current",
        "imu_specific_force",
        "vo_valid",
        "depth_valid_fraction",
        "collision_t",
    ):
        assert key in arrays


def test_vo_fails_when_the_view_is_empty(gravity_base: ScenarioConfig) -> None:
    # Facing away from the structure, 13 m above the seabed, with a 10 m camera.
    sim = Simulator(gravity_base)
    sim.setup()
    sim.set_state([-13.0, 0.0, 32.0, 0.0, 0.0, math.pi])
    log = sim.run(1.0)
    assert np.all(log.depth["valid_fraction"] == 0.0)
    assert not log.visual_odometry["valid"].any()


def test_runs_are_deterministic_per_seed(monopile: ScenarioConfig) -> None:
    monopile = replace(monopile, truth=replace(monopile.truth, seed=5))  # one vehicle for every run seed

    def run(seed: int) -> dict[str, np.ndarray]:
        sim = Simulator(monopile, controller=PdController(Simulator(monopile).model), seed=seed, settings=NO_CAMERA)
        sim.setup()
        return sim.run(1.0, HoldPose(Pose(np.array([-9.0, 0.0, 20.0])))).arrays()

    a, b, c = run(1), run(1), run(2)
    for key in ("eta", "thrust", "imu_specific_force", "pressure_depth", "vo_delta"):
        assert np.array_equal(a[key], b[key]), key
    assert np.array_equal(a["eta"], c["eta"])  # truth does not depend on sensor noise
    assert not np.array_equal(a["imu_specific_force"], c["imu_specific_force"])


def test_station_keeping_in_current(monopile: ScenarioConfig) -> None:
    # The PD on the vehicle its gains were set for; on the shipped perturbed vehicle (seed 0) it ends
    # 0.11 m off, outside this bound (a PD without integral action against a model error).
    monopile = _nominal(monopile)
    sim = Simulator(monopile, settings=NO_CAMERA)
    sim.controller = make_controller("pd", monopile, sim.model)
    sim.setup()
    target = Pose(np.array([-9.0, 1.0, 19.0]), np.array([0.0, 0.0, 0.3]))
    log = sim.run(40.0, HoldPose(target))
    eta = log.states["eta"]
    assert np.linalg.norm(eta[-1, :3] - target.position) < 0.05
    assert abs(float(wrap_angle(eta[-1, 5] - 0.3))) < 0.02
    assert np.abs(eta[-1, 3:5]).max() < 0.02
    assert np.all(log.states["thrust"] <= sim.model.thrust_max + 1e-9)
    assert np.all(log.states["thrust"] >= sim.model.thrust_min - 1e-9)


def test_orbit_tracking_with_pd(gravity_base: ScenarioConfig) -> None:
    # As above: on the shipped perturbed vehicle the horizontal RMS is 0.115 m, outside this bound.
    gravity_base = _nominal(gravity_base)
    sim = Simulator(gravity_base, settings=NO_CAMERA)
    sim.controller = PdController(sim.model)
    sim.setup()
    orbit = default_orbit(gravity_base)
    start = np.asarray(gravity_base.initial_pose.position)
    assert orbit.radius == pytest.approx(np.hypot(start[0], start[1])) and orbit.depth == pytest.approx(start[2])
    assert orbit.sample(0.0).position[:3] == pytest.approx(start)
    assert orbit.sample(0.0).position[3] == pytest.approx(math.atan2(-start[1], -start[0]))  # facing the centre
    log = sim.run(40.0, orbit)
    t, eta = log.states["t"], log.states["eta"]
    ref = np.array([orbit.sample(float(x)).position for x in t])
    settled = t > 10.0
    horizontal = np.linalg.norm(eta[settled, :2] - ref[settled, :2], axis=1)
    assert np.sqrt(np.mean(horizontal**2)) < 0.1
    assert np.abs(wrap_angle(eta[settled, 5] - ref[settled, 3])).max() < 0.1
    # The vehicle really moved along the circle.
    assert np.linalg.norm(eta[-1, :2] - eta[0, :2]) > 0.8 * orbit.speed * 40.0


def test_orbit_reference_is_analytic() -> None:
    orbit = Orbit([1.0, 2.0], radius=8.0, depth=12.0, speed=0.3, start_angle=0.5)
    h = 1e-4
    for t in (3.0, 50.0):
        s, before, after = orbit.sample(t), orbit.sample(t - h), orbit.sample(t + h)
        numeric_v = (after.position - before.position) / (2 * h)
        numeric_v[3] = float(wrap_angle(after.position[3] - before.position[3])) / (2 * h)
        assert np.allclose(s.velocity, numeric_v, atol=1e-6)
        assert np.allclose(s.acceleration, (after.velocity - before.velocity) / (2 * h), atol=1e-5)
        assert np.linalg.norm(s.position[:2] - [1.0, 2.0]) == pytest.approx(8.0)
        assert np.linalg.norm(s.velocity[:2]) == pytest.approx(0.3)
        # Facing the centre.
        to_centre = np.array([1.0, 2.0]) - s.position[:2]
        assert float(wrap_angle(math.atan2(to_centre[1], to_centre[0]) - s.position[3])) == pytest.approx(0.0, abs=1e-9)
    assert orbit.duration == pytest.approx(2 * math.pi * 8.0 / 0.3)
    end = orbit.sample(orbit.duration + 10.0)
    assert np.allclose(end.velocity, 0.0) and np.allclose(end.position[:2], orbit.sample(orbit.duration).position[:2])


def test_contact_is_counted_once_per_episode(monopile: ScenarioConfig) -> None:
    sim = Simulator(monopile, settings=NO_CAMERA)
    sim.setup()
    touching = [-3.1, 0.0, 20.0, 0.0, 0.0, 0.0]  # pile radius 3 m, box half-length 0.23 m
    clear = [-6.0, 0.0, 20.0, 0.0, 0.0, 0.0]
    sim.set_state(touching)
    sim.run(1.0)
    assert len(sim.log.collisions) == 1
    event = sim.log.collisions[0]
    assert event.what == "monopile" and event.penetration > 0.05 and event.t == pytest.approx(0.0)
    assert sim.log.states["in_contact"][-1]
    sim.set_state(clear)
    sim.run(0.5)
    assert len(sim.log.collisions) == 1 and not sim.log.states["in_contact"][-1]
    sim.set_state(touching)
    sim.run(0.5)
    assert len(sim.log.collisions) == 2
    assert sim.log.collisions[1].t == pytest.approx(1.5)
    assert sim.min_clearance == 0.0


def test_min_clearance_is_the_smallest_measured_box_distance(gravity_base: ScenarioConfig) -> None:
    from merrow.sim.scene import Scene

    sim = Simulator(gravity_base, settings=NO_CAMERA)
    sim.controller = PdController(sim.model)
    sim.setup()
    assert sim.min_clearance is None
    sim.run(6.0, default_orbit(gravity_base))
    # Measured at 5 Hz (every 20th step of 10 ms): recompute those from scratch.
    scene = Scene.from_scenario(gravity_base)
    eta = sim.log.states["eta"]
    size = gravity_base.vehicle.size
    expected = min(scene.vehicle_clearance(Pose.from_eta(eta[k]), size) for k in range(0, len(eta), 20))
    assert sim.min_clearance == pytest.approx(expected, abs=1e-9)
    assert 0.5 < expected < 20.0
    # Without contact checks there is nothing to report.
    silent = Simulator(gravity_base, settings=SimulatorSettings(depth_camera=False, contact=False))
    silent.run(0.5)
    assert silent.min_clearance is None


class RecordingEstimator:
    """Passes on the truth it is told about, shifted, and records what it got."""

    def __init__(self, scenario: ScenarioConfig) -> None:
        self.messages: list[object] = []
        self.inputs: list[tuple[float, np.ndarray]] = []
        self.offset = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
        self._eta = np.concatenate([scenario.initial_pose.position, np.radians(scenario.initial_pose.rpy_deg)])

    def process(self, message: ImuSample | VisualOdometrySample | PressureDepthSample | DepthFrame) -> None:
        self.messages.append(message)

    def control_input(self, t: float, wrench: np.ndarray) -> None:
        self.inputs.append((t, wrench))

    def estimate(self, t: float) -> VehicleState:
        return VehicleState(t, self._eta + self.offset, np.zeros(6), np.zeros(3))


def test_estimator_feeds_the_controller(monopile: ScenarioConfig) -> None:
    estimator = RecordingEstimator(monopile)
    assert isinstance(estimator, Estimator)
    sim = Simulator(monopile, estimator=estimator)
    sim.controller = PdController(sim.model, PdGains(feedforward=False))
    sim.setup()
    log = sim.run(1.0)
    times = [m.t for m in estimator.messages]
    assert times == sorted(times)
    kinds = {type(m) for m in estimator.messages}
    assert kinds == {ImuSample, PressureDepthSample, AttitudeSample, VisualOdometrySample, DepthFrame, DvlSample}
    assert len(estimator.inputs) == 20  # 20 Hz controller
    assert np.allclose(log.states["eta_estimate"][-1], log.states["eta"][0] + estimator.offset)
    # The estimate says "0.5 m too far north": the controller pushes south.
    assert np.mean([w[0] for _, w in estimator.inputs]) < 0


def test_wiring_names(monopile: ScenarioConfig) -> None:
    sim = Simulator(monopile)
    assert isinstance(make_controller("pd", monopile, sim.model), PdController)
    assert make_estimator("truth", monopile, sim.model) is None
    with pytest.raises(ValueError, match=r"controller: expected one of \[.*'pd'.*\], got 'lqr'"):
        make_controller("lqr", monopile, sim.model)
    with pytest.raises(ValueError, match="truth"):
        make_estimator("magic", monopile, sim.model)


def test_step_before_setup_is_an_error(monopile: ScenarioConfig) -> None:
    with pytest.raises(RuntimeError, match="setup"):
        Simulator(monopile).step()
    with pytest.raises(ValueError, match="controller_rate"):
        SimulatorSettings(controller_rate=0.0)


class FailingController:
    """A controller that breaks after a while, to check what a crashed run leaves."""

    def __init__(self, inner: PdController, fail_at: float) -> None:
        self.inner = inner
        self.fail_at = fail_at

    def step(self, t: float, state: VehicleState, reference) -> np.ndarray:
        if t >= self.fail_at:
            raise RuntimeError("thruster bus lost")
        return self.inner.step(t, state, reference)


def test_exception_mid_run_leaves_readable_outputs(monopile: ScenarioConfig, tmp_path) -> None:
    from mcap.reader import make_reader

    from merrow.sim.recording import record_run

    sim = Simulator(monopile, settings=NO_CAMERA)
    sim.controller = FailingController(PdController(sim.model), fail_at=1.0)
    outcome = record_run(sim, 5.0, tmp_path, default_orbit(monopile))
    assert outcome.interrupted and isinstance(outcome.error, RuntimeError)
    assert outcome.summary["duration"] == pytest.approx(1.0) and "thruster bus lost" in outcome.summary["error"]
    assert outcome.summary["min_clearance"] == sim.min_clearance and 0.5 < sim.min_clearance < 20.0
    with (tmp_path / "log.mcap").open("rb") as stream:
        topics = [channel.topic for _, channel, _ in make_reader(stream).iter_messages()]
    assert topics.count("/vehicle/pose") == 20 and topics.count("/events") == 2
    assert np.load(tmp_path / "states.npz")["t"].size == 100
    assert (tmp_path / "trajectory.png").stat().st_size > 0


def test_recording_converts_ned_to_z_up() -> None:
    from scipy.spatial.transform import Rotation

    from merrow.sim.recording import viewer_pose

    # 1 m north, 2 m east, 3 m deep, heading east (yaw 90 deg).
    position, quaternion = viewer_pose(np.array([1.0, 2.0, 3.0, 0.0, 0.0, math.pi / 2]))
    assert position == pytest.approx([2.0, 1.0, -3.0])
    rotation = Rotation.from_quat(quaternion)
    assert rotation.apply([1.0, 0.0, 0.0]) == pytest.approx(
        [1.0, 0.0, 0.0], abs=1e-12
    )  # forward points east (viewer x)
    assert rotation.apply([0.0, 0.0, 1.0]) == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)  # body up stays up


def test_compiled_dynamics_equal_the_virtual_machine_bit_for_bit(
    monopile: ScenarioConfig, tmp_path, monkeypatch
) -> None:
    monopile = _nominal(monopile)  # a perturbed plant is new every run and never compiled

    def run(settings: SimulatorSettings) -> np.ndarray:
        sim = Simulator(monopile, settings=settings)
        sim.controller = PdController(sim.model)
        sim.run(3.02, default_orbit(monopile))
        sim.set_state(sim.state.eta, sim.state.nu)  # mid-period: the rest of it runs uncompiled
        sim.run(0.53, default_orbit(monopile))
        return np.hstack([sim.log.states["eta"], sim.log.states["nu"]])

    compiled = run(SimulatorSettings(depth_camera=False, compile_cache_dir=str(tmp_path)))
    assert len(list(tmp_path.glob("sim_block_*.so"))) == 1
    interpreted = run(SimulatorSettings(depth_camera=False, compiled_dynamics=False))
    assert np.array_equal(compiled, interpreted)
    # Without a compiler the simulator falls back to the virtual machine.
    monkeypatch.setattr("merrow.control.compiled.shutil.which", lambda name: None)
    fallback = run(SimulatorSettings(depth_camera=False, compile_cache_dir=str(tmp_path / "none")))
    assert np.array_equal(fallback, interpreted) and not (tmp_path / "none").exists()
