"""Reading launch-config YAML files into validated models, with one line per problem."""

from __future__ import annotations

from collections.abc import Sequence
from contextvars import ContextVar
from pathlib import Path
from typing import Any, Union

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, create_model

from merrow.config.errors import ConfigError
from merrow.config.mission import MissionConfig
from merrow.config.overrides import apply_overrides, config_data, shown
from merrow.config.runtime import RuntimeConfig
from merrow.config.scenario import ScenarioConfig
from merrow.config.suite import SuiteConfig
from merrow.config.tuning import TuningConfig
from merrow.config.vehicle import VehicleConfig
from merrow.launch_configs import LAUNCH_CONFIGS_DIR

AnyConfig = Union[VehicleConfig, ScenarioConfig, MissionConfig, RuntimeConfig, SuiteConfig, TuningConfig]
_MODELS: dict[str, type[Any]] = {
    "vehicle": VehicleConfig,
    "scenario": ScenarioConfig,
    "mission": MissionConfig,
    "runtime": RuntimeConfig,
    "suite": SuiteConfig,
    "tuning": TuningConfig,
}


def _file_model(kind: str, model: type[Any]) -> type[BaseModel]:
    """A one-field strict model around a file's type.

    Its config (no unknown keys, no NaN or infinity) then applies to every dataclass nested in it.
    """
    return create_model(
        f"{kind.capitalize()}File", __config__=ConfigDict(extra="forbid", allow_inf_nan=False), config=(model, ...)
    )


_FILES: dict[str, type[BaseModel]] = {kind: _file_model(kind, model) for kind, model in _MODELS.items()}
# Keys that identify a file's kind when it has no ``kind:`` key.
_KIND_HINTS = (
    ("thrusters", "vehicle"),
    ("structures", "scenario"),
    ("cases", "suite"),
    ("objectives", "tuning"),
    ("scenario", "mission"),
    ("mission", "runtime"),
)


def resolve_path(reference: str | Path, relative_to: Path) -> Path:
    """Resolve a path written inside a config file.

    Args:
        reference: The path as written.
        relative_to: Folder of the file it was written in.

    Returns:
        The path relative to ``relative_to`` if it exists there, else the path inside
        the shipped launch configs if that exists, else the first candidate.

    Raises:
        ValueError: for a path that cannot name a file (a NUL byte, an unknown ``~user``).
    """
    if "\0" in str(reference):
        raise ValueError(f"expected a file path, got {str(reference)!r} (it holds a NUL byte)")
    try:
        reference = Path(reference).expanduser()
    except RuntimeError as exc:  # ~nosuchuser/...
        raise ValueError(f"expected a file path, cannot expand {str(reference)!r} ({exc})") from None
    if reference.is_absolute():
        return reference
    local = (relative_to / reference).resolve()
    if local.exists():
        return local
    shipped = (LAUNCH_CONFIGS_DIR / reference).resolve()
    return shipped if shipped.exists() else local


MAX_CONFIG_BYTES = 4 * 1024 * 1024
"""Largest launch-config file read (a config is a few kB; this refuses devices and dumps)."""
MAX_NESTING = 64
"""Deepest nesting of mappings and lists accepted in a launch-config file."""


class _UniqueKeyLoader(yaml.SafeLoader):
    """A safe YAML loader that rejects a key written twice in one mapping."""


def _construct_unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
    first_line: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        line = key_node.start_mark.line + 1
        try:
            if key in first_line:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} appears twice (first on line {first_line[key]})", key_node.start_mark
                )
            first_line[key] = line
        except TypeError:  # an unhashable key such as a list
            raise yaml.constructor.ConstructorError(
                None, None, f"a key must be a plain value, got {key!r}", key_node.start_mark
            ) from None
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_unique_mapping)


def _depth(value: Any, limit: int) -> int:
    """Nesting depth of mappings and lists, counted up to just past ``limit``."""
    stack = [(value, 1)]
    deepest = 0
    while stack:
        item, level = stack.pop()
        if isinstance(item, (dict, list)):
            deepest = max(deepest, level)
            if deepest > limit:
                return deepest
            children = item.values() if isinstance(item, dict) else item
            stack.extend((child, level + 1) for child in children)
    return deepest


