"""The ``merrow`` command line: ``validate`` exit codes and messages, ``sim`` outputs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from typer.testing import CliRunner

from merrow.cli import app
from merrow.launch_configs import LAUNCH_CONFIGS_DIR

runner = CliRunner()
VEHICLE = LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml"
SCENARIO = LAUNCH_CONFIGS_DIR / "scenarios" / "monopile.yaml"
OUTPUTS = ("log.mcap", "states.npz", "summary.json", "trajectory.png")


def write_yaml(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


def scenario_data() -> dict:
    data = yaml.safe_load(SCENARIO.read_text())
    data["vehicle"] = str(VEHICLE)
    return data


def error_lines(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.startswith("error:")]


def test_validate_shipped_configs_exit_zero() -> None:
    files = sorted(str(p) for p in LAUNCH_CONFIGS_DIR.glob("*/*.yaml"))
    result = runner.invoke(app, ["validate", *files])
    assert result.exit_code == 0, result.output
    assert result.output.count("ok ") == len(files)


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (lambda d: d.update(colour="red"), "colour: unknown key"),
        (lambda d: d.pop("water"), "water: required key is missing"),
        (lambda d: d["structures"][0].update(type="lighthouse"), "structures[0]"),
        (
            lambda d: d["structures"].append({"type": "mesh", "file": "missing.stl", "pose": {"position": [0, 0, 10]}}),
            "structures[1].file: expected a readable STL/OBJ/PLY mesh",
        ),
    ],
    ids=["wrong_key", "missing_field", "unknown_structure_type", "unreadable_mesh"],
)
def test_validate_bad_scenario_one_line_errors(tmp_path: Path, change, expected: str) -> None:
    data = scenario_data()
    change(data)
    path = write_yaml(tmp_path / "bad.yaml", data)
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    lines = error_lines(result.output)
    assert len(lines) == 1, result.output
    assert str(path) in lines[0] and expected in lines[0]
    assert "Traceback" not in result.output


def test_validate_negative_mass_and_reports_every_file(tmp_path: Path) -> None:
    vehicle = yaml.safe_load(VEHICLE.read_text())
    vehicle["mass"] = -1
    bad_vehicle = write_yaml(tmp_path / "vehicle.yaml", vehicle)
    bad_scenario = scenario_data()
    bad_scenario["colour"] = "red"
    other = write_yaml(tmp_path / "scenario.yaml", bad_scenario)
    result = runner.invoke(app, ["validate", str(bad_vehicle), str(other), str(SCENARIO)])
    assert result.exit_code == 2
    lines = error_lines(result.output)
    assert len(lines) == 2, result.output
    assert str(bad_vehicle) in lines[0] and f"{bad_vehicle}: mass: expected numbers > 0, got -1" in lines[0]
    assert "colour: unknown key" in lines[1]
    assert "ok" in result.output  # the valid file is still reported


def test_sim_rejects_bad_input_with_exit_2(tmp_path: Path) -> None:
    result = runner.invoke(
        app, ["sim", str(SCENARIO), "--duration", "-1", "--controller", "lqr", "--out", str(tmp_path / "o")]
    )
    assert result.exit_code == 2
    lines = error_lines(result.output)
    assert len(lines) == 2
    assert "--duration" in lines[0]
    assert "--controller: expected one of [" in lines[1] and "'pd'" in lines[1] and "got 'lqr'" in lines[1]
    data = scenario_data()
    data["mass"] = 3
    bad = write_yaml(tmp_path / "bad.yaml", data)
    result = runner.invoke(app, ["sim", str(bad), "--duration", "1", "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "mass: unknown key" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_sim_flies_a_trajectory_file_from_its_first_pose(tmp_path: Path) -> None:
    csv = tmp_path / "line.csv"
    csv.write_text("t,x,y,z,yaw_deg\n0,-12,2,18,0\n10,-11,2,18,0\n")
    out = tmp_path / "run"
    result = runner.invoke(
        app, ["sim", str(SCENARIO), "--trajectory", str(csv), "--duration", "14", "--out", str(out), "--seed", "1"]
    )
    assert result.exit_code == 0, result.output
    eta = np.load(out / "states.npz")["eta"]
    assert np.allclose(eta[0, :3], [-12.0, 2.0, 18.0])  # not the scenario's start [-10, 0, 20]
    assert np.linalg.norm(eta[-1, :3] - [-11.0, 2.0, 18.0]) < 0.2
    csv.write_text("t,x,y\n0,1,2\n")
    result = runner.invoke(app, ["sim", str(SCENARIO), "--trajectory", str(csv), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and f"--trajectory: {csv}" in result.output and "Traceback" not in result.output


def read_mcap(path: Path) -> tuple[dict[str, str], Counter, list[int]]:
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        schemas = {channel.topic: summary.schemas[channel.schema_id].name for channel in summary.channels.values()}
        counts: Counter = Counter()
        times = []
        for _, channel, message in reader.iter_messages():
            counts[channel.topic] += 1
            times.append(message.log_time)
    return schemas, counts, times


@pytest.mark.slow
def test_sim_writes_all_outputs_and_the_mcap_reads_back(tmp_path: Path) -> None:
    out = tmp_path / "run"
    epoch = 1_800_000_000
    args = ["sim", str(SCENARIO), "--duration", "3", "--out", str(out), "--seed", "4", "--log-epoch", str(epoch)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    for name in OUTPUTS:
        assert (out / name).stat().st_size > 0, name
    schemas, counts, times = read_mcap(out / "log.mcap")
    assert schemas == {
        "/vehicle/pose": "foxglove.PoseInFrame",
        "/vehicle/pose_estimate": "foxglove.PoseInFrame",
        "/vehicle/pose_reference": "foxglove.PoseInFrame",
        "/tf": "foxglove.FrameTransforms",
        "/camera/points": "foxglove.PointCloud",
        "/scene": "foxglove.SceneUpdate",
        "/events": "foxglove.Log",
        "/sensors/imu": "merrow.ImuSample",
        "/sensors/pressure": "merrow.PressureDepthSample",
        "/sensors/ahrs": "merrow.AttitudeSample",
        "/sensors/visual_odometry": "merrow.VisualOdometrySample",
        "/sensors/dvl": "merrow.DvlSample",
        "/control/reference": "merrow.ReferenceSample",
        "/control/wrench": "merrow.Wrench",
        "/control/thrust": "merrow.ThrusterForces",
        "/control/saturation": "merrow.Saturation",
        "/control/status": "merrow.ControlStatus",
        "/estimation/current": "merrow.CurrentEstimate",
        "/sim/truth": "merrow.TrueState",
    }  # the truth estimator: no filter state channels
    assert counts["/vehicle/pose"] == 60 and counts["/tf"] == 60  # 20 Hz for 3 s
    assert counts["/camera/points"] == 15  # 5 Hz depth camera
    assert counts["/scene"] == 1 and counts["/events"] == 2
    assert counts["/sensors/imu"] == 300 and counts["/control/wrench"] == 60  # every sample, every PD update
    assert epoch * 10**9 == min(times) and max(times) == (epoch + 3) * 10**9  # the end event at t = 3 s
    states = np.load(out / "states.npz")
    assert states["t"].shape == (300,) and states["eta"].shape == (300, 6) and states["thrust"].shape == (300, 8)
    assert states["imu_t"].shape == (300,) and list(states["thruster_names"])[0] == "h_front_right"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is False and summary["duration"] == pytest.approx(3.0)
    assert summary["scenario"] == "monopile" and summary["controller"] == "pd" and summary["seed"] == 4
    assert summary["distance"] > 0.3  # started orbiting at about 0.3 m/s
    assert summary["collisions"] == 0 and summary["realtime_factor"] > 0
    assert (out / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_interrupted_run_leaves_readable_outputs(tmp_path: Path) -> None:
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    process = subprocess.Popen(
        [sys.executable, "-m", "merrow", "sim", str(SCENARIO), "--duration", "3000", "--out", str(out)],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 60.0
        while not (out / "log.mcap").exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(1.5)  # let it simulate a little
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130, stderr.decode()
    assert b"Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and "KeyboardInterrupt" in summary["error"]
    assert 0.0 < summary["duration"] < 3000.0
    schemas, counts, _ = read_mcap(out / "log.mcap")
    assert counts["/vehicle/pose"] > 0 and counts["/events"] == 2  # start and interruption
    states = np.load(out / "states.npz")
    assert states["t"].size == summary["steps"] > 0
    assert states["t"][-1] == pytest.approx(summary["duration"] - 0.01)
    assert (out / "trajectory.png").stat().st_size > 0
