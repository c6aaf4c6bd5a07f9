"""Launch configs: the shipped files validate, bad input is reported precisely."""

import math
import typing
from pathlib import Path

import numpy as np
import pytest
import yaml

from merrow.config import (
    ConfigError,
    default_mission_path,
    default_scenario_path,
    load_config,
    load_scenario,
    resolve_path,
)
from merrow.launch_configs import LAUNCH_CONFIGS_DIR

SHIPPED = sorted(LAUNCH_CONFIGS_DIR.glob("*/*.yaml"))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_shipped_config_is_valid(path: Path) -> None:
    config = load_config(path)
    assert config.kind == path.parent.name.rstrip("s")


def test_default_scenario_is_the_gravity_base_in_45_m() -> None:
    scenario = load_scenario(default_scenario_path())
    assert scenario.structures[0].type == "gravity_base"
    assert scenario.water.depth == 45.0
    assert scenario.vehicle.name.startswith("BlueROV2")


def test_estimated_vehicle_says_so() -> None:
    falcon = load_config(LAUNCH_CONFIGS_DIR / "vehicles" / "falcon.yaml")
    assert falcon.estimated and "ESTIMATED" in falcon.source


def _write(tmp_path: Path, name: str, data: dict) -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _vehicle_data() -> dict:
    return yaml.safe_load((LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml").read_text())


def _scenario_data() -> dict:
    data = yaml.safe_load(default_scenario_path().read_text())
    data["vehicle"] = str(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml")
    return data


def _problems(path: Path) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_config(path)
    return info.value.problems


def test_unknown_key_names_file_and_key(tmp_path: Path) -> None:
    data = _vehicle_data() | {"masss": 3.0}
    path = _write(tmp_path, "v.yaml", data)
    assert _problems(path) == [f"{path}: masss: unknown key"]


def test_negative_mass_and_missing_field_reported_together(tmp_path: Path) -> None:
    data = _vehicle_data()
    data["mass"] = -1.0
    del data["inertia"]
    path = _write(tmp_path, "v.yaml", data)
    assert _problems(path) == [f"{path}: inertia: required key is missing"]
    # value checks run once every key is there
    data["inertia"] = [0.26, 0.23, 0.37]
    problems = _problems(_write(tmp_path, "v.yaml", data))
    assert len(problems) == 1 and "mass: expected numbers > 0, got -1" in problems[0]


def test_unknown_structure_type(tmp_path: Path) -> None:
    data = _scenario_data()
    data["structures"] = [{"type": "oil_rig", "position": [0, 0, 40]}]
    problems = _problems(_write(tmp_path, "s.yaml", data))
    assert len(problems) == 1 and "structures[0]" in problems[0] and "oil_rig" in problems[0]
    assert "gravity_base" in problems[0]  # the expected types are listed


def test_unreadable_mesh_file(tmp_path: Path) -> None:
    (tmp_path / "broken.stl").write_text("solid nothing here")
    data = _scenario_data()
    data["structures"] = [{"type": "mesh", "file": "broken.stl", "pose": {"position": [0, 0, 40]}}]
    problems = _problems(_write(tmp_path, "s.yaml", data))
    assert len(problems) == 1 and "structures[0].file" in problems[0] and "broken.stl" in problems[0]


def test_error_in_referenced_vehicle_names_the_vehicle_file(tmp_path: Path) -> None:
    vehicle = _vehicle_data()
    vehicle["added_mass"] = [1.0, 2.0]
    vehicle_path = _write(tmp_path, "vehicle.yaml", vehicle)
    data = _scenario_data()
    data["vehicle"] = "vehicle.yaml"
    scenario_path = _write(tmp_path, "s.yaml", data)
    problems = _problems(scenario_path)
    assert len(problems) == 1 and problems[0].startswith(f"{scenario_path}: vehicle: {vehicle_path}: added_mass")


def test_kind_recognised_without_kind_key(tmp_path: Path) -> None:
    data = _vehicle_data()
    del data["kind"]
    assert load_config(_write(tmp_path, "v.yaml", data)).kind == "vehicle"


def test_start_outside_bounds(tmp_path: Path) -> None:
    data = _scenario_data()
    data["initial_pose"]["position"] = [100.0, 0.0, 30.0]
    problems = _problems(_write(tmp_path, "s.yaml", data))
    assert len(problems) == 1 and "outside bounds" in problems[0]


def test_yaml_syntax_error_names_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("kind: vehicle\nmass: [1, 2\n")
    problems = _problems(path)
    assert len(problems) == 1 and problems[0].startswith(f"{path}: line")


def test_missing_file(tmp_path: Path) -> None:
    problems = _problems(tmp_path / "nope.yaml")
    assert problems[0].startswith(str(tmp_path / "nope.yaml")) and "cannot read" in problems[0]


def test_controller_and_estimator_settings_come_from_the_vehicle_file(tmp_path: Path) -> None:
    from merrow.control.vehicle_model import VehicleModel
    from merrow.wiring import controller_rate, make_controller, make_estimator

    tuning = {
        "mpc": {
            "horizon": 15,
            "dt": 0.05,
            "position_weight": [100, 100, 300, 20],
            "terminal_factor": 2.0,
            "qp_solver": "qrqp",
            "station_gains": [0.5, 1.5],
        },
        "pd": {"kp": [10, 10, 15, 2], "rate": 25.0},
        "estimator": {
            "visual_odometry": {"enabled": False},
            "gate_probability": 0.99,
            "model_accel_std": 0.3,
            "vo_timeout": 2.0,
            "initial": {"heading_bias": 0.05},
        },
    }
    _write(tmp_path, "vehicle.yaml", _vehicle_data() | tuning)
    scenario = load_scenario(_write(tmp_path, "s.yaml", _scenario_data() | {"vehicle": "vehicle.yaml"}))
    model = VehicleModel(scenario.vehicle, scenario.water.density)
    mpc = make_controller("mpc", scenario, model)
    assert mpc.settings is scenario.vehicle.mpc
    assert mpc.settings.horizon == 15 and mpc.settings.position_weight == (100, 100, 300, 20)
    assert (
        mpc.settings.terminal_factor == 2.0
        and mpc.settings.qp_solver == "qrqp"
        and mpc.settings.station_gains == (0.5, 1.5)
    )
    assert controller_rate("mpc", scenario) == pytest.approx(20.0)
    pd = make_controller("pd", scenario, model)
    assert pd.gains.kp == (10, 10, 15, 2) and pd.gains.kd == (24.0, 24.0, 30.0, 2.0)
    assert controller_rate("pd", scenario) == 25.0
    ekf = make_estimator("ekf", scenario, model)
    assert ekf is not None and ekf.settings is scenario.vehicle.estimator
    assert not ekf.settings.visual_odometry.enabled and ekf.settings.gate_probability == 0.99
    assert (
        ekf.settings.model_accel_std == 0.3
        and ekf.settings.vo_timeout == 2.0
        and ekf.settings.initial.heading_bias == 0.05
    )
    assert np.allclose(ekf.x[:3], scenario.initial_pose.position) and ekf.P[24, 24] == pytest.approx(0.05**2)


def test_bad_structure_field_names_structure_and_field(tmp_path: Path) -> None:
    data = _scenario_data()
    data["structures"] = [{"type": "monopile", "position": [0, 0, 40], "pile_radius": -2.0}]
    problems = _problems(_write(tmp_path, "s.yaml", data))
    assert problems == [f"{tmp_path / 's.yaml'}: structures[0]: pile_radius: expected numbers > 0, got -2.0"]


def test_bad_current_and_sensor_fields_are_located(tmp_path: Path) -> None:
    data = _scenario_data()
    data["current"] = {"type": "tidal", "max_speed": 0.3, "periodd": 10.0}
    data["sensors"] = {"imu": {"rate": "fast"}}
    problems = _problems(_write(tmp_path, "s.yaml", data))
    assert len(problems) == 2
    assert any(p.startswith(f"{tmp_path / 's.yaml'}: current.periodd: unknown key") for p in problems)
    assert any(p.startswith(f"{tmp_path / 's.yaml'}: sensors.imu.rate: ") and "'fast'" in p for p in problems)


def test_scenario_copies_are_checked_again(tmp_path: Path) -> None:
    from dataclasses import replace

    from merrow.types import PoseSettings

    scenario = load_scenario(default_scenario_path())
    moved = replace(scenario, initial_pose=PoseSettings(position=(-5.0, 0.0, 30.0)))
    assert moved.initial_pose.position == (-5.0, 0.0, 30.0) and moved.name == scenario.name
    with pytest.raises(ValueError, match="^initial_pose: position .* lies inside structure 'gravity_base'"):
        replace(scenario, initial_pose=PoseSettings(position=(0.0, 0.0, 30.0)))  # in the shaft
    with pytest.raises(ValueError, match="^initial_pose: position is at or below the seabed"):
        replace(scenario, water=replace(scenario.water, depth=scenario.initial_pose.position[2]))


def _mission_data(**sections: object) -> dict:
    return {"kind": "mission", "name": "m", "scenario": str(default_scenario_path())} | sections


def test_mission_sections_are_the_parts_settings_with_the_missions_defaults(tmp_path: Path) -> None:
    from merrow.mapping.collision import CollisionSettings
    from merrow.planner.path_types import PlannerSettings

    config = load_config(
        _write(
            tmp_path, "m.yaml", _mission_data(motion={"collision": {"margin": 0.4}, "planner": {"max_iterations": 100}})
        )
    )
    assert isinstance(config.motion.collision, CollisionSettings) and isinstance(config.motion.planner, PlannerSettings)
    assert config.motion.collision.margin == 0.4 and config.motion.collision.unknown_margin == 1.5
    assert config.motion.planner.max_iterations == 100 and config.motion.planner.face_travel_distance == 3.0
    assert config.autonomy.sensor.columns == 10 and config.mapping.frontier.min_cluster_size == 3


@pytest.mark.parametrize(
    ("sections", "expected"),
    [
        ({"motion": {"margin": 0.5}}, "motion.margin: unknown key"),
        ({"motion": {"collision": {"margin": -1.0}}}, "motion.collision: margin: expected numbers >= 0, got -1.0"),
        ({"mapping": {"insert_every": 0}}, "mapping: insert_every: expected numbers in [1, inf], got 0"),
        ({"mapping": {"frontier": {"rule": "edge"}}}, "mapping.frontier.rule: Input should be 'surface' or 'classic'"),
        ({"autonomy": {"strategy": "random"}}, "autonomy.strategy: Input should be"),
        (
            {"autonomy": {"utility": {"weights": {"frontier": -0.1}}}},
            "autonomy.utility.weights: frontier: expected numbers >= 0",
        ),
        ({"operator": {"type": "scripted"}}, "operator: timeline: a scripted operator needs a timeline file"),
    ],
)
def test_bad_mission_values_name_the_key(tmp_path: Path, sections: dict, expected: str) -> None:
    problems = _problems(_write(tmp_path, "m.yaml", _mission_data(**sections)))
    assert len(problems) == 1 and expected in problems[0], problems


def test_default_tuning_is_the_one_missions_ran_with() -> None:
    vehicle = load_config(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml")
    assert (vehicle.mpc.horizon, vehicle.mpc.dt, vehicle.mpc.solver, vehicle.mpc.deadline) == (20, 0.1, "rti", None)
    # the EKF's former copies of the simulated IMU's and AHRS's figures
    est = vehicle.estimator
    assert (est.gyro_noise_density, est.accel_noise_density, est.gyro_bias_random_walk, est.accel_bias_random_walk) == (
        1.7e-4,
        2.0e-3,
        2.0e-5,
        3.0e-4,
    )
    assert (est.initial.gyro_bias, est.initial.accel_bias, est.initial.heading_bias) == (1e-3, 2e-2, math.radians(1.0))


@pytest.mark.parametrize(
    ("tuning", "problem"),
    [
        ({"mpc": {"horizon": 1}}, "mpc: horizon: expected numbers in [2, 200], got 1"),
        ({"mpc": {"solver": "acados"}}, "mpc.solver: Input should be 'rti' or 'ipopt', got 'acados'"),
        ({"mpc": {"horizonn": 3}}, "mpc.horizonn: unknown key"),
        ({"pd": {"kd": [1, 2, 3, -4]}}, "pd: kd: expected numbers >= 0, got [1.0, 2.0, 3.0, -4.0]"),
        ({"estimator": {"visual_odometry": {"enable": False}}}, "estimator.visual_odometry.enable: unknown key"),
        ({"estimator": {"model_accel_std": -1}}, "estimator: model_accel_std: expected numbers > 0, got -1.0"),
        ({"estimator": {"initial": {"current": [0.1, 0.1]}}}, "estimator.initial.current: expected 3 values, got 2"),
    ],
)
def test_bad_tuning_in_the_vehicle_file_is_one_line_naming_the_key(tmp_path: Path, tuning: dict, problem: str) -> None:
    path = _write(tmp_path, "v.yaml", _vehicle_data() | tuning)
    assert _problems(path) == [f"{path}: {problem}"]


def test_controller_and_estimator_names_are_checked_on_load(tmp_path: Path) -> None:
    from merrow.config.mission import ControlConfig
    from merrow.wiring import CONTROLLERS, ESTIMATORS

    hints = typing.get_type_hints(ControlConfig)
    assert set(typing.get_args(hints["controller"])) == set(CONTROLLERS)
    assert set(typing.get_args(hints["estimator"])) == set(ESTIMATORS)
    data = yaml.safe_load(default_mission_path().read_text())
    data["scenario"] = str(resolve_path(data["scenario"], default_mission_path().parent))
    for key, value, problem in (("controller", "lqr", "'mpc' or 'pd'"), ("estimator", "magic", "'ekf' or 'truth'")):
        path = _write(tmp_path, "m.yaml", data | {"control": {key: value}})
        assert _problems(path) == [f"{path}: control.{key}: Input should be {problem}, got {value!r}"]
