"""Checks of the codebase itself: documented public API, typed settings, clean sources."""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil
import re
from enum import Enum
from pathlib import Path
from types import ModuleType

import pytest
from pydantic import BaseModel

PARTS = [
    "merrow",
    "merrow.planner",
    "merrow.control",
    "merrow.mapping",
    "merrow.estimation",
    "merrow.sim",
    "merrow.vehicle",
    "merrow.vision",
]
REPO = Path(__file__).resolve().parents[1]


def _modules() -> list[ModuleType]:
    found: dict[str, ModuleType] = {}
    for part in PARTS:
        package = importlib.import_module(part)
        found[part] = package
        for info in pkgutil.walk_packages(package.__path__, prefix=part + "."):
            if not info.name.endswith(".__main__"):  # importing it would run the CLI
                found.setdefault(info.name, importlib.import_module(info.name))
    return list(found.values())


MODULES = _modules()


def _public_members(module: ModuleType):
    for name, obj in vars(module).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isfunction(obj) or inspect.isclass(obj):
            yield f"{module.__name__}.{name}", obj
            if inspect.isclass(obj):
                for attr, member in vars(obj).items():
                    if attr.startswith("_"):
                        continue
                    target = member.fget if isinstance(member, property) else member
                    if isinstance(target, (staticmethod, classmethod)):
                        target = target.__func__
                    if inspect.isfunction(target):
                        yield f"{module.__name__}.{name}.{attr}", target


@pytest.mark.parametrize("module", MODULES, ids=lambda m: m.__name__)
def test_every_module_has_a_docstring(module: ModuleType) -> None:
    assert module.__doc__ and module.__doc__.strip(), f"{module.__name__} has no module docstring"


@pytest.mark.parametrize("module", MODULES, ids=lambda m: m.__name__)
def test_every_public_function_and_class_is_documented(module: ModuleType) -> None:
    undocumented = [name for name, obj in _public_members(module) if not inspect.getdoc(obj)]
    assert not undocumented, f"undocumented: {undocumented}"


@pytest.mark.parametrize("module", MODULES, ids=lambda m: m.__name__)
def test_no_public_function_swallows_unknown_keywords(module: ModuleType) -> None:
    # An unknown keyword argument must be an error, not silently ignored; config
    # models forbid unknown keys.
    offenders = []
    for name, obj in _public_members(module):
        if inspect.isclass(obj) and issubclass(obj, BaseModel):
            if obj.model_config.get("extra") != "forbid":
                offenders.append(name)
            continue
        if inspect.isclass(obj) and (getattr(obj, "_is_protocol", False) or issubclass(obj, (Enum, BaseException))):
            continue  # constructors that come from the standard library
        if inspect.isclass(obj) and obj.__init__ is object.__init__:
            continue  # takes no arguments at all
        target = obj.__init__ if inspect.isclass(obj) else obj
        try:
            signature = inspect.signature(target)
        except (TypeError, ValueError):
            continue
        if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in signature.parameters.values()):
            offenders.append(name)
    assert not offenders, f"accept **kwargs: {offenders}"


def _sources() -> list[Path]:
    folders = ["merrow", "planner", "control", "mapping", "estimation", "sim", "tests", "benchmarks"]
    return [p for folder in folders for p in (REPO / folder).rglob("*.py")]


def test_no_star_imports_path_hacks_or_prints_in_library_code() -> None:
    problems = []
    for path in _sources():
        text = path.read_text()
        relative = path.relative_to(REPO)
        if re.search(r"^\s*from\s+\S+\s+import\s+\*", text, re.M):
            problems.append(f"{relative}: star import")
        if re.search(r"sys\.path\.(append|insert)", text):
            problems.append(f"{relative}: sys.path edit")
        library = relative.parts[0] not in {"tests", "benchmarks"} and relative.name not in {"cli.py", "__main__.py"}
        if (library or relative.parts[0] == "tests") and re.search(r"^\s*print\(", text, re.M):
            problems.append(f"{relative}: print()")
    assert not problems, problems


def test_typed_package_marker_is_shipped() -> None:
    assert (REPO / "merrow" / "py.typed").exists()


LIBRARY_PARTS = ["planner", "control", "estimation", "mapping", "sim", "vehicle", "vision"]
APP_LAYER = re.compile(r"merrow\.(config|wiring|cli|mission|fleet|console)\b")


def test_parts_do_not_import_the_app_layer() -> None:
    # A vehicle computer builds the planner, controller and estimator without the
    # mission schema: the parts never import the app layer (config, wiring, CLI, runners),
    # nor name it in their documentation (the app depends on the parts, not the reverse).
    offenders = [
        f"{path.relative_to(REPO)}: {match.group(0).strip()}"
        for part in LIBRARY_PARTS
        for path in (REPO / part).rglob("*.py")
        for match in APP_LAYER.finditer(path.read_text())
    ]
    assert not offenders, offenders


def test_settings_dataclasses_are_frozen() -> None:
    # Settings are values: checked once on construction, never changed afterwards.
    mutable = [
        name
        for module in MODULES
        for name, obj in _public_members(module)
        if inspect.isclass(obj)
        and name.endswith(("Settings", "Config", "Parameters"))
        and dataclasses.is_dataclass(obj)
        and not obj.__dataclass_params__.frozen
    ]
    assert not mutable, mutable


LARGEST_LIBRARY_FILE = 600  # lines at 120 columns; split a file that grows past this along its seams


def test_no_library_file_holds_several_responsibilities() -> None:
    folders = ["merrow", *LIBRARY_PARTS]
    too_long = {
        str(path.relative_to(REPO)): n
        for folder in folders
        for path in (REPO / folder).rglob("*.py")
        if (n := len(path.read_text().splitlines())) > LARGEST_LIBRARY_FILE
    }
    assert not too_long, too_long
