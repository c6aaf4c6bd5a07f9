"""Hard launch-config inputs, for merrow's own fuzzing of the loader.

:func:`mutants` derives variants of the shipped launch configs, each a file's bytes
plus whether the loader must reject it: invalid numbers (NaN, infinity, text),
unknown keys and choices, duplicate keys, negative seeds, binary and non-UTF-8 files,
deep nesting, files that refer to themselves; cross-field and resource cases (a
start pose inside a structure, a structure outside the bounds, two fleet vehicles at
one start, a single vertical thruster, a 20,000 x 20,000 camera, 100,000 x 100,000
sensor rays, a 0.1 mm map resolution, bad operator timelines); and variants that may be valid or not
(numbers set to 0, -1 or 1e9, keys deleted, lists shortened, values nulled, text cut
off). The tests and ``benchmarks/hardening.py`` load every variant and require that
none gives a traceback and none that must be rejected is accepted.
"""

from __future__ import annotations

import copy
import math
import random
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from merrow.config.loader import resolve_path
from merrow.launch_configs import LAUNCH_CONFIGS_DIR

CHOICE_KEYS = frozenset(
    {"type", "solver", "qp_solver", "strategy", "controller", "estimator", "planner", "frontier_rule", "kind"}
)
"""Keys whose value is one of a fixed set of names."""
_NESTED_KEYS = ("vehicle", "scenario", "timeline", "file")


@dataclass(frozen=True)
class Mutant:
    """One variant of a launch-config file.

    Attributes:
        name: What was changed, e.g. ``nan at scenario.current.velocity[0]``.
        content: The file's bytes.
        must_reject: True when every correct loader rejects it.
    """

    name: str
    content: bytes
    must_reject: bool
    files: tuple[tuple[str, bytes], ...] = ()
    """Other files the variant refers to, as ``(name, bytes)`` to save beside it."""

    def write(self, path: Path) -> None:
        """Save the variant as ``path`` and its other files beside it."""
        path.write_bytes(self.content)
        for name, content in self.files:
            (path.parent / name).write_bytes(content)


def shipped_configs() -> list[Path]:
    """Every shipped vehicle, scenario and mission file."""
    return sorted(
        p for folder in ("vehicles", "scenarios", "missions") for p in (LAUNCH_CONFIGS_DIR / folder).glob("*.yaml")
    )


def base_document(path: Path) -> dict[str, Any]:
    """A shipped file's data with its nested file references made absolute.

    A copy of it then loads from any folder.
    """
    data = yaml.safe_load(path.read_text())

    def absolute(node: Any) -> Any:
        if isinstance(node, dict):
            return {
                k: (str(resolve_path(v, path.parent)) if k in _NESTED_KEYS and isinstance(v, str) else absolute(v))
                for k, v in node.items()
            }
        if isinstance(node, list):
            return [absolute(v) for v in node]
        return node

    result = absolute(data)
    assert isinstance(result, dict)
    return result


def _leaves(node: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[tuple[Any, ...], Any]]:
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _leaves(value, (*path, key))
    elif isinstance(node, list):
        if not node:
            yield path, node
        for index, value in enumerate(node):
            yield from _leaves(value, (*path, index))
    else:
        yield path, node


def _containers(node: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[tuple[Any, ...], Any]]:
    if isinstance(node, (dict, list)):
        yield path, node
        children = node.items() if isinstance(node, dict) else enumerate(node)
        for key, value in children:
            yield from _containers(value, (*path, key))


def _set(data: dict[str, Any], path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    result = copy.deepcopy(data)
    node: Any = result
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
    return result


def _show(path: tuple[Any, ...]) -> str:
    return (
        "".join(f"[{p}]" if isinstance(p, int) else (f".{p}" if i else str(p)) for i, p in enumerate(path))
        or "(top level)"
    )


def _dump(data: Any) -> bytes:
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True).encode()


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _nested_reference(path: tuple[Any, ...]) -> bool:
    return bool(path) and path[-1] in _NESTED_KEYS


