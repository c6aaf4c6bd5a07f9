"""The mission's behaviour tree: its shape, the ``merrow tree`` rendering and the live status report."""

import numpy as np
from typer.testing import CliRunner

from merrow.cli import app
from merrow.config import load_vehicle
from merrow.control.vehicle_model import VehicleModel
from merrow.frames import Pose
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.planner.behaviour import status_lines, status_text
from merrow.planner.engine import AutonomyEngine
from merrow.planner.operators import NoOperator
from merrow.planner.settings import AutonomySettings, MappingSettings, MotionSettings
from merrow.types import Bounds, CameraIntrinsics, VehicleState

STEPS = [
    "mission",
    "failsafe guard",
    "failsafe in force",
    "pause the mission",
    "end",
    "finish requested or nothing worth seeing left",
    "terminate",
    "explore",
    "update map and collision world",
    "generate viewpoint sets",
    "rank and publish suggestions",
    "wait for operator or timeout",
    "plan",
    "replan on failure",
    "execute and monitor",
]


def test_tree_is_printed_with_every_step_in_order() -> None:
    result = CliRunner().invoke(app, ["tree"])
    assert result.exit_code == 0, result.output
    lines = [line.strip() for line in result.output.splitlines() if line.strip()]
    assert [line.split(" ", 1)[1] for line in lines] == STEPS


def test_the_live_tree_reports_every_node_with_its_status_and_feedback() -> None:
    engine = AutonomyEngine(
        AutonomySettings(local_samples=10, global_samples=0),
        MappingSettings(),
        MotionSettings(),
        operator=NoOperator(),
        model=VehicleModel(load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml")),
        intrinsics=CameraIntrinsics.from_fov(16, 12, np.radians(80.0)),
        camera_mount=Pose([0.2, 0.0, 0.0]),
        bounds=Bounds(min=(-5.0, -5.0, 2.0), max=(5.0, 5.0, 8.0)),
        start=VehicleState(eta=np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0])),
    )
    before = status_lines(engine.tree)
    assert [name for _, name, _, _ in before] == STEPS and {s for _, _, s, _ in before} == {"INVALID"}
    engine.tick(0.0, VehicleState(eta=np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0])))
    lines = {name: (depth, status, feedback) for depth, name, status, feedback in status_lines(engine.tree)}
    assert lines["mission"][:2] == (0, "RUNNING") and lines["explore"][:2] == (1, "RUNNING")
    assert lines["finish requested or nothing worth seeing left"] == (
        2,
        "FAILURE",
        "mission goes on: 0 of 4 uninformative cycles",
    )
    assert lines["terminate"][1] == "INVALID"  # the end branch stopped at its condition
    # The explore node names the steps that failed: nothing is mapped, no viewpoint sees anything new.
    assert lines["explore"][2].startswith("rank and publish suggestions: cycle 1: no suggestion sees")
    assert all(lines[name][2] for name in STEPS[8:]), lines
    text = status_text(status_lines(engine.tree)).splitlines()
    assert text[0] == "mission [RUNNING]" and text[6] == "    terminate [INVALID]"
    assert text[1:4] == [
        "  failsafe guard [FAILURE]",
        "    failsafe in force [FAILURE]: no failsafe in force",
        "    pause the mission [INVALID]",
    ]
    finish = "finish requested or nothing worth seeing left [FAILURE]: mission goes on: 0 of 4 uninformative cycles"
    assert text[5] == f"    {finish}"
