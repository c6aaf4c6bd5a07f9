"""``merrow replay``: the EKF re-run on a log's recorded inputs reproduces the recorded estimate."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from typer.testing import CliRunner

from merrow import __version__
from merrow.cli import app
from merrow.config import ScenarioConfig, load_scenario
from merrow.config.overrides import write_resolved
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.replay import ReplayError, replay_log
from merrow.sim.recording import McapRecorder, RecorderSettings
from merrow.sim.references import default_orbit
from merrow.sim.simulator import Simulator, SimulatorSettings
from merrow.wiring import make_controller, make_estimator
from tests.fleet_cases import FLEET, small_pile_mission

runner = CliRunner()
SCENARIO = LAUNCH_CONFIGS_DIR / "scenarios" / "monopile.yaml"
VEHICLE = LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml"
EPOCH = "1800000000"


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 3 s orbit of the monopile with the PD controller and the EKF, in open water (no scene, no camera)."""
    out = tmp_path_factory.mktemp("run")
    scenario: ScenarioConfig = load_scenario(SCENARIO)
    settings = SimulatorSettings(depth_camera=False, scene=False, controller_rate=scenario.vehicle.pd.rate)
    sim = Simulator(scenario, settings=settings)
    sim.controller = make_controller("pd", scenario, sim.model)
    sim.estimator = make_estimator("ekf", scenario, sim.model)
    write_resolved(scenario, out, __version__)
    recorder = McapRecorder(out / "log.mcap", RecorderSettings(chunk_size=32 * 1024))  # several chunks
    recorder.attach(sim, {"controller": "pd", "estimator": "ekf"})
    try:
        sim.run(3.0, default_orbit(scenario), listener=recorder)
    finally:
        recorder.close()
    assert sim.estimator.status.accepted.get("visual_odometry", 0) > 0  # VO was fused: a real test of the replay
    return out


def _vehicle_with(tmp_path: Path, section: str, key: str, value: object) -> Path:
    data = yaml.safe_load(VEHICLE.read_text())
    data["estimator"][section][key] = value
    path = tmp_path / "changed_vehicle.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_replay_with_the_runs_vehicle_reproduces_the_recorded_estimate(run_folder: Path) -> None:
    result = replay_log(run_folder / "log.mcap", controller=True)
    assert result.vehicle_source == run_folder / "config.resolved.yaml"
    assert result.states_compared == 30 and result.inputs > 300  # 10 Hz states; every IMU sample and more
    assert result.max_position_diff_m < 1e-9 and result.max_yaw_diff_rad < 1e-9
    assert result.max_current_diff_mps < 1e-9
    assert result.controller == "pd" and result.controller_ticks == 60
    assert result.max_thrust_diff_n is not None and result.max_thrust_diff_n < 1e-9
    assert result.recorded_position_error_rms_m == pytest.approx(result.replayed_position_error_rms_m)


def test_a_changed_vehicle_file_changes_the_estimate(run_folder: Path, tmp_path: Path) -> None:
    noisy = _vehicle_with(tmp_path, "visual_odometry", "noise_std", [0.04, 0.04, 0.04, 0.003, 0.003, 0.003])
    result = replay_log(run_folder / "log.mcap", vehicle=noisy, controller=True, out=tmp_path / "replay")
    assert result.vehicle_source == noisy
    assert result.max_position_diff_m > 1e-3  # ten times less trust in VO moves the estimate by millimetres
    assert result.max_thrust_diff_n is not None and result.max_thrust_diff_n > 1e-3
    written = json.loads((tmp_path / "replay" / "replay.json").read_text())
    assert written["max_position_diff_m"] == result.max_position_diff_m
    assert (tmp_path / "replay" / "replay.png").read_bytes()[:4] == b"\x89PNG"


def test_replay_command_prints_a_json_summary(run_folder: Path) -> None:
    result = runner.invoke(app, ["replay", str(run_folder / "log.mcap")])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["max_position_diff_m"] < 1e-9 and summary["states_compared"] == 30
    assert summary["controller"] is None and summary["max_thrust_diff_n"] is None


