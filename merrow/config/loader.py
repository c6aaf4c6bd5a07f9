"""Reading launch-config YAML files into validated models, with one line per problem."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Union

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, create_model

from merrow.config._base import ConfigError
from merrow.config.mission import MissionConfig
from merrow.config.overrides import apply_overrides, config_data
from merrow.config.scenario import ScenarioConfig
from merrow.config.vehicle import VehicleConfig
from merrow.launch_configs import LAUNCH_CONFIGS_DIR

AnyConfig = Union[VehicleConfig, ScenarioConfig, MissionConfig]
_MODELS: dict[str, type[Any]] = {"vehicle": VehicleConfig, "scenario": ScenarioConfig, "mission": MissionConfig}


def _file_model(kind: str, model: type[Any]) -> type[BaseModel]:
    """A one-field strict model around a file's type: its config (no unknown keys, no
    NaN or infinity) then applies to every dataclass nested in it."""
    return create_model(f"{kind.capitalize()}File", __config__=ConfigDict(extra="forbid", allow_inf_nan=False), config=(model, ...))


_FILES: dict[str, type[BaseModel]] = {kind: _file_model(kind, model) for kind, model in _MODELS.items()}
# Keys that identify a file's kind when it has no ``kind:`` key.
_KIND_HINTS = (("thrusters", "vehicle"), ("structures", "scenario"), ("scenario", "mission"))


def resolve_path(reference: str | Path, relative_to: Path) -> Path:
    """Resolve a path written inside a config file.

    Args:
        reference: The path as written.
        relative_to: Folder of the file it was written in.

    Returns:
        The path relative to ``relative_to`` if it exists there, else the path inside
        the shipped launch configs if that exists, else the first candidate.
    """
    reference = Path(reference).expanduser()
    if reference.is_absolute():
        return reference
    local = (relative_to / reference).resolve()
    if local.exists():
        return local
    shipped = (LAUNCH_CONFIGS_DIR / reference).resolve()
    return shipped if shipped.exists() else local


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError([f"{path}: cannot read file ({exc.strerror or exc})"]) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError([f"{path}:{where}: not valid YAML ({getattr(exc, 'problem', exc)})"]) from None
    if not isinstance(data, dict):
        raise ConfigError([f"{path}: expected a mapping of keys at the top level, got {type(data).__name__}"])
    return data


def detect_kind(data: dict[str, Any], path: Path) -> str:
    """The kind of a loaded config file (``vehicle``, ``scenario`` or ``mission``)."""
    kind = data.get("kind")
    if kind is not None:
        if kind not in _MODELS:
            raise ConfigError([f"{path}: kind: expected one of {sorted(_MODELS)}, got {kind!r}"])
        return str(kind)
    for key, hinted in _KIND_HINTS:
        if key in data:
            return hinted
    raise ConfigError([f"{path}: kind: missing, and the keys do not tell whether this is a vehicle, scenario or mission"])


def _format_location(loc: tuple[int | str, ...]) -> str:
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        elif item in {"gravity_base", "monopile", "harbour_wall", "test_tank", "quarry_face", "mesh", "constant", "depth_profile", "tidal", "gusts"} and parts:
            continue  # discriminator tags add nothing for the reader
        else:
            parts.append(("." if parts else "") + str(item))
    return "".join(parts) or "(top level)"


def _format_errors(path: Path, exc: ValidationError) -> list[str]:
    problems = []
    short_sequences: dict[tuple[int | str, ...], list[int]] = {}
    for error in exc.errors():
        loc = tuple(error["loc"])[1:]  # drop the wrapper's "config"
        if error["type"] in ("missing", "missing_argument") and loc and isinstance(loc[-1], int):
            short_sequences.setdefault(loc[:-1], []).append(loc[-1])
            continue
        where = _format_location(loc)
        message = error["msg"]
        if message.startswith("Value error, "):
            message = message[len("Value error, ") :]
        if error["type"] in ("extra_forbidden", "unexpected_keyword_argument"):
            message = "unknown key"
        elif error["type"] in ("missing", "missing_argument", "missing_keyword_only_argument"):
            message = "required key is missing"
        elif "input" in error and error["type"] not in {"union_tag_invalid"}:
            got = error["input"]
            if not isinstance(got, (dict, list)):
                message = f"{message}, got {got!r}"
        problems.append(f"{path}: {where}: {message}")
    for loc, missing in short_sequences.items():
        problems.append(f"{path}: {_format_location(loc)}: expected {max(missing) + 1} values, got {min(missing)}")
    return problems


def _load_nested(data: dict[str, Any], key: str, kind: str, path: Path, problems: list[str]) -> None:
    """Replace ``data[key]`` (a path or an inline mapping) by the loaded nested model."""
    value = data.get(key)
    if isinstance(value, (str, Path)):
        nested_path = resolve_path(value, path.parent)
        try:
            nested = load_config(nested_path)
        except ConfigError as exc:
            problems.extend(exc.problems)
            data.pop(key)
            return
        if nested.kind != kind:
            problems.append(f"{path}: {key}: expected a {kind} file, {nested_path} is a {nested.kind}")
            data.pop(key)
            return
        data[key] = nested


def _check_meshes(data: dict[str, Any], path: Path, problems: list[str]) -> None:
    import trimesh

    for index, structure in enumerate(data.get("structures") or []):
        if not isinstance(structure, dict) or structure.get("type") != "mesh" or "file" not in structure:
            continue
        mesh_path = resolve_path(structure["file"], path.parent)
        structure["file"] = mesh_path
        try:
            mesh = trimesh.load(mesh_path, force="mesh")
            if len(mesh.faces) == 0:
                raise ValueError("no triangles")
        except Exception as exc:  # trimesh raises many types for unreadable files
            problems.append(f"{path}: structures[{index}].file: expected a readable STL/OBJ/PLY mesh, {mesh_path} failed ({exc})")


def load_config(path: str | Path, expected_kind: str | None = None, overrides: Sequence[str] = ()) -> AnyConfig:
    """Load and validate one launch configuration file.

    Args:
        path: The YAML file.
        expected_kind: If given, the kind the file must be.
        overrides: ``KEY.PATH=VALUE`` settings applied on top of the file (see
            :mod:`merrow.config.overrides`); the result is validated like the file.

    Returns:
        The validated model.

    Raises:
        ConfigError: listing every problem found (in this file and the files it names).
    """
    path = Path(path)
    data = _read_yaml(path)
    kind = detect_kind(data, path)
    if expected_kind is not None and kind != expected_kind:
        raise ConfigError([f"{path}: kind: expected a {expected_kind} file, got a {kind} file"])
    model = _validate(data, kind, path)
    if not overrides:
        return model
    changed = apply_overrides(config_data(model), kind, overrides)
    return _validate(changed, kind, Path(f"{path} with --set {' '.join(overrides)}"))


def _validate(data: dict[str, Any], kind: str, path: Path) -> AnyConfig:
    """Validate a file's data (nested files named by path are loaded relative to ``path``)."""
    problems: list[str] = []
    if kind == "scenario":
        _load_nested(data, "vehicle", "vehicle", path, problems)
        _check_meshes(data, path, problems)
    elif kind == "mission":
        _load_nested(data, "scenario", "scenario", path, problems)
        operator = data.get("operator")
        if isinstance(operator, dict) and isinstance(operator.get("timeline"), str):
            timeline = resolve_path(operator["timeline"], path.parent)
            if not timeline.is_file():
                problems.append(f"{path}: operator.timeline: expected a readable timeline file, {timeline} does not exist")
            operator["timeline"] = timeline
        fleet = data.get("fleet")
        if isinstance(fleet, dict) and isinstance(fleet.get("vehicles"), list):
            for entry in fleet["vehicles"]:
                if isinstance(entry, dict):
                    _load_nested(entry, "vehicle", "vehicle", path, problems)
    try:
        model = _FILES[kind].model_validate({"config": data}).config  # type: ignore[attr-defined]
    except ValidationError as exc:
        problems.extend(p for p in _format_errors(path, exc) if not _is_consequence(p, data))
    if problems:
        raise ConfigError(problems)
    return model  # type: ignore[return-value]


