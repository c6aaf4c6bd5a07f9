"""Suite files: loading, the grid and random expansion, case ids, and one-line errors through ``merrow validate``."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from merrow.check.criteria import DEFAULT_THRESHOLDS
from merrow.check.suite import load_suite
from merrow.cli import app
from merrow.config import ConfigError, load_config, load_scenario
from merrow.launch_configs import LAUNCH_CONFIGS_DIR

REGRESSION = LAUNCH_CONFIGS_DIR / "suites" / "regression.yaml"
runner = CliRunner()


def write_suite(folder: Path, cases: list[dict], **top: object) -> Path:
    path = folder / "suite.yaml"
    path.write_text(yaml.safe_dump({"kind": "suite", "name": "t", **top, "cases": cases}))
    return path


def monopile_case(**keys: object) -> dict:
    return {"name": "c", "scenario": "scenarios/monopile.yaml", "goals": [[10.0, 0.0, 20.0, 180.0]], **keys}


def validate_errors(path: Path) -> list[str]:
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    return [line for line in result.output.splitlines() if line.startswith("error:")]


def test_regression_suite_loads_with_unique_ids_and_both_expectations() -> None:
    suite = load_suite(REGRESSION)
    assert suite.name == "regression" and suite.path == REGRESSION
    ids = [case.case_id for case in suite.cases]
    assert len(ids) == len(set(ids))
    assert all(re.fullmatch(r"[A-Za-z0-9_.-]+", i) for i in ids)
    scenarios = {Path(case.scenario).stem for case in suite.cases}
    assert {"harbour_wall", "monopile", "hull", "gravity_base"} <= scenarios
    reasons = {case.expect_reason for case in suite.cases if case.expect == "fail"}
    assert {"planning:goal_in_collision", "planning:goal_in_unknown"} <= reasons
    assert any(case.expect == "pass" for case in suite.cases)
    assert load_config(REGRESSION).kind == "suite"


def test_grid_expands_every_combination_with_names_showing_the_values(tmp_path: Path) -> None:
    case = {
        "name": "grid",
        "scenario": "scenarios/monopile.yaml",
        "matrix": {
            "goal": [[10.0, 0.0, 20.0, 180.0], [0.0, 10.0, 20.0, -90.0]],
            "current": [
                {"type": "constant", "velocity": [0.0, 0.0, 0.0]},
                {"type": "constant", "velocity": [0.3, 0.0, 0.0]},
                {"type": "constant", "velocity": [0.0, 0.3, 0.0]},
            ],
            "controller": ["pd", "mpc"],
        },
        "seeds": [1, 2],
    }
    suite = load_suite(write_suite(tmp_path, [case]))
    assert len(suite.cases) == 2 * 3 * 2 * 2
    assert len({c.case_id for c in suite.cases}) == len(suite.cases)
    first = suite.cases[0]
    assert first.name == "grid[goal=[10,0,20,180],current=[0,0,0],controller=pd,seed=1]"
    assert first.fly == {"kind": "goals", "poses": [[10.0, 0.0, 20.0, math.pi]]}
    assert first.controller == "pd" and first.seed == 1
    assert suite.cases[1].seed == 2  # seeds innermost
    goals = {tuple(c.fly["poses"][0]) for c in suite.cases}
    assert goals == {(10.0, 0.0, 20.0, math.pi), (0.0, 10.0, 20.0, -math.pi / 2)}
    currents = {o for c in suite.cases for o in c.overrides if o.startswith("current=")}
    assert len(currents) == 3
    # every override set of a run loads
    for spec in suite.cases[:3]:
        assert load_scenario(spec.scenario, spec.overrides).current is not None
    again = load_suite(write_suite(tmp_path, [case]))
    assert again.cases == suite.cases


def test_sample_draws_the_same_poses_inside_the_box_for_the_same_seed(tmp_path: Path) -> None:
    box = {"min": [-11.0, -11.0, 16.0], "max": [-6.0, 11.0, 26.0], "yaw_deg": [-45.0, 45.0]}
    case = {"name": "random", "scenario": "scenarios/monopile.yaml", "sample": {"count": 7, "seed": 3, "goal": box}}
    first = load_suite(write_suite(tmp_path, [case])).cases
    second = load_suite(write_suite(tmp_path, [case])).cases
    assert first == second and len(first) == 7
    poses = [c.fly["poses"][0] for c in first]
    assert len({tuple(p) for p in poses}) == 7
    for x, y, z, yaw in poses:
        assert -11 <= x <= -6 and -11 <= y <= 11 and 16 <= z <= 26 and abs(yaw) <= math.radians(45)
    assert [c.name for c in first][:2] == ["random[sample=0]", "random[sample=1]"]
    case["sample"]["seed"] = 4
    other = load_suite(write_suite(tmp_path, [case])).cases
    assert [c.fly for c in other] != [c.fly for c in first]


def test_defaults_case_keys_and_overrides_build_the_spec(tmp_path: Path) -> None:
    case = monopile_case(
        start=[-10.0, 2.0, 21.0, 30.0],
        vehicle="perturbed",
        criteria={"tracking_rms": 0.1, "min_clearance": None},
        set=["vehicle.mpc.horizon=25"],
        expect={"fail": "tracking_rms"},
    )
    path = write_suite(
        tmp_path, [case], defaults={"controller": "pd", "estimator": "truth", "criteria": {"collisions": 1}}
    )
    (spec,) = load_suite(path, ["defaults.settle_time=3.5"]).cases
    assert spec.controller == "pd" and spec.estimator == "truth" and spec.settle_time == 3.5
    assert spec.start == pytest.approx((-10.0, 2.0, 21.0, math.radians(30.0)))
    assert spec.overrides[-2:] == ("truth.mismatch=perturbed", "vehicle.mpc.horizon=25")
    assert spec.criteria["tracking_rms"] == 0.1 and spec.criteria["collisions"] == 1.0
    assert "min_clearance" not in spec.criteria  # switched off
    assert not any(name.startswith("ekf_") for name in spec.criteria)  # no EKF to judge
    assert spec.criteria["time_to_reach"] == DEFAULT_THRESHOLDS["time_to_reach"]
    assert (spec.expect, spec.expect_reason) == ("fail", "tracking_rms")
    scenario = load_scenario(spec.scenario, spec.overrides)
    assert scenario.initial_pose.position == (-10.0, 2.0, 21.0)
    assert scenario.truth.mismatch == "perturbed" and scenario.vehicle.mpc.horizon == 25


def test_trajectory_case_starts_on_the_first_row(tmp_path: Path) -> None:
    (tmp_path / "line.csv").write_text("t,x,y,z,yaw_deg\n0,-10,0,20,10\n5,-10,1,20,10\n")
    path = write_suite(tmp_path, [{"name": "line", "scenario": "scenarios/monopile.yaml", "trajectory": "line.csv"}])
    (spec,) = load_suite(path).cases
    assert spec.fly == {"kind": "trajectory", "path": str(tmp_path / "line.csv")}
    assert spec.start == pytest.approx((-10.0, 0.0, 20.0, math.radians(10.0)))


@pytest.mark.parametrize(
    ("case", "expected"),
    [
        (monopile_case(colour="red"), "cases[0].colour: unknown key"),
        (monopile_case(scenario="nowhere.yaml"), "cases[0].scenario: "),
        (monopile_case(waypoints=[[0.0, 0.0, 20.0, 0.0]]), "cases[0]: goals: expected exactly one of"),
        (monopile_case(controller="lqr"), "cases[0].controller"),
        (monopile_case(vehicle="heavy"), "vehicle: expected one of ['nominal', 'perturbed']"),
        (monopile_case(criteria={"speed": 1.0}), "cases[0].criteria"),
        (monopile_case(expect={"fail": "wobbly"}), "fail: expected a criterion"),
        (monopile_case(set=["vehicle.mass_typo=3"]), "unknown key 'mass_typo'"),
        (monopile_case(goals=[[1.0, 2.0, 3.0]]), "cases[0].goals[0]"),
        (monopile_case(trajectory="missing.csv", goals=None), "cases[0].trajectory: "),
    ],
    ids=[
        "unknown_key",
        "missing_scenario",
        "two_kinds",
        "bad_controller",
        "bad_vehicle",
        "bad_criterion",
        "bad_reason",
        "bad_set",
        "short_pose",
        "missing_trajectory",
    ],
)
def test_validate_reports_one_line_naming_file_and_key(tmp_path: Path, case: dict, expected: str) -> None:
    case = {k: v for k, v in case.items() if v is not None}
    path = write_suite(tmp_path, [case])
    lines = validate_errors(path)
    assert len(lines) == 1, lines
    assert str(path) in lines[0] and expected in lines[0], lines[0]
    with pytest.raises(ConfigError):
        load_suite(path)


def test_duplicate_case_ids_are_refused(tmp_path: Path) -> None:
    cases = [monopile_case(name="a b"), monopile_case(name="a_b")]
    lines = validate_errors(write_suite(tmp_path, cases))
    assert len(lines) == 1 and "cases[1]: expected unique case ids, 'a_b'" in lines[0]


def test_bad_trajectory_file_names_the_line(tmp_path: Path) -> None:
    (tmp_path / "bad.csv").write_text("t,x,y,z,yaw\n0,1,2,3,0\n1,1,2,oops,0\n")
    path = write_suite(tmp_path, [{"name": "t", "scenario": "scenarios/monopile.yaml", "trajectory": "bad.csv"}])
    (line,) = validate_errors(path)
    assert "cases[0].trajectory" in line and "line 3: expected numbers" in line


def test_suite_kind_is_recognised_without_kind_key(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump({"name": "t", "cases": [monopile_case()]}))
    assert load_config(path).kind == "suite"


def test_matrix_of_scenarios_maps_starts_and_vehicles(tmp_path: Path) -> None:
    case = {
        "name": "m",
        "goals": [[0.0, 0.0, 30.0, 0.0]],
        "matrix": {
            "scenario": ["scenarios/monopile.yaml", "scenarios/gravity_base.yaml"],
            "start": [[-10.0, 0.0, 20.0, 0.0], [-9.0, 1.0, 28.0, 45.0]],
            "vehicle": ["nominal", "perturbed"],
            "map": ["surface", {"file": "saved.bt"}],
        },
    }
    (tmp_path / "saved.bt").write_bytes(b"")
    suite = load_suite(write_suite(tmp_path, [case]))
    assert len(suite.cases) == 16
    first, last = suite.cases[0], suite.cases[-1]
    assert first.name == "m[scenario=monopile,start=[-10,0,20,0],vehicle=nominal,map=surface]"
    assert last.name == "m[scenario=gravity_base,start=[-9,1,28,45],vehicle=perturbed,map=saved.bt]"
    assert first.scenario == str(LAUNCH_CONFIGS_DIR / "scenarios" / "monopile.yaml")
    assert last.map == {"kind": "file", "path": str(tmp_path / "saved.bt")}
    assert "initial_pose.rpy_deg=[0.0, 0.0, 45.0]" in last.overrides and "truth.mismatch=perturbed" in last.overrides
    assert last.start == pytest.approx((-9.0, 1.0, 28.0, math.radians(45.0)))