def test_a_cut_off_log_replays_up_to_its_last_whole_chunk(run_folder: Path, tmp_path: Path) -> None:
    data = (run_folder / "log.mcap").read_bytes()
    cut = tmp_path / "log.mcap"
    cut.write_bytes(data[: int(len(data) * 0.7)])  # a killed run: no summary, a half-written chunk
    (tmp_path / "config.resolved.yaml").write_bytes((run_folder / "config.resolved.yaml").read_bytes())
    result = replay_log(cut)
    assert result.log_cut is not None and 0 < result.states_compared < 30
    assert result.max_position_diff_m < 1e-9
    assert replay_log(run_folder / "log.mcap").log_cut is None


def _no_sensor_log(path: Path) -> Path:
    from mcap.writer import Writer

    with open(path, "wb") as fh:
        writer = Writer(fh)
        writer.start()
        schema = writer.register_schema("merrow.Note", "jsonschema", b'{"type": "object"}')
        channel = writer.register_channel("/events", "json", schema)
        writer.add_message(channel, 0, b'{"t": 0.0}', 0)
        writer.finish()
    return path


def test_replay_exits_2_on_bad_input(run_folder: Path, tmp_path: Path) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("not a log\n")
    bad_vehicle = _vehicle_with(tmp_path, "pressure", "noise_std", [-1.0])
    cases = [
        ([str(text)], f"{text}: not an MCAP file"),
        ([str(tmp_path / "missing.mcap")], "missing.mcap: cannot read"),
        ([str(_no_sensor_log(tmp_path / "empty.mcap"))], "empty.mcap: no raw sensor channels"),
        ([str(run_folder / "log.mcap"), "--vehicle", str(bad_vehicle)], f"{bad_vehicle}: expected a vehicle file"),
        ([str(run_folder / "log.mcap"), "--vehicle", str(text)], f"{text}: expected a vehicle file"),
    ]
    for args, message in cases:
        result = runner.invoke(app, ["replay", *args])
        assert result.exit_code == 2, (args, result.output)
        assert message in " ".join(result.output.split()) and "Traceback" not in result.output, result.output
    truth_run = tmp_path / "truth.mcap"  # the controller saw the true state: no filter to compare with
    scenario = load_scenario(SCENARIO)
    sim = Simulator(scenario, settings=SimulatorSettings(depth_camera=False, scene=False))
    sim.controller = make_controller("pd", scenario, sim.model)
    recorder = McapRecorder(truth_run)
    recorder.attach(sim)
    sim.run(0.5, listener=recorder)
    recorder.close()
    result = runner.invoke(app, ["replay", str(truth_run), "--vehicle", str(VEHICLE)])
    assert result.exit_code == 2 and "no recorded estimator state (/estimation/state)" in result.output
    log_only = tmp_path / "alone" / "log.mcap"
    log_only.parent.mkdir()
    log_only.write_bytes((run_folder / "log.mcap").read_bytes())
    with pytest.raises(ReplayError, match="no config.resolved.yaml beside the log"):
        replay_log(log_only)
    assert replay_log(log_only, vehicle=VEHICLE).max_position_diff_m < 1e-9  # the run's vehicle, given by hand


