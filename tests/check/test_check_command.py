"""``merrow check``: exit codes (0 all as expected, 1 not, 2 bad input), reports written, progress, resume."""

from __future__ import annotations

import json
import socket
from dataclasses import replace
from pathlib import Path

import pytest
import typer
from test_execute import cases, fly
from typer.testing import CliRunner

from merrow.check.command import EXIT_ALL_EXPECTED, EXIT_UNEXPECTED, check_cases, worker_problem
from merrow.check.reports import REPORT_FILES
from merrow.cli import app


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
    pytest.importorskip("merrow.check.suite")
    result = CliRunner().invoke(app, ["check", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert "missing.yaml" in result.output
