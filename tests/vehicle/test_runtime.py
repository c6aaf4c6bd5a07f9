"""The vehicle runtime's parts: reference windows, deadline statistics, failsafes, the config, the sim vehicle."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from merrow.cli import app
from merrow.config import ConfigError, load_config, load_runtime
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.sim.sim_vehicle import SimVehicle
from merrow.sim.simulator import SimulatorSettings
from merrow.types import DepthFrame, ImuSample, PressureDepthSample, ReferenceSample
from merrow.vehicle.failsafe import Observation, Supervisor
from merrow.vehicle.interface import CameraPitchCommand, VehicleInterface, WrenchCommand
from merrow.vehicle.reference import ReferenceWindow, surfacing
from merrow.vehicle.settings import FailsafeSettings, FaultSettings
from merrow.vehicle.timing import LoopStats

RUNTIME = LAUNCH_CONFIGS_DIR / "runtimes" / "sim_gravity_base.yaml"
MISSION = LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_inspection.yaml"


def ramp(t: float) -> ReferenceSample:
    return ReferenceSample(t, np.array([t, 0.0, 5.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(4))


def test_reference_window_interpolates_inside_and_holds_at_rest_past_its_end() -> None:
    window = ReferenceWindow.sample(ramp, 10.0, 2.0, 0.5)
    assert window.times[0] == 10.0 and window.end == pytest.approx(12.0)
    inside = window.at(10.25)
    assert inside.position[0] == pytest.approx(10.25)
    assert inside.velocity[0] == pytest.approx(1.0)
    after = window.at(15.0)
    assert after.position[0] == pytest.approx(12.0)
    assert not np.any(after.velocity)


def test_reference_window_interpolates_yaw_the_short_way_round() -> None:
    def turning(t: float) -> ReferenceSample:
        yaw = 3.1 if t < 0.5 else -3.1
        return ReferenceSample(t, np.array([0.0, 0.0, 0.0, yaw]), np.zeros(4), np.zeros(4))

    window = ReferenceWindow.sample(turning, 0.0, 1.0, 1.0)
    yaw = window.at(0.5).position[3]
    assert abs(abs(yaw) - np.pi) < 0.05  # through +-pi, not through 0


def test_surfacing_rises_at_the_configured_speed_and_stops_at_the_surface() -> None:
    start = np.array([1.0, 2.0, 3.0, 0.5])
    assert surfacing(4.0, start, 0.0, 0.5).position[2] == pytest.approx(1.0)
    top = surfacing(100.0, start, 0.0, 0.5)
    assert top.position[2] == 0.0 and top.velocity[2] == 0.0


def test_loop_stats_count_overruns_and_measure_jitter() -> None:
    stats = LoopStats("control", 0.05, 0.05)
    wakes = [0.0, 0.05, 0.101, 0.15]
    for i, woke in enumerate(wakes):
        stats.record(0.05 * i, woke, woke + (0.07 if i == 2 else 0.01))
    summary = stats.summary()
    assert stats.overruns == 1
    assert summary["period_jitter_ms_max"] == pytest.approx(1.0, abs=1e-6)
    assert summary["rate_hz_achieved"] == pytest.approx(20.0)


def observation(t: float, **changes: object) -> Observation:
    fields: dict[str, object] = {
        "t": t,
        "sensor_age": {"imu": 0.01, "pressure": 0.05, "vo": 0.1},
        "operator_age": 0.0,
        "link": "connected",
    }
    fields.update(changes)
    return Observation(**fields)  # type: ignore[arg-type]


def test_a_silent_sensor_holds_station_and_releases_only_after_staying_clear() -> None:
    sup = Supervisor(FailsafeSettings(recover_time=1.0))
    assert sup.update(observation(0.0)) == "none"
    assert sup.update(observation(1.0, sensor_age={"imu": 0.6, "pressure": 0.0, "vo": 0.0})) == "hold"
    assert sup.refuse_goals
    assert sup.update(observation(1.5)) == "hold"  # clear, but not for long enough
    assert sup.update(observation(2.6)) == "none"
    whats = [(e.what, e.name) for e in sup.events]
    assert ("trigger", "imu_timeout") in whats and ("recover", "imu_timeout") in whats


def test_operator_loss_holds_then_surfaces_unless_the_mission_may_continue() -> None:
    settings = FailsafeSettings(operator_timeout=10.0, operator_surface_after=30.0)
    sup = Supervisor(settings)
    assert sup.update(observation(0.0, operator_age=5.0)) == "none"
    assert sup.update(observation(1.0, operator_age=11.0)) == "hold"
    assert sup.update(observation(2.0, operator_age=41.0)) == "surface"
    carry_on = Supervisor(FailsafeSettings(operator_timeout=10.0, operator_continue=True))
    assert carry_on.update(observation(0.0, operator_age=100.0)) == "none"
    assert [e.name for e in carry_on.events if e.what == "trigger"] == ["operator_lost"]


def test_the_strongest_action_wins_and_a_leak_never_recovers() -> None:
    sup = Supervisor(FailsafeSettings(recover_time=0.0))
    assert sup.update(observation(0.0, link="lost", position_std=10.0)) == "stop"
    assert sup.update(observation(1.0, link="lost", leak=True)) == "surface"
    assert sup.update(observation(2.0)) == "surface"  # link back, std fine: the leak stays
    assert "leak" in sup.active and "vehicle_link_lost" not in sup.active


def test_sustained_saturation_abandons_the_goal_and_overruns_switch_the_controller() -> None:
    sup = Supervisor(FailsafeSettings(saturation_time=2.0, overrun_limit=3, overrun_window=10.0))
    for t in np.arange(0.0, 1.9, 0.1):
        sup.update(observation(float(t), saturated=True))
    assert not sup.abandon_goal
    sup.update(observation(2.05, saturated=True))
    assert sup.abandon_goal and sup.action == "hold"
    for t in (3.0, 3.1):
        sup.update(observation(t, overran=True))
    assert not sup.fallback
    sup.update(observation(3.2, overran=True))
    assert sup.fallback


def test_the_shipped_runtime_validates_and_names_its_mission() -> None:
    config = load_runtime(RUNTIME)
    assert config.kind == "runtime"
    assert config.mission.name == "gravity_base_inspection"
    assert config.loops.processes and config.vehicle.pacing == "realtime"


def write_runtime(path: Path, **changes: object) -> Path:
    data: dict[str, object] = {"kind": "runtime", "name": "t", "mission": str(MISSION)}
    data.update(changes)
    path.write_text(yaml.safe_dump(data))
    return path


def problems(path: Path) -> list[str]:
    with pytest.raises(ConfigError) as error:
        load_config(path)
    return error.value.problems


def test_bad_runtime_files_are_rejected_with_the_key_and_the_expectation(tmp_path: Path) -> None:
    free = write_runtime(tmp_path / "free.yaml", vehicle={"pacing": "free"})
    assert any("loops" in p and "processes: false" in p for p in problems(free))
    fault = write_runtime(tmp_path / "fault.yaml", faults=[{"kind": "sensor_dropout", "at": 1.0}])
    assert any("faults[0]" in p and "sensor" in p for p in problems(fault))
    rate = write_runtime(tmp_path / "rate.yaml", loops={"control_rate": 20.0, "poll_rate": 10.0})
    assert any("poll_rate" in p and "control_rate" in p for p in problems(rate))
    missing = write_runtime(tmp_path / "missing.yaml", mission="nowhere.yaml")
    assert any("mission" in p for p in problems(missing))


def test_merrow_validate_accepts_and_rejects_runtime_files(tmp_path: Path) -> None:
    runner = CliRunner()
    ok = runner.invoke(app, ["validate", str(RUNTIME)])
    assert ok.exit_code == 0 and "runtime" in ok.output
    bad = write_runtime(tmp_path / "bad.yaml", loops={"control_rate": 0.0})
    rejected = runner.invoke(app, ["validate", str(bad)])
    assert rejected.exit_code == 2 and "control_rate" in rejected.output


def open_water_vehicle(faults: tuple[FaultSettings, ...] = (), epoch: float = 0.0) -> SimVehicle:
    scenario = load_runtime(RUNTIME).mission.scenario
    settings = SimulatorSettings(scene=False, depth_camera=False, contact=False)
    return SimVehicle(scenario, faults=faults, coverage_spacing=None, settings=settings, epoch=epoch)


def test_the_simulated_vehicle_implements_the_interface_and_stamps_on_the_runtime_clock() -> None:
    vehicle = open_water_vehicle(epoch=100.0)
    assert isinstance(vehicle, VehicleInterface)
    vehicle.clock.sleep_until(100.5)
    messages = vehicle.poll(100.5)
    times = [m.t for m in messages]
    assert times == sorted(times) and 100.0 <= times[0] and times[-1] <= 100.5
    assert sum(isinstance(m, ImuSample) for m in messages) == 50  # 100 Hz
    assert vehicle.poll(100.5) == []


def test_the_simulated_vehicle_obeys_its_faults() -> None:
    faults = (
        FaultSettings(kind="sensor_dropout", sensor="pressure", at=0.0, duration=1.0),
        FaultSettings(kind="heartbeat_loss", at=0.0, duration=1.0),
        FaultSettings(kind="leak", at=1.0),
    )
    vehicle = open_water_vehicle(faults)
    assert vehicle.arm(False) is False  # refused: the link is down
    vehicle.send(WrenchCommand(0.0, np.ones(6)))
    assert vehicle.ignored_commands == 1
    vehicle.clock.sleep_until(0.9)
    assert not any(isinstance(m, PressureDepthSample) for m in vehicle.poll(0.9))
    assert vehicle.status(0.9).link == "lost" and not vehicle.status(0.9).leak
    vehicle.clock.sleep_until(1.5)
    assert any(isinstance(m, PressureDepthSample) for m in vehicle.poll(1.5))
    status = vehicle.status(1.5)
    assert status.link == "connected" and status.leak


def test_the_simulated_vehicle_stops_its_thrusters_when_commands_stop() -> None:
    vehicle = open_water_vehicle()
    vehicle.command_timeout = 0.5
    assert vehicle.arm(True)
    vehicle.send(WrenchCommand(0.0, np.array([40.0, 0, 0, 0, 0, 0])))
    vehicle.clock.sleep_until(0.3)
    assert np.any(vehicle.sim.log.states["thrust"][-1])
    vehicle.clock.sleep_until(1.0)
    assert not np.any(vehicle.sim.log.states["thrust"][-1])


def test_the_simulated_vehicle_tilts_its_camera_on_command_and_its_frames_say_so() -> None:
    scenario = load_runtime(RUNTIME).mission.scenario
    vehicle = SimVehicle(scenario, coverage_spacing=None, settings=SimulatorSettings(contact=False))
    rest = math.radians(scenario.sensors.depth_camera.mount.rpy_deg[1])
    vehicle.send(CameraPitchCommand(0.0, math.radians(30.0)))
    vehicle.clock.sleep_until(3.0)  # 55 degrees at 30 degrees/s: there after 1.8 s
    pitches = [m.mount.rpy[1] for m in vehicle.poll(3.0) if isinstance(m, DepthFrame) and m.mount is not None]
    assert pitches[0] == pytest.approx(rest, abs=0.11)  # the first frame, as it starts to turn
    assert pitches[-1] == pytest.approx(math.radians(30.0))
    assert np.all(np.diff(pitches) >= 0.0)