def read_yaml(path: Path) -> dict[str, Any]:
    """A launch-config file's YAML mapping (size, encoding, duplicate keys and nesting checked); ConfigError if not."""
    try:
        if not path.is_file():
            reason = (
                "it is a folder" if path.is_dir() else "no such file" if not path.exists() else "not a regular file"
            )
            raise ConfigError([f"{path}: cannot read file ({reason})"])
        with path.open("rb") as handle:
            raw = handle.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError([f"{path}: cannot read file ({exc.strerror or exc})"]) from None
    except ValueError as exc:  # a NUL byte in the path
        raise ConfigError([f"{str(path)!r}: not a usable file path ({exc})"]) from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(
            [
                f"{path}: expected a launch-config file of at most "
                f"{MAX_CONFIG_BYTES // (1024 * 1024)} MiB, this one is larger"
            ]
        )
    if b"\0" in raw:
        raise ConfigError([f"{path}: expected YAML text, got a binary file (it holds NUL bytes)"])
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError([f"{path}: expected UTF-8 text, byte {exc.start} is not ({exc.reason})"]) from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}:" if mark is not None else ""
        reason = " ".join(str(getattr(exc, "problem", None) or exc).split())  # one line
        raise ConfigError([f"{path}:{where} not valid YAML ({reason})"]) from None
    except RecursionError:
        raise ConfigError(
            [f"{path}: expected at most {MAX_NESTING} levels of nesting, the file nests deeper"]
        ) from None
    if not isinstance(data, dict):
        raise ConfigError([f"{path}: expected a mapping of keys at the top level, got {type(data).__name__}"])
    if _depth(data, MAX_NESTING) > MAX_NESTING:
        raise ConfigError([f"{path}: expected at most {MAX_NESTING} levels of nesting, the file nests deeper"])
    return data


def detect_kind(data: dict[str, Any], path: Path) -> str:
    """The kind of a loaded config file (``vehicle``, ``scenario``, ``mission``, ``runtime``, ``suite``, ``tuning``)."""
    kind = data.get("kind")
    if kind is not None:
        if not isinstance(kind, str) or kind not in _MODELS:
            raise ConfigError([f"{path}: kind: expected one of {sorted(_MODELS)}, got {kind!r}"])
        return str(kind)
    for key, hinted in _KIND_HINTS:
        if key in data:
            return hinted
    raise ConfigError(
        [
            f"{path}: kind: missing, and the keys do not tell whether this is a vehicle, scenario, mission, "
            "runtime, suite or tuning file"
        ]
    )


def _format_location(loc: tuple[int | str, ...]) -> str:
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        elif (
            item
            in {
                "gravity_base",
                "monopile",
                "harbour_wall",
                "test_tank",
                "quarry_face",
                "mesh",
                "cylinder",
                "box",
                "ship_hull",
                "constant",
                "depth_profile",
                "tidal",
                "gusts",
            }
            and parts
        ):
            continue  # discriminator tags add nothing for the reader
        else:
            parts.append(("." if parts else "") + str(item))
    return "".join(parts) or "(top level)"


def _format_errors(path: Path, exc: ValidationError) -> list[tuple[str, str]]:
    problems: list[tuple[str, str]] = []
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
        if not loc and error["type"] == "value_error":  # a whole-file check names its own keys
            problems.append((message.split(":", 1)[0], f"{path}: {message}"))
        else:
            problems.append((where, f"{path}: {where}: {message}"))
    for loc, missing in short_sequences.items():
        where = _format_location(loc)
        problems.append((where, f"{path}: {where}: expected {max(missing) + 1} values, got {min(missing)}"))
    return problems


