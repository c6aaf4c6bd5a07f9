"""The files a suite file names: scenarios, trajectories and saved maps, resolved and checked at load.

Used by the launch-config loader for ``kind: suite``: every path is resolved like any
nested file (:func:`merrow.config.resolve_path`: relative to the suite file, else in
the shipped launch configs) and written back absolute; every scenario must load (with
the case's ``set`` overrides), every trajectory must read, every map file must exist.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from merrow.config.errors import ConfigError

Add = Callable[[str, str], None]
Extend = Callable[[list[str], str], None]


def _resolved(value: Any, folder: Path, where: str, add: Add) -> Path | None:
    from merrow.config.loader import resolve_path

    if not isinstance(value, str):
        return None  # the schema reports the wrong type
    try:
        return resolve_path(value, folder)
    except ValueError as exc:
        add(where, str(exc))
        return None


def _check_scenario(
    path: Path, overrides: tuple[str, ...], where: str, cache: dict[tuple[Path, tuple[str, ...]], list[str]]
) -> list[str]:
    from merrow.config.loader import load_config

    key = (path, overrides)
    if key not in cache:
        try:
            config = load_config(path, overrides=overrides)
        except ConfigError as exc:
            cache[key] = list(exc.problems)
        else:
            cache[key] = [] if config.kind == "scenario" else [f"expected a scenario file, {path} is a {config.kind}"]
    return cache[key]


def _check_map(entry: Any, folder: Path, where: str, add: Add) -> None:
    if not isinstance(entry, dict) or "file" not in entry:
        return
    map_path = _resolved(entry["file"], folder, f"{where}.file", add)
    if map_path is None:
        return
    entry["file"] = str(map_path)
    if not map_path.is_file():
        add(f"{where}.file", f"expected a saved OctoMap (.bt), {map_path} does not exist")


def check_suite_files(data: dict[str, Any], path: Path, add: Add, extend: Extend) -> None:
    """Resolve and check the files a suite's data names, in place.

    Args:
        data: The suite file's data (changed: paths become absolute).
        path: The suite file (paths are relative to its folder).
        add: Reports a problem at a key (``where``, message).
        extend: Reports lines already naming their file, at a key.
    """
    folder = path.parent
    defaults = data.get("defaults")
    if isinstance(defaults, dict):
        _check_map(defaults.get("map"), folder, "defaults.map", add)
    cases = data.get("cases")
    if not isinstance(cases, list):
        return
    cache: dict[tuple[Path, tuple[str, ...]], list[str]] = {}
    for index, case in enumerate(cases):
        if not isinstance(case, dict):
            continue
        here = f"cases[{index}]"
        overrides = case.get("set", ())
        overrides = (
            tuple(overrides) if isinstance(overrides, list) and all(isinstance(o, str) for o in overrides) else ()
        )
        matrix: dict[str, Any] = case["matrix"] if isinstance(case.get("matrix"), dict) else {}
        # (where, the mapping or list holding the path, its key or index)
        scenarios: list[tuple[str, Any, Any]] = []
        if "scenario" in case:
            scenarios.append((f"{here}.scenario", case, "scenario"))
        if isinstance(matrix.get("scenario"), list):
            scenarios.extend(
                (f"{here}.matrix.scenario[{k}]", matrix["scenario"], k) for k in range(len(matrix["scenario"]))
            )
        for where, holder, key in scenarios:
            scenario_path = _resolved(holder[key], folder, where, add)
            if scenario_path is None:
                continue
            holder[key] = str(scenario_path)
            problems = _check_scenario(scenario_path, overrides, where, cache)
            if problems:
                extend([f"{path}: {where}: {line}" for line in problems], where)
        if "trajectory" in case:
            where = f"{here}.trajectory"
            trajectory_path = _resolved(case["trajectory"], folder, where, add)
            if trajectory_path is not None:
                case["trajectory"] = str(trajectory_path)
                from merrow.check.references import read_trajectory

                try:
                    read_trajectory(trajectory_path)
                except (OSError, ValueError) as exc:
                    add(where, f"{trajectory_path}: {' '.join(str(exc).split())}")
        _check_map(case.get("map"), folder, f"{here}.map", add)
        if isinstance(matrix.get("map"), list):
            for k, entry in enumerate(matrix["map"]):
                _check_map(entry, folder, f"{here}.matrix.map[{k}]", add)
