"""Suite files: cases to fly offline, expanded into :class:`~merrow.check.case.CaseSpec` values.

A suite file is a launch config with ``kind: suite`` (``merrow validate SUITE.yaml``
checks it, and every scenario, trajectory and map file it names); the shipped example is
``launch_configs/suites/regression.yaml``. Poses are ``[x, y, z, yaw_deg]``: NED metres
and the heading in degrees (0 north, 90 east).

Top-level keys:

* ``kind: suite``, ``name`` (required), ``description``.
* ``defaults``: what every case uses unless it says otherwise:
  ``controller`` (``pd`` | ``mpc``, default ``mpc``), ``estimator`` (``truth`` | ``ekf``,
  default ``ekf``), ``vehicle`` (``nominal`` | ``perturbed``, default ``nominal``), ``map``
  (default ``surface``), ``seeds`` (default ``[0]``), ``settle_time`` (s flown after the
  reference ends, default 10), ``criteria`` (thresholds by name over the built-in ones of
  :mod:`merrow.check.criteria`; ``null`` switches a criterion off).
* ``cases``: a list of cases, each expanded into one or more runs.

Keys of a case:

* ``name`` (required, unique in the suite).
* ``scenario``: a scenario file, relative to the suite file or shipped
  (``scenarios/monopile.yaml``); or give ``matrix.scenario``.
* ``map``: the planner's map. ``surface``: the structures' true surfaces (and their
  insides), all other water free. ``start_view``: what the scenario's depth camera sees
  from the start pose turning once on the spot, fused into an OctoMap; the rest is
  unknown, which counts as obstacle (a goal there fails with
  ``planning:goal_in_unknown``). ``{file: MAP.bt}``: a saved OctoMap.
* ``start``: the start pose; default the scenario's initial pose (for a trajectory
  file: its first pose). It becomes the scenario's ``initial_pose`` (the EKF starts there).
* What to fly, exactly one of:
  ``goals`` (poses planned to one after the other with OMPL RRT* over the map, each leg a
  re-checked ruckig trajectory ending at rest), ``waypoints`` (poses flown through by one
  blended ruckig trajectory from the start, re-checked, not planned), ``trajectory`` (a
  CSV file with the header ``t,x,y,z,yaw`` where yaw is in radians, or
  ``t,x,y,z,yaw_deg``; NED metres, times in seconds from the first row; or a previous
  run's ``states.npz``), flown as a time-indexed reference (see
  :mod:`merrow.check.references`).
* ``current``: a current model as in scenario files (``{type: constant, velocity: [0.5,
  0, 0]}``), replacing the scenario's.
* ``vehicle``: ``nominal`` (the simulator flies the vehicle file exactly) or ``perturbed``
  (a vehicle drawn per seed from the scenario's ``truth:`` spreads,
  :mod:`merrow.sim.truth`).
* ``controller``, ``estimator``, ``seeds`` (one run per seed), ``settle_time``.
* ``criteria``: thresholds over the suite's (``null`` switches one off).
* ``set``: further ``a.b=value`` overrides of the scenario (``vehicle.mpc.horizon=30``),
  applied after the ones above.
* ``expect``: ``pass`` (default) or ``{fail: REASON}``, the reason the case must fail with
  (a criterion name or a typed reason such as ``planning:goal_in_collision``, see
  :mod:`merrow.check.runner`; ``{fail: null}`` accepts any reason).
* ``matrix``: a mapping of key -> list of values, expanded as a grid product (one run per
  combination); keys ``scenario``, ``goal`` (one goal per run), ``start``, ``current``,
  ``vehicle``, ``controller``, ``estimator``, ``map``, ``seed``.
* ``sample``: random runs drawn deterministically: ``count``, ``seed`` and a box
  ``goal: {min: [x, y, z], max: [x, y, z], yaw_deg: [low, high]}`` and/or ``start: {...}``
  (uniform in the box); it multiplies with the matrix.

Expansion order: the matrix keys in the order listed above, then the sample, then the
seeds (innermost). A run's name is the case's name with its expanded values,
``monopile_far_side[current=[0.3,0,0],seed=2]`` (a current that is not constant shows
as its type and index in the list, a map file as its file name, a sampled pose as
``sample=K``; seeds only when there are several); its ``case_id`` is the name made safe
as a folder name. Every run's ``case_id`` must be unique.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import TypeAdapter

from merrow.check.case import CaseSpec
from merrow.check.criteria import CRITERIA, DEFAULT_THRESHOLDS
from merrow.config.errors import ConfigError
from merrow.config.loader import load_suite_config
from merrow.config.scenario import CurrentConfig
from merrow.config.suite import VEHICLE_VARIANTS, CaseConfig, ExpectFail, MapFile, SampleBox, SuiteConfig

__all__ = ["Suite", "expand", "load_suite"]

_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")
_MAX_ID = 120


@dataclass(frozen=True)
class Suite:
    """A loaded suite, its cases expanded.

    Attributes:
        name: The suite's name.
        path: The suite file.
        cases: Every run, in a deterministic order, with unique ``case_id``.
        description: What the suite is for.
    """

    name: str
    path: Path
    cases: tuple[CaseSpec, ...]
    description: str = ""


def _number(value: float) -> str:
    return f"{value:.6g}"


def _pose_text(pose: Sequence[float]) -> str:
    return "[" + ",".join(_number(v) for v in pose) + "]"


def _radians(pose: Sequence[float]) -> tuple[float, float, float, float]:
    x, y, z, yaw_deg = (float(v) for v in pose)
    return (x, y, z, math.radians(yaw_deg))


def _map_spec(choice: Any) -> dict[str, Any]:
    if isinstance(choice, MapFile):
        return {"kind": "file", "path": choice.file}
    return {"kind": str(choice)}


def _shown(key: str, value: Any, index: int) -> str:
    if key in ("goal", "start"):
        return _pose_text(value)
    if key == "current":
        velocity = getattr(value, "velocity", None)
        if getattr(value, "type", None) == "constant" and velocity is not None:
            return _pose_text(velocity)
        return f"{getattr(value, 'type', 'current')}#{index}"
    if key == "map":
        return Path(value.file).name if isinstance(value, MapFile) else str(value)
    if key == "scenario":
        return Path(str(value)).stem
    return str(value)


def _case_id(name: str) -> str:
    text = _UNSAFE.sub("_", name.replace("=", "-")).strip("_.-")
    text = re.sub(r"_+", "_", text) or "case"
    if len(text) > _MAX_ID:
        import hashlib

        text = text[: _MAX_ID - 9] + "_" + hashlib.sha256(name.encode()).hexdigest()[:8]
    return text


def _draw(box: SampleBox, rng: np.random.Generator) -> tuple[float, float, float, float]:
    position = rng.uniform(np.asarray(box.min, dtype=float), np.asarray(box.max, dtype=float))
    yaw = float(rng.uniform(*box.yaw_deg))
    return (float(position[0]), float(position[1]), float(position[2]), yaw)


_CURRENT = TypeAdapter(CurrentConfig)


def _trajectory_start(path: str) -> tuple[float, float, float, float]:
    from merrow.check.references import read_trajectory

    first = read_trajectory(path).sample(-math.inf).position
    return (float(first[0]), float(first[1]), float(first[2]), math.degrees(float(first[3])))


def _runs(case: CaseConfig, defaults: Any) -> list[dict[str, Any]]:
    """Every run of a case as the values it varies: a list of {key: (value, shown)}."""
    matrix = case.matrix
    dims: list[list[tuple[str, Any, str]]] = []
    if matrix is not None:
        for key in matrix.keys():
            if key == "seed":
                continue
            values = getattr(matrix, key)
            dims.append([(key, value, _shown(key, value, i)) for i, value in enumerate(values)])
    if case.sample is not None:
        rng = np.random.default_rng(case.sample.seed)
        draws = []
        for k in range(case.sample.count):
            goal = _draw(case.sample.goal, rng) if case.sample.goal is not None else None
            start = _draw(case.sample.start, rng) if case.sample.start is not None else None
            draws.append(("sample", {"goal": goal, "start": start}, str(k)))
        dims.append(draws)
    seeds = matrix.seed if matrix is not None and matrix.seed is not None else (case.seeds or defaults.seeds)
    dims.append([("seed", seed, str(seed)) for seed in seeds])
    shown_keys = {key for dim in dims for key, _, _ in dim if key != "seed"}
    if len(seeds) > 1 or (matrix is not None and matrix.seed is not None):
        shown_keys.add("seed")
    runs = []
    for combination in itertools.product(*dims):
        values = {key: value for key, value, _ in combination}
        labels = [f"{key}={text}" for key, _, text in combination if key in shown_keys]
        values["_name"] = case.name + (f"[{','.join(labels)}]" if labels else "")
        runs.append(values)
    return runs


def _spec(case: CaseConfig, defaults: Any, run: dict[str, Any]) -> CaseSpec:
    sampled = run.get("sample") or {}
    scenario = str(run.get("scenario", case.scenario))
    controller = run.get("controller", case.controller or defaults.controller)
    estimator = run.get("estimator", case.estimator or defaults.estimator)
    vehicle = run.get("vehicle", case.vehicle or defaults.vehicle)
    start = run.get("start", sampled.get("start") or case.start)
    if start is None and case.trajectory is not None:
        start = _trajectory_start(case.trajectory)
    overrides: list[str] = []
    if start is not None:
        x, y, z, yaw_deg = (float(v) for v in start)
        overrides.append(f"initial_pose.position=[{x!r}, {y!r}, {z!r}]")
        overrides.append(f"initial_pose.rpy_deg=[0.0, 0.0, {yaw_deg!r}]")
    current = run.get("current", case.current)
    if current is not None:
        import json

        overrides.append("current=" + json.dumps(_CURRENT.dump_python(current, mode="json")))
    overrides.append(f"truth.mismatch={VEHICLE_VARIANTS[vehicle]}")
    overrides.extend(case.set)
    goal = run.get("goal", sampled.get("goal"))
    if goal is not None:
        fly: dict[str, Any] = {"kind": "goals", "poses": [list(_radians(goal))]}
    elif case.goals is not None:
        fly = {"kind": "goals", "poses": [list(_radians(p)) for p in case.goals]}
    elif case.waypoints is not None:
        fly = {"kind": "waypoints", "poses": [list(_radians(p)) for p in case.waypoints]}
    else:
        fly = {"kind": "trajectory", "path": str(case.trajectory)}
    thresholds: dict[str, float | None] = dict(DEFAULT_THRESHOLDS)
    thresholds.update({str(k): v for k, v in defaults.criteria.items()})
    thresholds.update({str(k): v for k, v in case.criteria.items()})
    criteria = {
        name: float(value)
        for name, value in thresholds.items()
        if value is not None and (CRITERIA[name].needs != "ekf" or estimator == "ekf")
    }
    expect: Literal["pass", "fail"] = "pass" if case.expect == "pass" else "fail"
    reason = case.expect.fail if isinstance(case.expect, ExpectFail) else None
    name = str(run["_name"])
    return CaseSpec(
        case_id=_case_id(name),
        name=name,
        scenario=scenario,
        overrides=tuple(overrides),
        map=_map_spec(run.get("map", case.map if case.map is not None else defaults.map)),
        start=_radians(start) if start is not None else None,
        fly=fly,
        controller=str(controller),
        estimator=str(estimator),
        seed=int(run["seed"]),
        criteria=criteria,
        expect=expect,
        expect_reason=reason,
        settle_time=float(case.settle_time if case.settle_time is not None else defaults.settle_time),
    )


def expand(config: SuiteConfig, path: Path) -> tuple[CaseSpec, ...]:
    """Every run of a suite, in order.

    Raises:
        ConfigError: when two runs get the same ``case_id`` or a trajectory cannot be read.
    """
    specs: list[CaseSpec] = []
    problems: list[str] = []
    owner: dict[str, int] = {}
    for index, case in enumerate(config.cases):
        try:
            runs = [_spec(case, config.defaults, run) for run in _runs(case, config.defaults)]
        except (OSError, ValueError) as exc:
            problems.append(f"{path}: cases[{index}]: {' '.join(str(exc).split())}")
            continue
        for spec in runs:
            if spec.case_id in owner:
                problems.append(
                    f"{path}: cases[{index}]: expected unique case ids, {spec.case_id!r} is also made by "
                    f"cases[{owner[spec.case_id]}] (give the cases distinct names or values)"
                )
                continue
            owner[spec.case_id] = index
            specs.append(spec)
    if problems:
        raise ConfigError(problems)
    return tuple(specs)


def load_suite(path: Path, overrides: Sequence[str] = ()) -> Suite:
    """Load a suite file and expand its cases.

    Args:
        path: The suite file.
        overrides: ``a.b=value`` settings of the suite file itself (``defaults.seeds=[1,2]``).

    Raises:
        ConfigError: one line per problem, naming the file, the key and what was expected.
    """
    path = Path(path)
    config = load_suite_config(path, overrides)
    return Suite(name=config.name, path=path, cases=expand(config, path), description=config.description)