class _Problems:
    """Problems found before validation, with the locations they are about."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.lines: list[str] = []
        self.locations: set[str] = set()

    def add(self, where: str, message: str) -> None:
        self.lines.append(f"{self.path}: {where}: {message}")
        self.locations.add(where)

    def extend(self, lines: list[str], where: str) -> None:
        self.lines.extend(lines)
        self.locations.add(where)


_LOADING: ContextVar[tuple[Path, ...]] = ContextVar("merrow_config_loading", default=())
"""The chain of files being loaded (each refers to the next), to report cycles."""


def _load_nested(data: dict[str, Any], key: str, kind: str, problems: _Problems, where: str) -> None:
    """Replace ``data[key]`` (a path or an inline mapping) by the loaded nested model."""
    value = data.get(key)
    if not isinstance(value, (str, Path)):
        return  # an inline mapping, or a wrong type that validation reports
    try:
        nested_path = resolve_path(value, problems.path.parent)
    except ValueError as exc:
        problems.add(where, str(exc))
        return
    chain = _LOADING.get()
    if nested_path.resolve() in chain:
        cycle = " -> ".join(str(p) for p in (*chain, nested_path))
        problems.add(where, f"{nested_path} refers back to a file that includes it (a cycle: {cycle})")
        return
    try:
        nested = load_config(nested_path)
    except ConfigError as exc:  # each line names the nested file; say who refers to it
        problems.extend([f"{problems.path}: {where}: {line}" for line in exc.problems], where)
        return
    if nested.kind != kind:
        problems.add(where, f"expected a {kind} file, {nested_path} is a {nested.kind}")
        return
    data[key] = nested


def _check_meshes(data: dict[str, Any], problems: _Problems) -> None:
    structures = data.get("structures")
    if not isinstance(structures, list):
        return  # validation reports the wrong type
    for index, structure in enumerate(structures):
        if not isinstance(structure, dict) or structure.get("type") != "mesh" or "file" not in structure:
            continue
        where = f"structures[{index}].file"
        if not isinstance(structure["file"], str):
            problems.add(where, f"expected the path of an STL/OBJ/PLY mesh, got {structure['file']!r}")
            continue
        try:
            mesh_path = resolve_path(structure["file"], problems.path.parent)
        except ValueError as exc:
            problems.add(where, str(exc))
            continue
        structure["file"] = mesh_path
        problem = _mesh_problem(mesh_path)
        if problem:
            problems.add(where, f"expected a readable STL/OBJ/PLY mesh, {mesh_path} {problem}")


def _check_timeline(data: dict[str, Any], problems: _Problems) -> None:
    operator = data.get("operator")
    if not (isinstance(operator, dict) and isinstance(operator.get("timeline"), str)):
        return
    where = "operator.timeline"
    try:
        timeline = resolve_path(operator["timeline"], problems.path.parent)
    except ValueError as exc:
        problems.add(where, str(exc))
        return
    operator["timeline"] = timeline
    if not timeline.is_file():
        problems.add(where, f"expected a readable timeline file, {timeline} does not exist")
        return
    from merrow.planner.operators import ScriptedOperator

    try:
        ScriptedOperator.from_file(timeline)
    except ValueError as exc:  # names the file, the entry and the key
        problems.add(where, " ".join(str(exc).split()))


def _mesh_problem(mesh_path: Path) -> str | None:
    """Why a mesh file cannot be used, or None."""
    try:
        import trimesh
    except ImportError:
        return "cannot be read without trimesh: pip install 'merrow[sim]'"

    if not mesh_path.is_file():
        return "does not exist" if not mesh_path.exists() else "is not a regular file"
    try:
        mesh = trimesh.load(mesh_path, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        return f"failed ({type(exc).__name__}: {exc})"
    if not hasattr(mesh, "faces") or len(mesh.faces) == 0:
        return "holds no triangles"
    return None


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
    data = read_yaml(path)
    kind = detect_kind(data, path)
    if expected_kind is not None and kind != expected_kind:
        raise ConfigError([f"{path}: kind: expected a {expected_kind} file, got a {kind} file"])
    token = _LOADING.set((*_LOADING.get(), path.resolve()))
    try:
        model = _validate(data, kind, path)
    finally:
        _LOADING.reset(token)
    if not overrides:
        return model
    changed = apply_overrides(config_data(model), kind, overrides)
    return _validate(changed, kind, Path(f"{path} with --set {' '.join(shown(o) for o in overrides)}"))


def _validate(data: dict[str, Any], kind: str, path: Path) -> AnyConfig:
    """Validate a file's data (nested files named by path are loaded relative to ``path``)."""
    problems = _Problems(path)
    if kind == "scenario":
        _load_nested(data, "vehicle", "vehicle", problems, "vehicle")
        _check_meshes(data, problems)
    elif kind == "mission":
        _load_nested(data, "scenario", "scenario", problems, "scenario")
        _check_timeline(data, problems)
        fleet = data.get("fleet")
        if isinstance(fleet, dict) and isinstance(fleet.get("vehicles"), list):
            for index, entry in enumerate(fleet["vehicles"]):
                if isinstance(entry, dict):
                    _load_nested(entry, "vehicle", "vehicle", problems, f"fleet.vehicles[{index}].vehicle")
    elif kind == "runtime":
        _load_nested(data, "mission", "mission", problems, "mission")
    elif kind == "suite":
        from merrow.check.suite_files import check_suite_files

        check_suite_files(data, problems.path, problems.add, problems.extend)
    try:
        model = _FILES[kind].model_validate({"config": data}).config  # type: ignore[attr-defined]
    except ValidationError as exc:
        # a location already reported (e.g. a nested file's own errors) is not reported again
        problems.lines.extend(
            line
            for where, line in _format_errors(path, exc)
            if not any(_same_place(where, loc) for loc in problems.locations)
        )
    if not problems.lines and kind == "suite":
        from merrow.check.suite import expand

        try:
            expand(model, path)  # the cases expand into runs with unique ids
        except ConfigError as exc:
            problems.lines.extend(exc.problems)
    if not problems.lines and kind == "tuning":
        from merrow.tune.setup import tuning_problems

        problems.lines.extend(tuning_problems(model, path))  # the vehicle keys, ranges and suites fit together
    if problems.lines:
        raise ConfigError(problems.lines)
    return model