def _is_consequence(problem: str, data: dict[str, Any]) -> bool:
    """Drop 'missing' errors for nested files whose own errors were already reported."""
    return problem.endswith("required key is missing") and any(f": {key}: " in problem for key in ("vehicle", "scenario") if key not in data)


def load_vehicle(path: str | Path, overrides: Sequence[str] = ()) -> VehicleConfig:
    """Load a vehicle file (see :func:`load_config`)."""
    return load_config(path, "vehicle", overrides)  # type: ignore[return-value]


def load_scenario(path: str | Path, overrides: Sequence[str] = ()) -> ScenarioConfig:
    """Load a scenario file (see :func:`load_config`)."""
    return load_config(path, "scenario", overrides)  # type: ignore[return-value]


def load_mission(path: str | Path, overrides: Sequence[str] = ()) -> MissionConfig:
    """Load a mission file (see :func:`load_config`)."""
    return load_config(path, "mission", overrides)  # type: ignore[return-value]


def default_mission_path() -> Path:
    """The built-in default mission: autonomous inspection of the gravity-base foundation."""
    return LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_inspection.yaml"


def default_scenario_path() -> Path:
    """The built-in default scenario: a gravity-base foundation in 45 m of water."""
    return LAUNCH_CONFIGS_DIR / "scenarios" / "gravity_base.yaml"
