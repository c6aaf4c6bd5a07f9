"""``merrow check``: exit codes (0 all as expected, 1 not, 2 bad input), reports written, progress, resume."""

from __future__ import annotations

import json
import socket
from dataclasses import replace
from pathlib import Path

import pytest
import typer
import yaml
from test_execute import cases, fly
from typer.testing import CliRunner

from merrow.check.command import EXIT_ALL_EXPECTED, EXIT_UNEXPECTED, check_cases, worker_problem
from merrow.check.reports import REPORT_FILES
from merrow.cli import app
from merrow.launch_configs import LAUNCH_CONFIGS_DIR


@pytest.mark.slow
def test_every_case_as_expected_exits_0_and_writes_every_report(tmp_path: Path) -> None:
    code = check_cases("circles", cases(3), tmp_path, workers=1, run=fly)
    assert code == EXIT_ALL_EXPECTED
    assert all((tmp_path / name).is_file() for name in REPORT_FILES)
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["totals"] == {"cases": 3, "passed": 2, "failed": 1, "as_expected": 3, "unexpected": 0, "reused": 0}
    # The rerun reuses every result; the reports say so.
    assert check_cases("circles", cases(3), tmp_path, workers=1, run=fly) == EXIT_ALL_EXPECTED
    assert json.loads((tmp_path / "report.json").read_text())["totals"]["reused"] == 3


def test_a_case_not_as_expected_exits_1(tmp_path: Path) -> None:
    specs = cases(3)
    specs[0] = replace(specs[0], criteria={"tracking_max_error": 0.001})  # must pass, cannot
    assert check_cases("circles", specs, tmp_path, workers=1, run=fly) == EXIT_UNEXPECTED
    assert json.loads((tmp_path / "report.json").read_text())["totals"]["unexpected"] == 1
    assert 'failures="1"' in (tmp_path / "junit.xml").read_text()


def test_an_unusable_cluster_or_worker_count_exits_2(tmp_path: Path) -> None:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(typer.Exit) as stopped:
        check_cases("circles", cases(1), tmp_path, workers=1, cluster=f"tcp://127.0.0.1:{port}", connect_timeout=1.0)
    assert stopped.value.exit_code == 2
    assert not (tmp_path / "report.json").exists()
    with pytest.raises(typer.Exit) as stopped:
        check_cases("circles", cases(1), tmp_path, workers=0, run=fly)
    assert stopped.value.exit_code == 2
    assert worker_problem(0) == "--workers: expected a whole number of processes >= 1, got 0"


def test_the_command_refuses_a_bad_worker_count(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["check", str(tmp_path / "suite.yaml"), "--out", str(tmp_path), "--workers", "0"])
    assert result.exit_code == 2
    assert "--workers: expected a whole number of processes >= 1, got 0" in result.output


def test_the_command_refuses_a_missing_suite_file(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["check", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert "missing.yaml" in result.output


@pytest.mark.slow
def test_the_command_on_a_suite_file_exits_0_then_1_when_a_case_is_not_as_expected(tmp_path: Path) -> None:
    scenarios = LAUNCH_CONFIGS_DIR / "scenarios"
    suite = {
        "kind": "suite",
        "name": "quick",
        "cases": [
            {
                "name": "goal_inside_monopile",
                "scenario": str(scenarios / "monopile.yaml"),
                "goals": [[0.0, 0.0, 20.0, 0.0]],
                "expect": {"fail": "planning:goal_in_collision"},
            },
            {
                "name": "waypoint_into_wall",
                "scenario": str(scenarios / "harbour_wall.yaml"),
                "start": [3.0, 0.0, 4.0, 180.0],
                "waypoints": [[0.3, 0.0, 4.0, 180.0]],
                "expect": {"fail": "trajectory:in_collision"},
            },
        ],
    }
    path = tmp_path / "quick.yaml"
    path.write_text(yaml.safe_dump(suite))
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["check", str(path), "--out", str(out), "--workers", "1"])
    assert result.exit_code == 0, result.output
    report = json.loads((out / "report.json").read_text())
    assert report["suite"] == "quick" and report["totals"]["as_expected"] == 2
    assert [case["reason"] for case in report["cases"]] == ["planning:goal_in_collision", "trajectory:in_collision"]
    suite["cases"][0]["expect"] = "pass"
    path.write_text(yaml.safe_dump(suite))
    result = CliRunner().invoke(app, ["check", str(path), "--out", str(out), "--workers", "1"])
    assert result.exit_code == 1, result.output
    report = json.loads((out / "report.json").read_text())
    assert report["totals"]["unexpected"] == 1 and report["totals"]["reused"] == 1  # the unchanged case
    assert "goal_inside_monopile" in result.output
    bad = CliRunner().invoke(app, ["check", str(path), "--out", str(out), "--set", "cases.0.nope=1"])
    assert bad.exit_code == 2
