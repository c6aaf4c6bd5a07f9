"""Every launch config of issue 18 that gave a traceback or was wrongly accepted is one clear rejection.

Each case writes a variant of a shipped file into ``tmp_path`` and requires a
:class:`ConfigError` (never another exception) with one line per problem, naming the
file and containing the expected words.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from merrow.config import ConfigError, load_config
from merrow.config.mutations import BAD_TIMELINES, GOOD_TIMELINE, base_document
from merrow.config.resources import MEMORY_BUDGET_ENV, memory_budget
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.sim.structure_geometry import structure_contains, structure_extent
from merrow.sim.structures import structure_mesh

VEHICLE = LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml"
SCENARIO = LAUNCH_CONFIGS_DIR / "scenarios" / "gravity_base.yaml"
MISSION = LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_inspection.yaml"
FLEET = LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_fleet.yaml"


def _doc(path: Path) -> dict[str, Any]:
    return base_document(path)


def _set(data: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    out = copy.deepcopy(data)
    node: Any = out
    parts = [int(p) if p.isdigit() else p for p in dotted.split(".")]
    for part in parts[:-1]:
        if isinstance(node, dict) and part not in node:
            node[part] = {}
        node = node[part]
    node[parts[-1]] = value
    return out


def _without(data: dict[str, Any], key: str) -> dict[str, Any]:
    return {k: v for k, v in data.items() if k != key}


Case = Callable[[Path], Path]


def _yaml_file(base: Path, change: Callable[[dict[str, Any]], Any]) -> Case:
    def write(folder: Path) -> Path:
        path = folder / "config.yaml"
        path.write_text(yaml.safe_dump(change(_doc(base)), sort_keys=False))
        return path

    return write


def _raw_file(content: Callable[[Path], bytes]) -> Case:
    def write(folder: Path) -> Path:
        path = folder / "config.yaml"
        path.write_bytes(content(path))
        return path

    return write


def _timeline_case(content: bytes) -> Case:
    def write(folder: Path) -> Path:
        (folder / "timeline.yaml").write_bytes(content)
        path = folder / "config.yaml"
        path.write_text(yaml.safe_dump(_doc(MISSION) | {"operator": {"type": "scripted", "timeline": "timeline.yaml"}}))
        return path

    return write


NAN = float("nan")
INF = float("inf")
VECTORS_3 = [
    (VEHICLE, "center_of_gravity"),
    (VEHICLE, "center_of_buoyancy"),
    (VEHICLE, "thrusters.0.position"),
    (VEHICLE, "thrusters.0.direction"),
    (SCENARIO, "initial_pose.position"),
    (SCENARIO, "initial_pose.rpy_deg"),
    (SCENARIO, "bounds.min"),
    (SCENARIO, "structures.0.position"),
    (SCENARIO, "sensors.depth_camera.mount.position"),
    (SCENARIO, "sensors.depth_camera.mount.rpy_deg"),
]
POSITIVE_NUMBERS = [
    (VEHICLE, "mass"),
    (VEHICLE, "displaced_volume"),
    (VEHICLE, "size"),
    (VEHICLE, "thrusters.0.max_forward"),
    (SCENARIO, "water.depth"),
    (SCENARIO, "structures.0.slab_radius"),
    (SCENARIO, "sensors.depth_camera.max_range"),
    (MISSION, "time_limit"),
    (MISSION, "mapping.resolution"),
    (MISSION, "autonomy.cycle_period"),
]

CASES: list[tuple[str, Case, str]] = [
    # tracebacks on main
    (
        "scenario without vehicle",
        _yaml_file(SCENARIO, lambda d: _without(d, "vehicle")),
        "vehicle: required key is missing",
    ),
    (
        "mission without scenario",
        _yaml_file(MISSION, lambda d: _without(d, "scenario") | {"kind": "mission"}),
        "scenario: required key is missing",
    ),
    (
        "non-UTF-8 file",
        _raw_file(lambda p: "kind: vehicle\nname: caf\u00e9\n".encode("latin-1")),
        "expected UTF-8 text",
    ),
    ("scenario refers to itself", _yaml_file(SCENARIO, lambda d: d), ""),  # replaced below
    (
        "nesting 2000 deep",
        _raw_file(lambda p: b"kind: vehicle\nname: deep\nx: " + b"[" * 2000 + b"]" * 2000 + b"\n"),
        "levels of nesting",
    ),
    ("kind is a list", _yaml_file(VEHICLE, lambda d: d | {"kind": ["vehicle"]}), "kind: expected one of"),
    ("structures is a number", _yaml_file(SCENARIO, lambda d: d | {"structures": 5}), "structures"),
    (
        "mesh file is a number",
        _yaml_file(
            SCENARIO, lambda d: d | {"structures": [{"type": "mesh", "file": 5, "pose": {"position": [0, 0, 40]}}]}
        ),
        "structures[0].file",
    ),
    (
        "mesh file is null",
        _yaml_file(
            SCENARIO, lambda d: d | {"structures": [{"type": "mesh", "file": None, "pose": {"position": [0, 0, 40]}}]}
        ),
        "structures[0].file",
    ),
    ("NUL byte in a path", _yaml_file(SCENARIO, lambda d: d | {"vehicle": "vehicles/blue\0rov2.yaml"}), "NUL byte"),
    (
        "~nosuchuser in a path",
        _yaml_file(SCENARIO, lambda d: d | {"vehicle": "~nosuchuser/vehicle.yaml"}),
        "~nosuchuser",
    ),
    # wrongly accepted on main
    *[
        (f"nan in {base.stem} {key}", _yaml_file(base, lambda d, key=key: _set(d, key + ".1", NAN)), "finite")
        for base, key in VECTORS_3
    ],
    (
        "nan in a constant current",
        _yaml_file(SCENARIO, lambda d: d | {"current": {"type": "constant", "velocity": [0.1, NAN, 0.0]}}),
        "finite",
    ),
    *[
        (
            f"infinity in {base.stem} {key}",
            _yaml_file(base, lambda d, key=key: _set(d, key, [INF, 1.0, 1.0] if key == "size" else INF)),
            "finite",
        )
        for base, key in POSITIVE_NUMBERS
    ],
    ("negative scenario seed", _yaml_file(SCENARIO, lambda d: d | {"seed": -1}), "seed"),
    ("negative mission seed", _yaml_file(MISSION, lambda d: d | {"seed": -3}), "seed"),
    (
        "negative gust seed",
        _yaml_file(
            SCENARIO, lambda d: d | {"current": {"type": "gusts", "mean": [0.1, 0.0, 0.0], "std": 0.05, "seed": -2}}
        ),
        "seed",
    ),
    (
        "start pose inside the structure",
        _yaml_file(SCENARIO, lambda d: _set(d, "initial_pose.position", [0.0, 0.0, 40.0])),
        "lies inside structure 'gravity_base'",
    ),
    (
        "structure outside the bounds",
        _yaml_file(SCENARIO, lambda d: _set(d, "structures.0.position", [500.0, 0.0, 45.0])),
        "entirely outside bounds",
    ),
    (
        "duplicate key",
        _raw_file(lambda p: VEHICLE.read_bytes().replace(b"mass: 13.5", b"mass: -5\nmass: 13.5")),
        "appears twice",
    ),
    *[
        (f"operator timeline: {label}", _timeline_case(content), "operator.timeline")
        for label, content in BAD_TIMELINES
    ],
    (
        "20000 x 20000 camera",
        _yaml_file(
            SCENARIO, lambda d: _set(_set(d, "sensors.depth_camera.width", 20000), "sensors.depth_camera.height", 20000)
        ),
        "sensors.depth_camera: 20000 x 20000 px",
    ),
    (
        "100000 x 100000 sensor rays",
        _yaml_file(MISSION, lambda d: _set(_set(d, "autonomy.sensor.columns", 100000), "autonomy.sensor.rows", 100000)),
        "autonomy.sensor: 100000 x 100000 rays",
    ),
    (
        "0.1 mm map resolution",
        _yaml_file(MISSION, lambda d: _set(d, "mapping.resolution", 0.0001)),
        "mapping.resolution: 0.0001 m over the bounds",
    ),
    (
        "single vertical thruster",
        _yaml_file(VEHICLE, lambda d: d | {"thrusters": [d["thrusters"][4]]}),
        "thrusters: the 1 thruster(s) can drive only 1",
    ),
    ("vertical thrusters only", _yaml_file(VEHICLE, lambda d: d | {"thrusters": d["thrusters"][4:]}), "thrusters:"),
    (
        "two fleet vehicles at one start",
        _yaml_file(
            FLEET, lambda d: _set(d, "fleet.vehicles.1.initial_pose", d["fleet"]["vehicles"][0]["initial_pose"])
        ),
        "start 0 m apart",
    ),
    (
        "fleet vehicle inside the structure",
        _yaml_file(FLEET, lambda d: _set(d, "fleet.vehicles.2.initial_pose.position", [0.0, 0.0, 40.0])),
        "lies inside structure",
    ),
    (
        "current of 1e9 m/s",
        _yaml_file(SCENARIO, lambda d: d | {"current": {"type": "constant", "velocity": [0.0, 0.0, -1.0e9]}}),
        "current: velocity: expected a water speed of at most 5.0 m/s",
    ),
    (
        "gusts beyond any real current",
        _yaml_file(SCENARIO, lambda d: d | {"current": {"type": "gusts", "mean": [1.0, 0.0, 0.0], "std": 2.0}}),
        "current: mean: expected a water speed of at most",
    ),
    (
        "monopile transition piece narrower than the pile",
        _yaml_file(
            LAUNCH_CONFIGS_DIR / "scenarios" / "monopile.yaml",
            lambda d: _set(d, "structures.0.transition_piece_radius", 0.0034),
        ),
        "structures[0]: transition_piece_radius: 0.0034 must exceed pile_radius",
    ),
]


def _self_reference(folder: Path) -> Path:
    path = folder / "config.yaml"
    path.write_text(yaml.safe_dump(_doc(SCENARIO) | {"vehicle": str(path)}))
    return path


CASES[3] = ("scenario refers to itself", _self_reference, "a cycle")


SLOW_CASES = {"nesting 2000 deep"}  # the YAML parser alone takes about 4 s


@pytest.mark.parametrize(
    ("write", "expected"),
    [pytest.param(*c[1:], id=c[0], marks=[pytest.mark.slow] if c[0] in SLOW_CASES else []) for c in CASES],
)
def test_bad_config_is_one_clear_rejection(tmp_path: Path, write: Case, expected: str) -> None:
    path = write(tmp_path)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    problems = info.value.problems
    assert problems and all("\n" not in line and line.startswith(str(path)) for line in problems), problems
    assert any(expected in line for line in problems), problems


def test_a_valid_timeline_in_any_order_is_accepted(tmp_path: Path) -> None:
    (tmp_path / "timeline.yaml").write_bytes(GOOD_TIMELINE)
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(_doc(MISSION) | {"operator": {"type": "scripted", "timeline": "timeline.yaml"}}))
    assert load_config(path).operator.timeline == tmp_path / "timeline.yaml"


def test_timeline_error_names_file_and_entry(tmp_path: Path) -> None:
    (tmp_path / "timeline.yaml").write_text("- {t: 1.0, action: hold}\n- {t: 2.0, action: jump}\n")
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(_doc(MISSION) | {"operator": {"type": "scripted", "timeline": "timeline.yaml"}}))
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.problems == [
        f"{path}: operator.timeline: {tmp_path / 'timeline.yaml'}: commands[1]: action: "
        "expected one of ['select', 'inject', 'hold', 'resume', 'finish'], got 'jump'"
    ]


def test_memory_budget_comes_from_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = _yaml_file(MISSION, lambda d: _set(d, "mapping.resolution", 0.04))(tmp_path)  # ~2.5e8 voxels, 2.8 GiB
    with pytest.raises(ConfigError, match="more than the memory budget of 2 GiB"):
        load_config(path)
    monkeypatch.setenv(MEMORY_BUDGET_ENV, "8192")
    assert memory_budget() == 8 * 1024**3
    assert load_config(path).mapping.resolution == 0.04
    monkeypatch.setenv(MEMORY_BUDGET_ENV, "lots")
    with pytest.raises(ConfigError, match=f"{MEMORY_BUDGET_ENV}: expected a memory budget in MiB > 0"):
        load_config(path)


def test_fleet_vehicles_just_far_enough_apart_are_accepted(tmp_path: Path) -> None:
    data = _doc(FLEET)
    size = np.array([0.46, 0.58, 0.26])
    gap = float(np.linalg.norm(size)) + 1.0 + 1e-6  # two half diagonals plus the margin
    first = data["fleet"]["vehicles"][0]["initial_pose"]["position"]
    data = _set(data, "fleet.vehicles.1.initial_pose.position", [first[0] + gap, first[1], first[2]])
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(data))
    assert load_config(path).fleet is not None


@pytest.mark.parametrize("scenario", sorted(LAUNCH_CONFIGS_DIR.glob("scenarios/*.yaml")), ids=lambda p: p.stem)
def test_analytic_containment_and_extent_match_the_meshes(scenario: Path) -> None:
    config = load_config(scenario)
    rng = np.random.default_rng(1)
    for structure in config.structures:
        mesh = structure_mesh(structure)
        low, high = structure_extent(structure)
        assert np.allclose(low, mesh.bounds[0], atol=1e-3) and np.allclose(high, mesh.bounds[1], atol=1e-3)
        points = rng.uniform(mesh.bounds[0] - 1.0, mesh.bounds[1] + 1.0, size=(3000, 3))
        disagree = structure_contains(structure, points) != mesh.contains(points)
        assert disagree.mean() < 0.002  # facets of the revolved and relief meshes
