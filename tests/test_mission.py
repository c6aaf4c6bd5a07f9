"""Whole missions on a small structure: the full loop from sensing to motion."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from merrow.config import load_mission
from merrow.mission import MissionRunner, write_outputs
from merrow.planner.arbitration import Mode
from tests.fleet_cases import small_pile_mission


@pytest.mark.slow
def test_autonomous_mission_inspects_a_small_pile_and_ends_on_low_information(tmp_path: Path) -> None:
    # It ends at about 600 s; the limit leaves room for the small differences between
    # machines (floating point) that change a mission's path.
    runner = MissionRunner(load_mission(small_pile_mission(tmp_path, time_limit=900.0)))
    metrics = runner.run()
    assert metrics["finished"] and metrics["finish_reason"].startswith("no suggestion sees")
    assert metrics["duration_s"] < 900.0
    assert metrics["collisions"] == 0
    assert metrics["coverage_final"] > 0.7
    assert metrics["min_clearance_m"] > runner.config.motion.collision.margin
    assert metrics["goals"] >= 3 and metrics["mode_switches"] == 1  # autonomy after the first timeout
    written = write_outputs(runner, tmp_path / "out")
    for name in ("metrics.json", "map.bt", "states.npz", "coverage.png", "trajectory.png", "map.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0
    assert written["coverage_final"] == metrics["coverage_final"]


@pytest.mark.slow
def test_scripted_operator_selects_injects_and_finishes(tmp_path: Path) -> None:
    timeline = tmp_path / "timeline.yaml"
    timeline.write_text(
        yaml.safe_dump(
            [
                {"t": 4.0, "action": "select", "rank": 1},
                {"t": 15.0, "action": "inject", "goal": [0.0, 0.9, 8.0, 0.0]},  # inside the pile
                {"t": 20.0, "action": "inject", "goal": [-4.5, -3.5, 8.0, 0.6]},
                {"t": 45.0, "action": "finish"},
            ]
        )
    )
    runner = MissionRunner(
        load_mission(
            small_pile_mission(tmp_path, time_limit=120.0, operator={"type": "scripted", "timeline": "timeline.yaml"})
        )
    )
    metrics = runner.run()
    origins = [(round(t, 1), origin) for t, _, origin in runner.engine.state.goals]
    assert origins[0][1] == "operator_select" and 4.0 <= origins[0][0] <= 5.0
    assert (20.0, "operator_inject") in [(round(t), o) for t, o in origins]
    # The goal lies in water no sensor has cleared yet: the vehicle flies to the edge of the
    # cleared water on the way to it, facing it.
    injected = next(goal for t, goal, origin in runner.engine.state.goals if origin == "operator_inject")
    edge = [e for e in runner.engine.state.events if e.what == "edge"]
    assert len(edge) == 1 and edge[0].t == pytest.approx(20.0, abs=0.5) and "unseen water" in edge[0].detail
    towards = np.array([-4.5, -3.5, 8.0]) - injected[:3]
    assert np.linalg.norm(towards) > 0.1
    assert abs(math.remainder(injected[3] - math.atan2(towards[1], towards[0]), 2 * math.pi)) < 0.05
    refused = [e for e in runner.engine.state.events if e.what == "refused"]
    assert (
        len(refused) == 1 and refused[0].t == pytest.approx(15.0, abs=0.5) and "goal_in_collision" in refused[0].detail
    )
    assert metrics["finish_reason"] == "operator finished the mission" and metrics["duration_s"] == pytest.approx(
        45.5, abs=0.5
    )
    assert runner.engine.arbiter.mode is Mode.FINISHED and metrics["mode_switches"] == 0
    assert [a["detail"] for a in metrics["operator_actions"]] == [
        "script: select",
        "script: inject",
        "script: inject",
        "script: finish",
    ]
