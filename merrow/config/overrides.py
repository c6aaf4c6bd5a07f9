"""Command-line overrides (``--set a.b=value``) and the fully resolved config of a run.

An override names a key by its dotted path in the file being loaded, e.g.
``autonomy.timeout=5`` or ``scenario.vehicle.mpc.horizon=30`` in a mission. Nested
files are part of the path as if they were written inline; in a mission,
``vehicle.…`` is short for ``scenario.vehicle.…``. The value is read as YAML
(``5``, ``0.2``, ``[1, 2, 3]``, ``true``, ``rti``). The overridden config is validated
like a file, so a bad key or value is one line naming it.

:func:`resolved_yaml` writes a config with every default filled in and every nested
file inlined: loading that text again gives the same config, so any run can be
repeated from the ``config.resolved.yaml`` in its output folder.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from pydantic import TypeAdapter

from merrow.config.errors import ConfigError
from merrow.provenance import source_revision

_SHORTCUTS = {"mission": (("vehicle", ("scenario", "vehicle")),)}


def config_data(config: Any) -> dict[str, Any]:
    """A config as plain YAML-ready data (every default filled in, nested files inlined)."""
    data = TypeAdapter(type(config)).dump_python(config, mode="json")
    if not isinstance(data, dict):
        raise TypeError(f"expected a config object, got {type(config).__name__}")
    return data


def shown(text: str) -> str:
    """``text`` as it can be printed on one line.

    It is quoted and escaped if it holds control or other non-printable characters.
    """
    return text if text.isprintable() else repr(text)


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split ``a.b.c=value`` into its key path and its value (parsed as YAML).

    Raises:
        ConfigError: when the text is not of that form.
    """
    key, sep, raw = text.partition("=")
    path = key.strip().split(".")
    if not sep or not key.strip() or any(not part for part in path):
        raise ConfigError([f"--set {shown(text)}: expected KEY.PATH=VALUE, e.g. autonomy.timeout=5"])
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as exc:
        reason = " ".join(str(getattr(exc, "problem", None) or exc).split())
        raise ConfigError([f"--set {shown(text)}: the value is not valid YAML ({reason})"]) from None
    return path, value


def _expand(kind: str, path: list[str]) -> list[str]:
    for short, full in _SHORTCUTS.get(kind, ()):
        if path[0] == short:
            return [*full, *path[1:]]
    return path


def apply_overrides(data: dict[str, Any], kind: str, overrides: Sequence[str]) -> dict[str, Any]:
    """Set every ``KEY.PATH=VALUE`` of ``overrides`` in a copy of a config's data.

    Args:
        data: The config's data (from :func:`config_data`).
        kind: The config's kind (``vehicle``, ``scenario`` or ``mission``), for shortcuts.
        overrides: ``KEY.PATH=VALUE`` strings.

    Raises:
        ConfigError: one line per override that names no existing key.
    """
    result: dict[str, Any] = yaml.safe_load(yaml.safe_dump(data))  # a deep copy of plain data
    problems: list[str] = []
    for text in overrides:
        try:
            path, value = parse_override(text)
        except ConfigError as exc:
            problems.extend(exc.problems)
            continue
        path = _expand(kind, path)
        node: Any = result
        for depth, part in enumerate(path):
            where = ".".join(path[:depth]) or "(top level)"
            if isinstance(node, list) and part.isdigit() and int(part) < len(node):
                index: int | str = int(part)
            elif isinstance(node, dict) and part in node:
                index = part
            else:
                if isinstance(node, dict):
                    known = ", ".join(sorted(node)) or "none"
                    problems.append(
                        f"--set {shown(text)}: unknown key {part!r} in {shown(where)} (known keys: {known})"
                    )
                elif node is None:
                    problems.append(
                        f"--set {shown(text)}: {shown(where)} is not set in this config, so it has no key {part!r}"
                    )
                else:
                    problems.append(f"--set {shown(text)}: {shown(where)} is a single value, it has no key {part!r}")
                break
            if depth == len(path) - 1:
                node[index] = value
            else:
                node = node[index]
    if problems:
        raise ConfigError(problems)
    return result


def resolved_yaml(config: Any, version: str) -> str:
    """The config as YAML with every default filled in, loadable again as it is."""
    header = (
        f"# Fully resolved {getattr(config, 'kind', 'config')} config "
        f"(merrow {version}, {source_revision().describe()}): `merrow validate` or run it as it is.\n"
    )
    return header + yaml.safe_dump(config_data(config), sort_keys=False, allow_unicode=True)


def write_resolved(config: Any, folder: Path, version: str) -> Path:
    """Write ``config.resolved.yaml`` into ``folder`` and return its path."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "config.resolved.yaml"
    path.write_text(resolved_yaml(config, version))
    return path