def _same_place(where: str, reported: str) -> bool:
    """Whether a validation error at ``where`` is about a key already reported at ``reported``."""
    return (
        where == reported
        or where.startswith(reported + ".")
        or where.startswith(reported + "[")
        or reported.startswith(where + ".")
    )


def load_vehicle(path: str | Path, overrides: Sequence[str] = ()) -> VehicleConfig:
    """Load a vehicle file (see :func:`load_config`)."""
    return load_config(path, "vehicle", overrides)  # type: ignore[return-value]


def load_scenario(path: str | Path, overrides: Sequence[str] = ()) -> ScenarioConfig:
    """Load a scenario file (see :func:`load_config`)."""
    return load_config(path, "scenario", overrides)  # type: ignore[return-value]


def load_mission(path: str | Path, overrides: Sequence[str] = ()) -> MissionConfig:
    """Load a mission file (see :func:`load_config`)."""
    return load_config(path, "mission", overrides)  # type: ignore[return-value]


def load_runtime(path: str | Path, overrides: Sequence[str] = ()) -> RuntimeConfig:
    """Load a runtime file (see :func:`load_config`)."""
    return load_config(path, "runtime", overrides)  # type: ignore[return-value]


def load_suite_config(path: str | Path, overrides: Sequence[str] = ()) -> SuiteConfig:
    """Load a suite file (see :func:`load_config`); :func:`merrow.check.suite.load_suite` expands its cases."""
    return load_config(path, "suite", overrides)  # type: ignore[return-value]


def default_mission_path() -> Path:
    """The built-in default mission: autonomous inspection of the gravity-base foundation."""
    return LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_inspection.yaml"


def default_scenario_path() -> Path:
    """The built-in default scenario: a gravity-base foundation in 45 m of water."""
    return LAUNCH_CONFIGS_DIR / "scenarios" / "gravity_base.yaml"
