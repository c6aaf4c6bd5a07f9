"""Every run is reproducible from its ``config.resolved.yaml``.

Bad config on the command line is one line and exit 2.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from merrow import __version__
from merrow.cli import app
from merrow.launch_configs import LAUNCH_CONFIGS_DIR

runner = CliRunner()
SMALL_PILE = LAUNCH_CONFIGS_DIR / "scenarios" / "small_pile.yaml"
VEHICLE = LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml"
WALL_CLOCK = ("wall_time_s", "realtime_factor", "suggestion_cycle_ms_median")


def _errors(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.startswith("error:")]


def _mission(tmp_path: Path) -> Path:
    data = {
        "kind": "mission",
        "name": "small",
        "scenario": str(SMALL_PILE),
        "control": {"controller": "pd", "estimator": "truth"},
    }
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _metrics(folder: Path) -> dict:
    metrics = json.loads((folder / "metrics.json").read_text())
    return {k: v for k, v in metrics.items() if k not in WALL_CLOCK}


@pytest.mark.slow
def test_a_run_repeats_from_its_resolved_config(tmp_path: Path) -> None:
    first = tmp_path / "first"
    result = runner.invoke(
        app,
        ["mission", str(_mission(tmp_path)), "--time-limit", "25", "--set", "autonomy.timeout=3", "--out", str(first)],
    )
    assert result.exit_code == 0, result.output
    resolved = first / "config.resolved.yaml"
    assert f"merrow {__version__}" in resolved.read_text().splitlines()[0]
    assert yaml.safe_load(resolved.read_text())["autonomy"]["timeout"] == 3.0
    again = tmp_path / "again"
    result = runner.invoke(app, ["mission", str(resolved), "--out", str(again)])
    assert result.exit_code == 0, result.output
    assert _metrics(again) == _metrics(first)
    assert _metrics(first)["merrow_version"] == __version__
    assert (again / "config.resolved.yaml").read_text() == resolved.read_text()


def test_validate_rejects_an_unknown_controller(tmp_path: Path) -> None:
    mission = tmp_path / "m.yaml"
    mission.write_text(
        yaml.safe_dump({"kind": "mission", "name": "m", "scenario": str(SMALL_PILE), "control": {"controller": "lqr"}})
    )
    result = runner.invoke(app, ["validate", str(mission)])
    assert result.exit_code == 2
    (line,) = _errors(result.output)
    assert f"{mission}: control.controller:" in line and "'lqr'" in line


def test_validate_rejects_an_unknown_set_key() -> None:
    result = runner.invoke(app, ["validate", str(VEHICLE), "--set", "mpc.horizn=30"])
    assert result.exit_code == 2
    (line,) = _errors(result.output)
    assert "--set mpc.horizn=30: unknown key 'horizn' in mpc" in line


@pytest.mark.parametrize(
    "override", ["pd.kp=[10, -1, 10, 2]", "mpc.thrust_weight=-1e-4", "estimator.model_accel_std=-0.1"]
)
def test_validate_rejects_a_negative_gain(override: str) -> None:
    result = runner.invoke(app, ["validate", str(VEHICLE), "--set", override])
    assert result.exit_code == 2
    (line,) = _errors(result.output)
    key = override.split("=")[0].split(".")[-1]
    assert f"with --set {override}" in line and f"{key}: expected numbers" in line


def test_mission_with_a_bad_set_value_runs_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = runner.invoke(app, ["mission", str(_mission(tmp_path)), "--set", "autonomy.timeout=-5", "--out", str(out)])
    assert result.exit_code == 2 and len(_errors(result.output)) == 1
    assert not out.exists()
