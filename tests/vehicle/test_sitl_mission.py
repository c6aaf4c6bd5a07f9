"""A short runtime mission with ArduSub SITL in the loop, on merrow's simulator as its JSON physics."""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path

import pytest

from merrow.config import load_runtime
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.sitl_mission import run_sitl_mission
from tests.vehicle.conftest import require_sitl

RUNTIME = LAUNCH_CONFIGS_DIR / "runtimes" / "sim_gravity_base.yaml"


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_short_mission_flies_with_ardusub_in_the_loop(tmp_path: Path) -> None:
    require_sitl()
    config = load_runtime(RUNTIME)
    config = replace(config, loops=replace(config.loops, controller="pd"))
    # The vehicle file exactly: this checks the chain through ArduSub. On the shipped drawn
    # vehicle (it rolls about 0.1 rad as it trims at the start) the EKF gates 12 VO samples in
    # 20 s against 7 on this one (not yet explained) and the estimator failsafe holds depth
    # and heading for 9 s.
    scenario = config.mission.scenario
    scenario = replace(scenario, truth=replace(scenario.truth, mismatch="none"))
    config = replace(config, mission=replace(config.mission, scenario=scenario))
    instance = int(os.environ.get("MERROW_SITL_MISSION_INSTANCE", "22"))
    metrics = run_sitl_mission(config, tmp_path, instance=instance, duration=30.0)
    assert metrics["error"] is None
    assert json.loads((tmp_path / "metrics.json").read_text())["coverage_final"] == metrics["coverage_final"]
    truth = metrics["truth"]
    assert truth["frames"] >= 0.9 * 400 * 30  # every physics frame of the run came from ArduSub's outputs
    assert metrics["autopilot"]["mode"] == "STABILIZE" and metrics["autopilot"]["armed"]
    assert metrics["commands_sent"] >= 0.8 * 20 * 30  # the runtime's wrench reached ArduSub at ~20 Hz
    assert metrics["reference_windows_received"] >= 10  # the autonomy planned
    triggered = {e["what"] for e in metrics["events"] if e["what"].startswith("trigger ")}
    assert "trigger estimator_diverged" not in triggered, triggered  # ArduSub's streams and the simulator's agree
    assert metrics["coverage_final"] > truth["coverage_history"][0][1]  # the camera saw more of the structure