def mutants(seed: int, count: int, self_path: str = "config.yaml") -> list[Mutant]:
    """``count`` seeded variants of the shipped launch configs.

    Args:
        seed: Seed of the choice of files, keys and mutations.
        count: Number of variants.
        self_path: The name the variant will be saved under (for self-references).
    """
    rng = random.Random(seed)
    bases = [base_document(p) for p in shipped_configs()]
    out: list[Mutant] = []
    while len(out) < count:
        data = rng.choice(bases)
        kind = str(data.get("kind"))
        leaves = [(p, v) for p, v in _leaves(data) if not _nested_reference(p)]
        numbers = [(p, v) for p, v in leaves if _is_number(v)]
        path, value = rng.choice(leaves)
        operator = rng.randrange(24)
        if operator == 0 and numbers:
            path, _ = rng.choice(numbers)
            bad = rng.choice([math.nan, math.inf, -math.inf])
            out.append(Mutant(f"{kind}: {bad} at {_show(path)}", _dump(_set(data, path, bad)), True))
        elif operator == 1 and numbers:
            path, _ = rng.choice(numbers)
            out.append(Mutant(f"{kind}: text at {_show(path)}", _dump(_set(data, path, "not-a-number")), True))
        elif operator == 2:
            containers = [(p, c) for p, c in _containers(data) if isinstance(c, dict)]
            where, _ = rng.choice(containers)
            out.append(
                Mutant(
                    f"{kind}: unknown key in {_show(where)}",
                    _dump(_set(data, (*where, "zz_unknown_key"), 1)) if where else _dump({**data, "zz_unknown_key": 1}),
                    True,
                )
            )
        elif operator == 3:
            choices = [(p, v) for p, v in leaves if p and p[-1] in CHOICE_KEYS and isinstance(v, str)]
            if choices:
                path, _ = rng.choice(choices)
                out.append(
                    Mutant(f"{kind}: unknown choice at {_show(path)}", _dump(_set(data, path, "no_such_choice")), True)
                )
        elif operator == 4:
            key = rng.choice(list(data))
            text = _dump(data).decode() + f"{key}: {yaml.safe_dump(data[key], default_flow_style=True).strip()}\n"
            out.append(Mutant(f"{kind}: duplicate top-level key {key}", text.encode(), True))
        elif operator == 5:
            seeds = [(p, v) for p, v in leaves if p and p[-1] == "seed"]
            if seeds:
                path, _ = rng.choice(seeds)
                out.append(
                    Mutant(
                        f"{kind}: negative seed at {_show(path)}", _dump(_set(data, path, -rng.randint(1, 1000))), True
                    )
                )
        elif operator == 6:
            whole = rng.choice(["binary", "latin-1", "nesting", "list", "self"])
            if whole == "binary":
                content = _dump(data)[:40] + b"\x00\x01\x02" + _dump(data)[40:]
            elif whole == "latin-1":
                content = _dump({**data, "name": "caf\u00e9 \u00e6\u00f8\u00e5"}).decode().encode("latin-1")
            elif whole == "nesting":
                content = f"kind: {kind}\nname: deep\nextra: {'[' * 3000}{']' * 3000}\n".encode()
            elif whole == "list":
                content = _dump([data])
            else:
                nested = {"scenario": "vehicle", "mission": "scenario"}.get(kind)
                if nested is None:
                    continue
                content = _dump({**data, nested: self_path})
            out.append(Mutant(f"{kind}: {whole} file", content, True))
        elif operator in (7, 8) and numbers:
            path, _ = rng.choice(numbers)
            replacement = rng.choice([0, -1, -1.0e9, 1.0e9, 1.0e-9, 1.0e300])
            out.append(Mutant(f"{kind}: {replacement} at {_show(path)}", _dump(_set(data, path, replacement)), False))
        elif operator == 9:
            out.append(
                Mutant(f"{kind}: null at {_show(path)}", _dump(_set(data, path, None)) if path else b"null\n", False)
            )
        elif operator == 10:
            filled = [(p, c) for p, c in _containers(data) if p and isinstance(c, (dict, list)) and c]
            where, container = rng.choice(filled)
            if isinstance(container, dict):
                key = rng.choice(list(container))
                trimmed: Any = {k: v for k, v in container.items() if k != key}
                label = f"{kind}: {key} deleted from {_show(where)}"
            else:
                trimmed = container[: rng.randrange(len(container))]
                label = f"{kind}: {_show(where)} shortened to {len(trimmed)}"
            out.append(Mutant(label, _dump(_set(data, where, trimmed)), False))
        elif operator == 11:
            dumped = _dump(data)
            cut = rng.randrange(1, len(dumped))
            out.append(Mutant(f"{kind}: cut after byte {cut}", dumped[:cut], False))
        elif operator == 12:
            other = rng.choice([{}, [], "", [1, 2], {"a": 1}, True, "x" * 10_000])
            out.append(
                Mutant(
                    f"{kind}: {type(other).__name__} at {_show(path)}",
                    _dump(_set(data, path, other)) if path else _dump(other),
                    False,
                )
            )
        elif operator == 13 and numbers:
            path, value = rng.choice(numbers)
            out.append(
                Mutant(
                    f"{kind}: {_show(path)} scaled",
                    _dump(_set(data, path, value * rng.choice([-1, 10, 1000, 0.001]))),
                    False,
                )
            )
        elif operator == 14:
            references = [(p, v) for p, v in _leaves(data) if _nested_reference(p) and isinstance(v, str)]
            if references:
                path, _ = rng.choice(references)
                reference = rng.choice(
                    ["/dev/zero", "/nonexistent/file.yaml", "~nosuchuser/x.yaml", "a\u0000b", "/", 5, None]
                )
                # a fleet vehicle without a file (null) uses the scenario's vehicle
                out.append(
                    Mutant(
                        f"{kind}: {reference!r} as {_show(path)}",
                        _dump(_set(data, path, reference)),
                        reference is not None,
                    )
                )
        elif operator == 15:
            out.append(
                Mutant(
                    f"{kind}: kind {value!r}", _dump({**data, "kind": rng.choice([[kind], 5, "rover", {"a": 1}])}), True
                )
            )
        else:
            mutant = _cross_field(rng, data, kind)
            if mutant is not None:
                out.append(mutant)
    return out


