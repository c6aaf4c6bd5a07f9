"""The runtime against the simulated vehicle: failsafe drills, the in-process mission, real time, a killed run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from merrow.config import load_mission, load_runtime
from merrow.control.vehicle_model import VehicleModel
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.mission import MissionRunner
from merrow.vehicle.drills import DRILLS, run_drill
from merrow.vehicle_run import run_vehicle
from merrow.wiring import make_controller

RUNTIME = LAUNCH_CONFIGS_DIR / "runtimes" / "sim_gravity_base.yaml"
MISSION = LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_inspection.yaml"


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("drill", DRILLS, ids=lambda d: d.name)
def test_each_failsafe_fires_on_its_fault_and_leaves_the_vehicle_safe(drill) -> None:  # type: ignore[no-untyped-def]
    scenario = load_mission(MISSION).scenario
    model = VehicleModel(scenario.vehicle, scenario.water.density)
    outcome = run_drill(
        drill, scenario, lambda name: make_controller(name, scenario, model), estimator=scenario.vehicle.estimator
    )
    assert outcome.problem is None, outcome.problem


def free_runtime(tmp_path: Path, duration: float, control_rate: float, **extra: object) -> Path:
    data = {
        "kind": "runtime",
        "name": "free",
        "mission": str(MISSION),
        "duration": duration,
        "vehicle": {"pacing": "free"},
        "loops": {"processes": False, "control_rate": control_rate},
        **extra,
    }
    path = tmp_path / "free.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.slow
@pytest.mark.timeout(1800)  # two 60 s missions: minutes on a busy machine
def test_the_runtime_on_the_simulator_covers_what_the_in_process_mission_covers(tmp_path: Path) -> None:
    # Same seed, sensors and engine, and the MPC at its own 10 Hz in both. They differ in
    # what the runtime adds: the controller sees the sensors up to the previous
    # integration step (10 ms older), follows a sampled reference window, the EKF takes
    # the control input at the newest sensor stamp, and the autonomy ticks on its own
    # clock (its first goal comes at 20.0 s, the in-process one's at 20.5 s). So the two
    # part at the first decision and their maps and plans differ after it. Measured at
    # 60 s over seeds 0-5 (runtime minus in-process): -0.048, -0.044, -0.028, -0.012,
    # +0.094, +0.037: both signs, mean -0.0003, so no bias of the runtime, a spread of
    # +-0.1 between two flights. The runtime must match within that and have explored.
    duration = 60.0
    runner = MissionRunner(load_mission(MISSION, [f"time_limit={duration}"]))
    in_process = runner.run()
    metrics = run_vehicle(load_runtime(free_runtime(tmp_path, duration, 10.0)), tmp_path / "out")
    assert metrics["coverage_final"] == pytest.approx(in_process["coverage_final"], abs=0.1)
    start_view = in_process["coverage_history"][0][1]
    assert metrics["coverage_final"] > start_view + 0.02  # measured 0.112-0.202 against 0.079
    events = [json.loads(line) for line in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    assert sum(e["what"] == "goal" for e in events) >= 2
    assert metrics["collisions"] == 0
    assert metrics["deadline_overruns"] == 0  # on the simulator's clock a tick takes no time
    assert metrics["commands_sent"] == metrics["control"]["ticks"]
    for name in ("metrics.json", "events.jsonl", "control.npz", "states.npz", "map.bt", "log.mcap"):
        assert (tmp_path / "out" / name).is_file(), name


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_the_mission_tree_pauses_for_a_failsafe_and_goes_on_after_it_recovers(tmp_path: Path) -> None:
    # the mission goes autonomous at 20 s (nobody chose); the operator's link is silent
    # from 20 to 30 s: the hold triggers after the 5 s timeout and recovers 2 s after the
    # link is back
    config = free_runtime(
        tmp_path,
        40.0,
        10.0,
        failsafes={"operator_timeout": 5.0},
        faults=[{"kind": "operator_link_loss", "at": 20.0, "duration": 10.0}],
    )
    metrics = run_vehicle(load_runtime(config), tmp_path / "out")
    events = [json.loads(line) for line in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    trigger = next(e["t"] for e in events if e["what"] == "trigger operator_lost")
    recover = next(e["t"] for e in events if e["what"] == "recover operator_lost")
    assert trigger == pytest.approx(25.0, abs=0.2) and recover == pytest.approx(32.0, abs=0.2)
    guard = [e for e in events if e["source"] == "autonomy" and e["what"] == "failsafe"]
    paused = next(e for e in guard if e["detail"].startswith("mission paused: hold for operator_lost"))
    resumed = next(e for e in guard if e["detail"] == "mission resumed: the failsafe recovered")
    autonomy_period = 1.0 / load_runtime(config).loops.autonomy_rate
    assert trigger <= paused["t"] <= trigger + autonomy_period + 1e-6
    assert recover <= resumed["t"] <= recover + autonomy_period + 1e-6
    # a goal chosen is flown ("goal") or refused by the planner ("refused")
    chosen = [e["t"] for e in events if e["source"] == "autonomy" and e["what"] in ("goal", "refused")]
    assert any(t < trigger for t in chosen), "the mission chose no goal before the fault"
    assert not any(paused["t"] <= t < resumed["t"] for t in chosen), "a goal was chosen while paused"
    assert any(t >= resumed["t"] for t in chosen), "the mission did not go on after the recovery"
    assert metrics["collisions"] == 0 and metrics["failsafe_action"] == "none"


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_real_time_run_keeps_its_control_rate_with_the_autonomy_in_its_own_process(tmp_path: Path) -> None:
    config = load_runtime(RUNTIME, ["duration=20.0"])
    metrics = run_vehicle(config, tmp_path)
    assert metrics["control_rate_hz"] == pytest.approx(20.0, rel=0.02)
    assert metrics["commands_sent"] >= 0.95 * 20 * 20
    assert metrics["reference_windows_received"] > 0
    assert metrics["failsafe_action"] == "none", metrics["failsafes_active"]
    record = np.load(tmp_path / "control.npz")
    assert record["sent"].all()


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_killed_runtime_leaves_the_vehicle_holding_and_a_readable_log(tmp_path: Path) -> None:
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    command = [sys.executable, "-m", "merrow", "vehicle", str(RUNTIME), "--out", str(out), "--duration", "120"]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            events = out / "events.jsonl"
            if events.exists() and "start" in events.read_text():
                break
            time.sleep(0.5)
        time.sleep(5.0)
        process.send_signal(signal.SIGTERM)
        output, _ = process.communicate(timeout=180)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 143, output.decode(errors="replace")[-2000:]
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert events[0]["what"] == "start"
    assert any(e["what"] == "stopped" and "TerminationRequested" in e["detail"] for e in events)
    assert any(e["what"] == "shutdown" and "holding" in e["detail"] for e in events)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["interrupted"] and metrics["control"]["ticks"] > 50
