"""The tuning file: its schema, the checks against the vehicle and suites it names, and the values a trial sets."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from tuning_files import write_tuning
from typer.testing import CliRunner

from merrow.check.flights import load_case_scenario
from merrow.cli import app
from merrow.config import ConfigError, load_config
from merrow.config.tuning import ConstraintConfig
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.tune.setup import load_tuning, number_text

WEIGHTS = {
    "name": "position_weight_xy",
    "keys": ["mpc.position_weight.0", "mpc.position_weight.1"],
    "low": 50.0,
    "high": 5000.0,
    "scale": "log",
}


def _error_lines(result) -> list[str]:  # type: ignore[no-untyped-def]
    return [line for line in result.output.splitlines() if line.startswith("error:")]


@pytest.mark.parametrize(
    ("parameter", "expected"),
    [
        ({"key": "mpc.position_wieght.2", "low": 1.0, "high": 10.0}, "has no key mpc.position_wieght.2"),
        ({"key": "mpc.position_weight.7", "low": 1.0, "high": 10.0}, "has no key mpc.position_weight.7"),
        ({"key": "mpc.horizon", "low": 5, "high": 500, "integer": True}, "high=500 is outside what the vehicle"),
        ({"key": "mpc.thrust_weight", "low": -1.0, "high": 1.0}, "low=-1.0 is outside what the vehicle"),
        ({"key": "mpc.solver", "low": 1.0, "high": 2.0}, "mpc.solver is not a number"),
    ],
)
def test_a_bad_parameter_is_one_error_line_and_exit_2(tmp_path: Path, parameter: dict, expected: str) -> None:
    path = write_tuning(tmp_path, parameters=[WEIGHTS, parameter])
    for command in (["validate", str(path)], ["tune", str(path), "--out", str(tmp_path / "out")]):
        result = CliRunner().invoke(app, command)
        assert result.exit_code == 2, result.output
        errors = _error_lines(result)
        assert len(errors) == 1, result.output
        assert "parameters[1]" in errors[0] and expected in errors[0]
    assert not (tmp_path / "out" / "study.db").exists()


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        ({"parameters": [{**WEIGHTS, "low": 0.0}]}, "expected low > 0 with scale: log"),
        ({"parameters": [{**WEIGHTS, "low": 9000.0}]}, "expected low < high"),
        ({"parameters": [WEIGHTS, {**WEIGHTS, "name": "again"}]}, "is searched by parameters[0] already"),
        ({"objectives": [{"metric": "tracking_speed"}]}, "objectives[0].metric"),
        ({"constraints": [{"metric": "collisions"}]}, "expected max or min"),
        ({"search": {"trials": 0}}, "search: trials"),
        ({"training": "missing.yaml"}, "training"),
    ],
)
def test_a_bad_tuning_file_names_the_key(tmp_path: Path, changes: dict, expected: str) -> None:
    path = write_tuning(tmp_path, **changes)
    with pytest.raises(ConfigError) as error:
        load_config(path)
    assert any(expected in line and str(path) in line for line in error.value.problems), error.value.problems


def test_every_case_must_fly_the_tuned_vehicle(tmp_path: Path) -> None:
    path = write_tuning(tmp_path, vehicle="vehicles/falcon.yaml")
    with pytest.raises(ConfigError) as error:
        load_tuning(path)
    assert any("flies the vehicle 'BlueROV2 Heavy', the tuning is of" in line for line in error.value.problems)


def test_the_trial_values_are_applied_last_to_every_case(tmp_path: Path) -> None:
    tuning = load_tuning(write_tuning(tmp_path))
    assert tuning.defaults == {"position_weight_xy": 200.0, "mpc.thrust_weight": 1.0e-4}
    assert tuning.defaults_in_range()
    cases = tuning.cases(tuning.training, {"position_weight_xy": 900.0, "mpc.thrust_weight": 2.0e-5})
    assert [spec.overrides[-3:] for spec in cases] == [
        (
            "vehicle.mpc.position_weight.0=900.0",
            "vehicle.mpc.position_weight.1=900.0",
            "vehicle.mpc.thrust_weight=2.0e-05",
        )
    ] * 2
    assert tuning.cases(tuning.training, None) == tuning.training.cases
    # The digest changes with what trials are scored on, not with the budget.
    more = load_tuning(
        write_tuning(tmp_path / "more", search={"trials": 50, "seed": 5, "batch": 2, "startup_trials": 2})
    )
    other = load_tuning(
        write_tuning(tmp_path / "other", search={"trials": 3, "seed": 6, "batch": 2, "startup_trials": 2})
    )
    assert more.digest() == tuning.digest() != other.digest()


@pytest.mark.parametrize("value", [1e-5, 2.5e20, 3.0, 7, 1234.5e-12])
def test_numbers_are_written_as_yaml_reads_numbers(value: float) -> None:
    assert yaml.safe_load(number_text(value)) == value


@pytest.mark.parametrize("name", ["bluerov2_mpc.yaml", "bluerov2_pd.yaml"])
def test_the_shipped_tuning_files_validate(name: str) -> None:
    tuning = load_tuning(LAUNCH_CONFIGS_DIR / "tuning" / name)
    assert tuning.training.cases and tuning.heldout.cases
    assert tuning.defaults_in_range()  # the vehicle file's values are the study's first trial
    training = {spec.digest() for spec in tuning.training.cases}
    assert not training & {spec.digest() for spec in tuning.heldout.cases}


def test_estimator_noise_and_trajectory_limits_are_tunable_by_their_keys(tmp_path: Path) -> None:
    parameters = [
        {"key": "estimator.visual_odometry.noise_std.0", "low": 1.0e-3, "high": 1.0e-2, "scale": "log"},
        {"name": "speed", "keys": ["limits.velocity.0", "limits.velocity.1"], "low": 0.2, "high": 0.8},
        {"key": "pd.kp.2", "low": 5.0, "high": 60.0},
    ]
    tuning = load_tuning(write_tuning(tmp_path, parameters=parameters))
    assert tuning.defaults == {"estimator.visual_odometry.noise_std.0": 0.004, "speed": 0.6, "pd.kp.2": 20.0}
    (spec, _) = tuning.cases(
        tuning.training, {"estimator.visual_odometry.noise_std.0": 0.002, "speed": 0.3, "pd.kp.2": 9.0}
    )
    vehicle = load_case_scenario(spec).vehicle
    assert vehicle.estimator.visual_odometry.noise_std[0] == 0.002
    assert vehicle.limits.velocity[:2] == (0.3, 0.3) and vehicle.pd.kp[2] == 9.0


def test_a_limit_is_judged_on_the_worst_case_unless_an_aggregate_is_given() -> None:
    assert ConstraintConfig(metric="min_clearance", min=0.5).label == "min min_clearance >= 0.5"
    assert ConstraintConfig(metric="collisions", max=0).label == "max collisions <= 0"
    assert ConstraintConfig(metric="tracking_rms", aggregate="mean", max=0.1).label == "mean tracking_rms <= 0.1"