BAD_TIMELINES: tuple[tuple[str, bytes], ...] = (
    ("unknown action", b"- {t: 1.0, action: jump}\n"),
    ("negative time", b"- {t: -3.0, action: hold}\n"),
    ("nan time", b"- {t: .nan, action: hold}\n"),
    ("infinite time", b"- {t: .inf, action: finish}\n"),
    ("text time", b"- {t: soon, action: hold}\n"),
    ("boolean time", b"- {t: true, action: hold}\n"),
    ("unknown key", b"- {t: 1.0, action: hold, speed: 3}\n"),
    ("select without target", b"- {t: 1.0, action: select}\n"),
    ("negative rank", b"- {t: 1.0, action: select, rank: -1}\n"),
    ("text rank", b"- {t: 1.0, action: select, rank: best}\n"),
    ("short goal", b"- {t: 1.0, action: inject, goal: [1, 2]}\n"),
    ("nan goal", b"- {t: 1.0, action: inject, goal: [1, 2, .nan, 0]}\n"),
    ("mapping goal", b"- {t: 1.0, action: inject, goal: {x: 1}}\n"),
    ("entry not a mapping", b"- hold\n"),
    ("not a list", b"commands: 5\n"),
    ("not YAML", b"- {t: 1.0, action: [\n"),
    ("binary", b"\x00\x01\x02"),
    ("not UTF-8", b"- {t: 1.0, action: hold, operator: caf\xe9}\n"),
)
"""Operator timelines every correct loader rejects, by what is wrong with them."""
GOOD_TIMELINE = b"- {t: 30.0, action: select, rank: 0}\n- {t: 5.0, action: hold}\n- {t: 12.0, action: resume}\n"
"""A valid timeline (out of order, which is allowed: it is sorted on loading)."""


