"""The MCAP log of a run: channels, schemas, JSON encoding, wall-clock stamps, reproducibility, recovery."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from merrow.config import ScenarioConfig, load_scenario
from merrow.estimation.state import N_STATE
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.recover import recover_mcap
from merrow.sim.log_channels import SCHEMAS
from merrow.sim.recording import CLOCK_METADATA, RUN_METADATA, RecorderSettings, record_run
from merrow.sim.references import default_orbit
from merrow.sim.simulator import Simulator, SimulatorSettings
from merrow.wiring import make_controller, make_estimator

EPOCH = 1_800_000_000.25  # 2027-01-15, a quarter of a second past
EPOCH_NS = 1_800_000_000_250_000_000
DURATION = 2.0
FOXGLOVE = {
    "/vehicle/pose": "foxglove.PoseInFrame",
    "/vehicle/pose_estimate": "foxglove.PoseInFrame",
    "/vehicle/pose_reference": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransforms",
    "/scene": "foxglove.SceneUpdate",
    "/events": "foxglove.Log",
}


@pytest.fixture(scope="module")
def monopile() -> ScenarioConfig:
    return load_scenario(LAUNCH_CONFIGS_DIR / "scenarios" / "monopile.yaml")


def _run(scenario: ScenarioConfig, out: Path, epoch: float = EPOCH) -> Simulator:
    sim = Simulator(scenario, settings=SimulatorSettings(depth_camera=False, controller_rate=scenario.vehicle.pd.rate))
    sim.controller = make_controller("pd", scenario, sim.model)
    sim.estimator = make_estimator("ekf", scenario, sim.model)
    outcome = record_run(
        sim,
        DURATION,
        out,
        default_orbit(scenario),
        names={"controller": "pd", "estimator": "ekf"},
        settings=RecorderSettings(chunk_size=32 * 1024),  # several chunks: a cut leaves some whole
        epoch=epoch,
    )
    assert not outcome.interrupted, outcome.error
    return sim


@pytest.fixture(scope="module")
def recorded(monopile: ScenarioConfig, tmp_path_factory: pytest.TempPathFactory) -> tuple[Simulator, Path]:
    out = tmp_path_factory.mktemp("recorded")
    return _run(monopile, out), out / "log.mcap"


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    with path.open("rb") as stream:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(stream).iter_messages(log_time_order=False)]


def _check_schema(schema: dict[str, Any], data: dict[str, Any]) -> None:
    assert set(schema["required"]) <= set(data), (schema["title"], set(schema["required"]) - set(data))
    for key, rule in schema["properties"].items():
        if rule.get("type") == "array" and "minItems" in rule:
            assert len(data[key]) == rule["minItems"], (schema["title"], key)


def test_channels_have_foxglove_or_json_schemas_and_decode(recorded: tuple[Simulator, Path]) -> None:
    sim, path = recorded
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        channels = {c.topic: (c, summary.schemas[c.schema_id]) for c in summary.channels.values()}
        decoded: dict[str, list[dict[str, Any]]] = {}
        for _, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                decoded.setdefault(channel.topic, []).append(json.loads(message.data))
    for topic, name in FOXGLOVE.items():
        channel, schema = channels[topic]
        assert schema.name == name and schema.encoding == "protobuf" and channel.message_encoding == "protobuf"
    expected_json = {
        "/sensors/imu",
        "/sensors/pressure",
        "/sensors/ahrs",
        "/sensors/visual_odometry",
        "/sensors/dvl",
        "/control/reference",
        "/control/wrench",
        "/control/thrust",
        "/control/saturation",
        "/control/status",
        "/estimation/state",
        "/estimation/covariance",
        "/estimation/current",
        "/sim/truth",
    }
    assert expected_json <= set(decoded)
    for topic in expected_json:
        channel, schema = channels[topic]
        assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
        assert json.loads(schema.data) == SCHEMAS[topic]
        for data in decoded[topic]:
            _check_schema(SCHEMAS[topic], data)
    names = channels["/control/thrust"][0].metadata["thrusters"].split(",")
    assert names == [th.name for th in sim.scenario.vehicle.thrusters]
    # every raw sensor message the estimator got, every controller update
    assert len(decoded["/sensors/imu"]) == sim.log.imu.size == 200
    assert len(decoded["/sensors/pressure"]) == sim.log.pressure.size
    ticks = round(DURATION * sim.settings.controller_rate)
    for topic in ("/control/wrench", "/control/thrust", "/control/reference", "/control/saturation"):
        assert len(decoded[topic]) == ticks, topic
    assert len(decoded["/estimation/state"]) == 20 and len(decoded["/estimation/covariance"]) == 2
    assert len(decoded["/estimation/covariance"][0]["covariance"]) == N_STATE * N_STATE
    assert decoded["/control/status"][0]["mode"] == "pd"
    seqs = sorted(d["seq"] for t in expected_json if t.startswith("/sensors") for d in decoded[t])
    seqs = sorted(seqs + [d["seq"] for d in decoded["/control/wrench"]])
    assert seqs == list(range(len(seqs)))  # one input order over all the estimator's inputs


def test_raw_sensors_are_recorded_exactly(recorded: tuple[Simulator, Path]) -> None:
    sim, path = recorded
    imu = [json.loads(data) for topic, _, data in _messages(path) if topic == "/sensors/imu"]
    imu.sort(key=lambda d: d["seq"])
    assert np.array_equal([d["t"] for d in imu], sim.log.imu["t"])
    assert np.array_equal([d["angular_velocity"] for d in imu], sim.log.imu["angular_velocity"])
    assert np.array_equal([d["specific_force"] for d in imu], sim.log.imu["specific_force"])
    thrust = [json.loads(data) for topic, _, data in _messages(path) if topic == "/control/thrust"]
    states_t = sim.log.states["t"]
    for d in thrust:
        assert np.array_equal(d["thrust"], sim.log.states["thrust"][np.searchsorted(states_t, d["t"])])


def test_log_times_are_the_epoch_plus_simulated_time(recorded: tuple[Simulator, Path]) -> None:
    _, path = recorded
    with path.open("rb") as stream:
        reader = make_reader(stream)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert int(metadata[CLOCK_METADATA]["epoch_ns"]) == EPOCH_NS
    assert metadata[CLOCK_METADATA]["epoch_utc"].startswith("2027-01-15T08:00:00.25")
    run = metadata[RUN_METADATA]
    assert run["controller"] == "pd" and run["estimator"] == "ekf" and json.loads(run["estimator_t0"]) == 0.0
    messages = _messages(path)
    times = Counter()
    for topic, log_time, data in messages:
        assert EPOCH_NS <= log_time <= EPOCH_NS + int(DURATION * 1e9)
        if topic not in FOXGLOVE and topic != "/camera/points":
            t = json.loads(data)["t"]
            assert log_time == EPOCH_NS + round(t * 1e9)  # the simulated time comes back exactly
        times[topic] += 1
    first_pose = min(log_time for topic, log_time, _ in messages if topic == "/vehicle/pose")
    assert first_pose == EPOCH_NS and times["/vehicle/pose"] == 40  # 20 Hz from t = 0


@pytest.mark.slow
def test_a_fixed_epoch_makes_the_log_reproducible(
    recorded: tuple[Simulator, Path], monopile: ScenarioConfig, tmp_path: Path
) -> None:
    _, path = recorded
    _run(monopile, tmp_path / "again")
    _run(monopile, tmp_path / "later", epoch=EPOCH + 3600.0)

    def content(p: Path, shift: int = 0) -> list[tuple[str, int, bytes]]:
        return sorted((topic, t - shift, data) for topic, t, data in _messages(p))

    assert content(tmp_path / "again" / "log.mcap") == content(path)
    later = content(tmp_path / "later" / "log.mcap", shift=3600 * 10**9)
    # the same messages an hour later, apart from the Foxglove stamps inside the protobuf ones
    assert [m for m in later if m[0] not in FOXGLOVE] == [m for m in content(path) if m[0] not in FOXGLOVE]
    assert [m[:2] for m in later] == [m[:2] for m in content(path)]


def test_recover_repairs_a_cut_log_with_the_new_channels(recorded: tuple[Simulator, Path], tmp_path: Path) -> None:
    _, path = recorded
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    result = recover_mcap(cut, tmp_path / "fixed.mcap")
    assert not result.valid and result.messages > 0
    with (tmp_path / "fixed.mcap").open("rb") as stream:
        reader = make_reader(stream)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        topics = Counter()
        for _, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                assert "t" in json.loads(message.data)
            topics[channel.topic] += 1
    assert int(metadata[CLOCK_METADATA]["epoch_ns"]) == EPOCH_NS and RUN_METADATA in metadata
    assert topics["/sensors/imu"] > 0 and topics["/control/wrench"] > 0 and topics["/estimation/state"] > 0
    assert sum(topics.values()) == result.messages < len(_messages(path))


def test_viewer_quaternion_matches_scipy() -> None:
    from scipy.spatial.transform import Rotation

    from merrow.sim.mcap_recorder import _quaternion

    rotations = Rotation.random(500, random_state=np.random.default_rng(3))
    for rotation in rotations:
        q, expected = _quaternion(rotation.as_matrix()), rotation.as_quat()
        assert min(np.abs(q - expected).max(), np.abs(q + expected).max()) < 1e-12  # q and -q: the same rotation