@pytest.mark.slow
def test_replay_of_a_sim_run_with_the_depth_camera_and_the_mpc(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    args = ["sim", str(SCENARIO), "--duration", "3", "--estimator", "ekf", "--controller", "mpc"]
    result = runner.invoke(app, [*args, "--out", str(out), "--log-epoch", EPOCH])
    assert result.exit_code == 0, result.output
    replayed = replay_log(out / "log.mcap")
    assert replayed.states_compared == 30 and replayed.max_position_diff_m < 1e-9


@pytest.mark.slow
def test_every_vehicle_of_a_fleet_writes_a_log_that_replays(tmp_path: Path) -> None:
    path = small_pile_mission(tmp_path, control={"controller": "pd", "estimator": "ekf"}, time_limit=3.0, fleet=FLEET)
    out = tmp_path / "out"
    result = runner.invoke(app, ["mission", str(path), "--out", str(out), "--log-epoch", EPOCH])
    assert result.exit_code == 0, result.output
    for name in ("west", "east"):
        with (out / name / "log.mcap").open("rb") as stream:
            reader = make_reader(stream)
            metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata["merrow.clock"]["epoch_ns"] == EPOCH + "000000000"
        assert metadata["merrow.run"]["fleet_vehicle"] == name
        replayed = replay_log(out / name / "log.mcap")
        assert replayed.vehicle_source == out / "config.resolved.yaml"
        assert replayed.states_compared == 30 and replayed.max_position_diff_m < 1e-9


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_the_vehicle_runtime_logs_its_control_at_the_epoch_and_replay_says_it_has_no_sensors(tmp_path: Path) -> None:
    from merrow.config import load_runtime
    from merrow.vehicle_run import run_vehicle

    data = {
        "kind": "runtime",
        "name": "free",
        "mission": str(LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_inspection.yaml"),
        "duration": 3.0,
        "vehicle": {"pacing": "free"},
        "loops": {"processes": False, "control_rate": 10.0},
    }
    (tmp_path / "free.yaml").write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    metrics = run_vehicle(load_runtime(tmp_path / "free.yaml"), out, log_epoch=float(EPOCH))
    with (out / "log.mcap").open("rb") as stream:
        reader = make_reader(stream)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        wrenches = [
            json.loads(m.data) for _, c, m in reader.iter_messages(topics=["/control/wrench", "/control/reference"])
        ]
    assert metadata["merrow.clock"]["epoch_ns"] == EPOCH + "000000000"
    assert metadata["merrow.run"]["run_kind"] == "vehicle"
    assert len(wrenches) == 2 * metrics["commands_sent"] > 0
    with pytest.raises(ReplayError, match="no raw sensor channels"):
        replay_log(out / "log.mcap")


@pytest.mark.slow
def test_a_console_mission_writes_its_log_through_the_same_recorder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("MERROW_CONSOLE_TOKEN", raising=False)
    out = tmp_path / "out"
    args = ["mission", "--console", "--port", "0", "--time-limit", "2", "--speed", "100", "--log-epoch", EPOCH]
    result = runner.invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    with (out / "log.mcap").open("rb") as stream:
        reader = make_reader(stream)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        topics = {c.topic for c in reader.get_summary().channels.values()}
    assert metadata["merrow.run"]["run_kind"] == "mission" and metadata["merrow.run"]["fleet_vehicle"] == "rov"
    assert {"/sensors/imu", "/control/wrench", "/estimation/state", "/events"} <= topics
    replayed = replay_log(out / "log.mcap")
    assert replayed.states_compared == 20 and replayed.max_position_diff_m < 1e-9


@pytest.mark.slow
def test_a_recorded_mission_replays_exactly_and_the_replay_command_writes_its_report(tmp_path: Path) -> None:
    out = tmp_path / "mission"
    result = runner.invoke(app, ["mission", "--time-limit", "2", "--out", str(out), "--log-epoch", EPOCH])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["replay", str(out / "log.mcap"), "--controller", "--out", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "r" / "replay.json").read_text())
    assert summary == json.loads(result.stdout)
    assert summary["controller"] == "mpc" and summary["controller_ticks"] == 20  # the MPC at 10 Hz
    assert summary["max_position_diff_m"] < 1e-9 and summary["max_thrust_diff_n"] < 1e-6


def test_a_negative_log_epoch_is_refused_before_anything_runs(tmp_path: Path) -> None:
    for command in (["sim", str(SCENARIO)], ["mission"]):
        result = runner.invoke(app, [*command, "--log-epoch", "-1", "--out", str(tmp_path / "out")])
        assert result.exit_code == 2, result.output
        assert "--log-epoch: expected a Unix time >= 0 s, got -1.0" in result.output
    assert not (tmp_path / "out").exists()