def _deep_set(data: dict[str, Any], path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    """``_set`` that creates missing mappings on the way."""
    result = copy.deepcopy(data)
    node: Any = result
    for part in path[:-1]:
        if isinstance(node, dict) and not isinstance(node.get(part), (dict, list)):
            node[part] = {}
        node = node[part]
    node[path[-1]] = value
    return result


def _point_inside(rng: random.Random, data: dict[str, Any]) -> tuple[int, list[float]] | None:
    """A point inside one of a scenario's structures, inside its bounds and above its seabed."""
    import numpy as np

    from merrow.sim.structure_geometry import structure_contains, structure_extent

    scenario = _scenario(data)
    if scenario is None:
        return None
    low = np.maximum(scenario.bounds.min, -1e6)
    high = np.minimum(scenario.bounds.max, (np.inf, np.inf, scenario.water.depth - 1e-3))
    sampler = np.random.default_rng(rng.randrange(2**32))
    for index in rng.sample(range(len(scenario.structures)), len(scenario.structures)):
        structure = scenario.structures[index]
        s_low, s_high = structure_extent(structure)
        box_low, box_high = np.maximum(low, s_low), np.minimum(high, s_high)
        if np.any(box_high <= box_low):
            continue
        points = sampler.uniform(box_low, box_high, size=(2000, 3))
        inside = np.flatnonzero(structure_contains(structure, points))
        if len(inside):
            return index, [round(float(v), 6) for v in points[inside[0]]]
    return None


def _scenario(data: dict[str, Any]) -> Any:
    """The validated scenario of a scenario document, or a mission document's (None if it does not load)."""
    from merrow.config.loader import load_config

    path = data.get("scenario") if data.get("kind") == "mission" else None
    try:
        if isinstance(path, str):
            return load_config(path, "scenario")
        return _scenario_cache(_dump(data))
    except Exception:  # the shipped files load; anything else is not a base to mutate
        return None


_SCENARIOS: dict[bytes, Any] = {}


def _scenario_cache(content: bytes) -> Any:
    import tempfile

    from merrow.config.loader import load_config

    if content not in _SCENARIOS:
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "scenario.yaml"
            path.write_bytes(content)
            _SCENARIOS[content] = load_config(path, "scenario")
    return _SCENARIOS[content]


def _cross_field(rng: random.Random, data: dict[str, Any], kind: str) -> Mutant | None:
    """A variant that is wrong only across fields, or in what it would allocate (all must be rejected)."""
    case = rng.choice(["inside", "outside", "same_start", "camera", "rays", "resolution", "thruster", "timeline"])
    if case == "inside" and kind == "scenario":
        found = _point_inside(rng, data)
        if found is None:
            return None
        index, point = found
        return Mutant(
            f"scenario: initial_pose inside structures[{index}]",
            _dump(_deep_set(data, ("initial_pose", "position"), point)),
            True,
        )
    if case == "inside" and kind == "mission" and isinstance(data.get("fleet"), dict):
        found = _point_inside(rng, data)
        if found is None:
            return None
        index, point = found
        vehicle = rng.randrange(len(data["fleet"]["vehicles"]))
        return Mutant(
            f"mission: fleet.vehicles[{vehicle}] starts inside structures[{index}]",
            _dump(_deep_set(data, ("fleet", "vehicles", vehicle, "initial_pose", "position"), point)),
            True,
        )
    if case == "outside" and kind == "scenario":
        index = rng.randrange(len(data["structures"]))
        structure = data["structures"][index]
        key = ("pose", "position") if structure.get("type") == "mesh" else ("position",)
        position = list((structure["pose"] if key[0] == "pose" else structure)["position"])
        position[rng.randrange(2)] += rng.choice([-1, 1]) * rng.choice([500.0, 1.0e4])
        return Mutant(
            f"scenario: structures[{index}] moved outside the bounds",
            _dump(_deep_set(data, ("structures", index, *key), position)),
            True,
        )
    if (
        case == "same_start"
        and kind == "mission"
        and isinstance(data.get("fleet"), dict)
        and len(data["fleet"]["vehicles"]) >= 2
    ):
        a, b = rng.sample(range(len(data["fleet"]["vehicles"])), 2)
        pose = copy.deepcopy(data["fleet"]["vehicles"][a]["initial_pose"])
        return Mutant(
            f"mission: fleet.vehicles[{a}] and [{b}] at the same start",
            _dump(_deep_set(data, ("fleet", "vehicles", b, "initial_pose"), pose)),
            True,
        )
    if case == "camera" and kind == "scenario":
        side = rng.choice([20_000, 50_000, 1_000_000])
        changed = _deep_set(
            _deep_set(data, ("sensors", "depth_camera", "width"), side), ("sensors", "depth_camera", "height"), side
        )
        return Mutant(f"scenario: {side} x {side} camera", _dump(changed), True)
    if case == "rays" and kind == "mission":
        side = rng.choice([100_000, 1_000_000])
        changed = _deep_set(
            _deep_set(data, ("autonomy", "sensor", "columns"), side), ("autonomy", "sensor", "rows"), side
        )
        return Mutant(f"mission: {side} x {side} sensor rays", _dump(changed), True)
    if case == "resolution" and kind == "mission":
        resolution = rng.choice([1e-4, 1e-5, 1e-9])
        return Mutant(
            f"mission: mapping.resolution {resolution}",
            _dump(_deep_set(data, ("mapping", "resolution"), resolution)),
            True,
        )
    if case == "thruster" and kind == "vehicle":
        thrusters = data["thrusters"]
        vertical = [copy.deepcopy(t) for t in thrusters if abs(t["direction"][2]) > 0.9] or [
            copy.deepcopy(thrusters[0])
        ]
        keep = vertical[: rng.choice([1, len(vertical)])]
        for thruster in keep:
            thruster["direction"] = [0.0, 0.0, 1.0]
        return Mutant(f"vehicle: only {len(keep)} vertical thruster(s)", _dump({**data, "thrusters": keep}), True)
    if case == "timeline" and kind == "mission":
        label, content = rng.choice(BAD_TIMELINES)
        changed = {**data, "operator": {"type": "scripted", "timeline": "timeline.yaml"}}
        return Mutant(f"mission: operator timeline with {label}", _dump(changed), True, (("timeline.yaml", content),))
    return None
