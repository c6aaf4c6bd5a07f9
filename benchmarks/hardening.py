"""Hardening benchmark: merrow's own fuzzing of everything a user or a file can hand it.

Generates seeded cases and feeds each to the code that reads it:

* mutated launch configs (:mod:`merrow.config.mutations`, including the cross-field and
  resource cases) through the loader;
* random ``--set`` overrides on the default mission;
* corrupt map files (byte flips, cuts, trailing data, header edits of a small real
  ``.bt`` and ``.ot``) through :func:`merrow.mapping.octomap_io.read_octree`;
* operator timelines (known-bad ones and random entries) through
  :meth:`merrow.planner.operators.ScriptedOperator.from_file`;

then runs a seeded sample of the ACCEPTED mission variants for a few simulated
seconds each, in-process. A case passes when it is accepted or rejected with the
reader's own error (``ConfigError``, ``MapFileError``, ``ValueError``); anything else
is a traceback. A must-reject case that is accepted counts as accepted-invalid.

Then, unless ``--inputs-only``: a short mission stopped with SIGINT, SIGTERM and SIGKILL
at a seeded random time, and which of its outputs are readable afterwards (after
``merrow recover``; ``signals_check.py``), and the raw-websocket and headless-browser
attacks on a live console from other origins (``console_attack.py``).

Prints one JSON object::

    python benchmarks/hardening.py [--cases 1200] [--seed 0] [--runtime-cases 24] [--runtime-seconds 3] [--inputs-only]
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import math
import random
import re
import shutil
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from merrow.config import ConfigError, default_mission_path, load_config, load_mission
from merrow.config.mutations import BAD_TIMELINES, Mutant, base_document, mutants
from merrow.config.overrides import config_data
from merrow.mapping.octomap_io import MapFileError, read_octree

MAP_RESOLUTION = 0.2


class CaseTimeoutError(Exception):
    """A run-time case took longer than its wall-clock limit."""


@contextlib.contextmanager
def wall_limit(seconds: float) -> Iterator[None]:
    """Raise :class:`CaseTimeoutError` in the main thread after ``seconds`` of wall time."""

    def expire(signum: int, frame: Any) -> None:
        raise CaseTimeoutError(f"longer than {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


class Tally:
    """Counts of outcomes per category, and the first few tracebacks."""

    def __init__(self) -> None:
        self.cases = 0
        self.tracebacks = 0
        self.accepted_invalid = 0
        self.categories: collections.Counter[str] = collections.Counter()
        self.outcomes: collections.Counter[str] = collections.Counter()
        self.examples: list[str] = []

    def run(
        self, category: str, must_reject: bool, attempt: Callable[[], Any], expected: tuple[type[BaseException], ...]
    ) -> str:
        self.cases += 1
        self.categories[category] += 1
        try:
            attempt()
            outcome = "accepted"
        except expected:
            outcome = "rejected"
        except Exception as exc:  # the point of the benchmark: count, keep an example, go on
            outcome = "traceback"
            self.tracebacks += 1
            if len(self.examples) < 10:
                self.examples.append(f"{category}: {type(exc).__name__}: {exc}"[:300])
        if outcome == "accepted" and must_reject:
            self.accepted_invalid += 1
            if len(self.examples) < 10:
                self.examples.append(f"{category}: accepted an invalid case")
        self.outcomes[f"{category.split(':')[0]}:{outcome}"] += 1
        return outcome


def config_category(mutant: Mutant) -> str:
    """A short category for a mutant, e.g. ``config:non-finite`` or ``config:start inside structure``."""
    name = mutant.name.split(": ", 1)[1]
    rules = (
        (r"^(nan|inf|-inf) at", "non-finite"),
        (r"^text at", "text for a number"),
        (r"^unknown key", "unknown key"),
        (r"^unknown choice", "unknown choice"),
        (r"^duplicate", "duplicate key"),
        (r"^negative seed", "negative seed"),
        (r"^(binary|latin-1|nesting|list|self) file", "whole file"),
        (r"inside structures", "start inside structure"),
        (r"outside the bounds", "structure outside bounds"),
        (r"same start", "fleet same start"),
        (r"camera$", "huge camera"),
        (r"sensor rays$", "huge sensor rays"),
        (r"^mapping.resolution", "tiny map resolution"),
        (r"vertical thruster", "vertical thrusters only"),
        (r"operator timeline", "bad operator timeline"),
        (r"^kind ", "bad kind"),
        (r" as ", "bad nested path"),
        (r"^null at", "null value"),
        (r"deleted from|shortened to", "key deleted or list shortened"),
        (r"^cut after", "cut-off file"),
        (r"scaled$|^-?[0-9.e+]+ at", "number changed"),
    )
    for pattern, category in rules:
        if re.search(pattern, name):
            return f"config:{category}"
    return "config:other value"


def config_cases(tally: Tally, folder: Path, seed: int, count: int) -> list[Mutant]:
    """Load ``count`` mutated configs; returns the accepted mission variants."""
    path = folder / "config.yaml"
    accepted: list[Mutant] = []
    for mutant in mutants(seed, count, self_path=str(path)):
        mutant.write(path)
        outcome = tally.run(config_category(mutant), mutant.must_reject, lambda: load_config(path), (ConfigError,))
        if outcome == "accepted" and mutant.name.startswith(("mission", "scenario", "vehicle")):
            accepted.append(mutant)
    return accepted


def _override_keys() -> list[str]:
    data = config_data(load_mission(default_mission_path()))
    keys: list[str] = []

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                walk(value, f"{prefix}.{key}" if prefix else str(key))
        elif isinstance(node, list):
            for index, value in enumerate(node):
                walk(value, f"{prefix}.{index}")
        else:
            keys.append(prefix)

    walk(data, "")
    return keys


def override_cases(tally: Tally, seed: int, count: int) -> None:
    """Random ``--set`` overrides on the default mission: NaN and infinity must be rejected."""
    rng = random.Random(seed + 1)
    keys = _override_keys()
    values = [
        "0",
        "-1",
        "1e9",
        "1e-9",
        "1e300",
        "true",
        "null",
        "[]",
        "{}",
        "[1, 2, 3]",
        "text",
        "",
        "'5'",
        "[",
        "{a: 1}",
        "0x10",
        "~nosuchuser/x",
    ]
    non_finite = [".nan", ".inf", "-.inf", "nan", "NaN"]
    for _ in range(count):
        key = rng.choice(keys)
        if rng.random() < 0.15:
            key = rng.choice(
                [key + ".zz", "zz_unknown", key.rsplit(".", 1)[0], "", ".", key + "..", "\x00", "vehicle.mass.x"]
            )
        bad = rng.random() < 0.25
        value = rng.choice(non_finite if bad else values)
        number_key = isinstance(_value_at(key), (int, float)) and not isinstance(_value_at(key), bool)
        text = f"{key}={value}" if rng.random() > 0.05 else key
        tally.run(
            "override",
            bad and number_key and "=" in text and value != "nan" and value != "NaN",
            lambda text=text: load_mission(default_mission_path(), [text]),
            (ConfigError,),
        )


_DEFAULTS: dict[str, Any] = {}


def _value_at(key: str) -> Any:
    if not _DEFAULTS:
        _DEFAULTS["data"] = config_data(load_mission(default_mission_path()))
    node: Any = _DEFAULTS["data"]
    for part in key.split("."):
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        else:
            return None
    return node


def small_maps(folder: Path) -> dict[str, bytes]:
    """A small real map saved as ``.bt`` and ``.ot``."""
    from merrow.mapping.occupancy import MapSettings, OccupancyMap

    occupancy = OccupancyMap(
        MapSettings(resolution=MAP_RESOLUTION, bounds_min=(-4.0, -4.0, 0.0), bounds_max=(4.0, 4.0, 8.0))
    )
    rng = np.random.default_rng(0)
    occupancy.insert_point_cloud(rng.uniform([1.0, -2.0, 2.0], [3.0, 2.0, 6.0], (300, 3)), [-3.0, 0.0, 4.0])
    out = {}
    for suffix in (".bt", ".ot"):
        path = folder / f"small{suffix}"
        occupancy.save(path)
        out[suffix] = path.read_bytes()
    return out


def map_variants(rng: random.Random, suffix: str, blob: bytes) -> tuple[str, bytes, bool]:
    """One corrupt variant of a map file: ``(category, bytes, must_reject)``."""
    data_at = blob.find(b"\ndata\n") + 6
    kind = rng.choice(["flip", "flip", "flip", "cut", "trailing", "res", "size", "header", "value"])
    if kind == "flip":
        changed = bytearray(blob)
        for _ in range(rng.choice([1, 1, 2, 8])):
            changed[rng.randrange(len(changed))] ^= 1 << rng.randrange(8)
        return "map:byte flips", bytes(changed), False
    if kind == "cut":
        return "map:cut off", blob[: rng.randrange(len(blob))], True
    if kind == "trailing":
        return "map:trailing data", blob + bytes(rng.randrange(256) for _ in range(rng.choice([1, 2, 7, 100]))), True
    if kind == "res":
        value = rng.choice([b"nan", b"inf", b"-0.2", b"0", b"0.1", b"abc", b"1e999"])
        return "map:bad res", re.sub(rb"\nres [^\n]*\n", b"\nres " + value + b"\n", blob, count=1), True
    if kind == "size":
        size = int(re.search(rb"\nsize (\d+)\n", blob).group(1))  # type: ignore[union-attr]
        value = rng.choice([size + 1, max(size - 1, 0), 0, size * 2, 10**12, -1])
        return "map:bad size", re.sub(rb"\nsize \d+\n", b"\nsize %d\n" % value, blob, count=1), value != size
    if kind == "header":
        return (
            "map:bad header",
            rng.choice(
                [
                    b"",
                    b"\x00" * 64,
                    b"# Octomap OcTree file\n",
                    blob[: data_at - 6],
                    b"# Octomap OcTree binary file\nid ColorOcTree\nres 0.2\nsize 1\ndata\n" + blob[data_at:],
                ]
            ),
            True,
        )
    if suffix == ".bt":
        return "map:trailing data", blob + blob[data_at:], True
    nodes = (len(blob) - data_at) // 5
    changed = bytearray(blob)
    node = rng.randrange(nodes)
    changed[data_at + 5 * node : data_at + 5 * node + 4] = np.float32(
        rng.choice([np.nan, np.inf, 1e30, -50.0, 40.0])
    ).tobytes()
    return "map:bad log-odds", bytes(changed), True


def map_cases(tally: Tally, folder: Path, seed: int, count: int) -> None:
    rng = random.Random(seed + 2)
    blobs = small_maps(folder)
    clamping = (math.log(0.1192 / 0.8808), math.log(0.971 / 0.029))
    for index in range(count):
        suffix = rng.choice([".bt", ".ot"])
        category, content, must_reject = map_variants(rng, suffix, blobs[suffix])
        path = folder / f"case{index % 4}{suffix}"
        path.write_bytes(content)
        tally.run(category, must_reject, lambda path=path: read_octree(path, MAP_RESOLUTION, clamping), (MapFileError,))
    tally.run("map:device", True, lambda: read_octree("/dev/zero", MAP_RESOLUTION), (MapFileError,))


def timeline_cases(tally: Tally, folder: Path, seed: int, count: int) -> None:
    from merrow.planner.operators import ScriptedOperator

    rng = random.Random(seed + 3)
    path = folder / "timeline.yaml"
    pool: list[Any] = [
        0,
        1.5,
        -1,
        1e300,
        math.nan,
        math.inf,
        "x",
        None,
        True,
        [1, 2, 3, 4],
        [1, 2],
        {"a": 1},
        "select",
        "hold",
        "inject",
        "resume",
        "finish",
        "jump",
    ]
    keys = ["t", "action", "id", "rank", "goal", "operator", "zz"]
    for index in range(count):
        if index < len(BAD_TIMELINES):
            label, content = BAD_TIMELINES[index]
            path.write_bytes(content)
            tally.run("timeline:known bad", True, lambda: ScriptedOperator.from_file(path), (ValueError,))
            continue
        entries = [
            {rng.choice(keys): rng.choice(pool) for _ in range(rng.randrange(1, 5))} for _ in range(rng.randrange(0, 5))
        ]
        for entry in entries:
            if rng.random() < 0.6:
                entry["t"] = rng.choice([0.0, 3.0, 10.0, 2.5])
                entry["action"] = rng.choice(["hold", "resume", "finish", "select"])
        if rng.random() < 0.5:
            path.write_text(json.dumps(entries) if rng.random() < 0.2 else _yaml(entries))
        else:
            path.write_bytes(rng.randbytes(rng.randrange(0, 80)))
        tally.run("timeline:random", False, lambda: ScriptedOperator.from_file(path), (ValueError,))


def _yaml(data: Any) -> str:
    import yaml

    return yaml.safe_dump(data)


def runtime_cases(accepted: list[Mutant], folder: Path, seed: int, count: int, seconds: float) -> dict[str, Any]:
    """Run a seeded sample of the accepted variants for ``seconds`` simulated seconds each."""
    import yaml

    from merrow.mission import MissionRunner

    rng = random.Random(seed + 4)
    sample = rng.sample(accepted, min(count, len(accepted)))
    counts: collections.Counter[str] = collections.Counter()
    examples: list[str] = []
    default_scenario = base_document(default_mission_path())["scenario"]
    for index, mutant in enumerate(sample):
        case = folder / f"run{index}"
        case.mkdir()
        path = case / "variant.yaml"
        mutant.write(path)
        kind = mutant.name.split(":", 1)[0]
        if kind == "vehicle":
            scenario = base_document(Path(default_scenario)) | {"vehicle": str(path)}
            (case / "scenario.yaml").write_text(yaml.safe_dump(scenario))
            path = case / "mission.yaml"
            path.write_text(
                yaml.safe_dump(base_document(default_mission_path()) | {"scenario": str(case / "scenario.yaml")})
            )
        elif kind == "scenario":
            path_scenario = path
            path = case / "mission.yaml"
            path.write_text(yaml.safe_dump(base_document(default_mission_path()) | {"scenario": str(path_scenario)}))
        # the truth estimator: the EKF's wiring is being reworked on another branch
        overrides = [f"time_limit={seconds}", "control.estimator=truth"]
        try:
            config = load_mission(path, overrides)
        except ConfigError:
            counts["rejected_with_overrides"] += 1
            continue
        if config.fleet is not None:
            config = _without_fleet(path, overrides)
        started = time.perf_counter()
        try:
            with wall_limit(120.0):
                runner = MissionRunner(config)
                runner.setup()
                while not runner.done:
                    runner.step()
            counts["completed"] += 1
        except CaseTimeoutError:
            counts["timeouts"] += 1
        except ValueError as exc:  # the CLI reports these as one line (exit 2)
            counts["refused_at_setup"] += 1
            examples.append(f"{mutant.name}: ValueError: {exc}"[:300])
        except Exception as exc:  # a crash with a traceback
            counts["tracebacks"] += 1
            examples.append(
                f"{mutant.name}: {type(exc).__name__}: {exc} | {traceback.format_exc().splitlines()[-3].strip()}"[:400]
            )
        counts[f"wall_ms_{index}"] = int(1000 * (time.perf_counter() - started))
    walls = [v for k, v in counts.items() if k.startswith("wall_ms_")]
    return {
        "runtime_cases": len(sample),
        "runtime_tracebacks": counts["tracebacks"],
        "runtime_completed": counts["completed"],
        "runtime_refused_at_setup": counts["refused_at_setup"],
        "runtime_timeouts": counts["timeouts"],
        "runtime_rejected_with_overrides": counts["rejected_with_overrides"],
        "runtime_simulated_s_each": seconds,
        "runtime_wall_s_max": round(max(walls, default=0) / 1000, 1),
        "runtime_examples": examples[:8],
    }


def _without_fleet(path: Path, overrides: list[str]) -> Any:
    """A fleet mission's first vehicle, run as a single-vehicle mission."""
    import dataclasses

    config = load_mission(path, overrides)
    first = config.fleet.vehicles[0]
    scenario = dataclasses.replace(
        config.scenario, initial_pose=first.initial_pose, vehicle=first.vehicle or config.scenario.vehicle
    )
    return dataclasses.replace(config, scenario=scenario, fleet=None)


def process_stages(seed: int) -> dict[str, object]:
    """Signals on a running mission and attacks on a live console (real processes, loopback only)."""
    import console_attack  # the sibling scripts of this folder
    import signals_check

    details = {name: signals_check.outputs_readable_after(name, seed) for name in ("SIGINT", "SIGTERM", "SIGKILL")}
    with contextlib.redirect_stdout(sys.stderr):  # viser prints its banner on stdout
        attack = console_attack.run(browser=shutil.which(console_attack.CHROMIUM) is not None)
    return {
        "signals_outputs_readable": {name: all(d[f] for f in signals_check.FILES) for name, d in details.items()},
        "signals_details": details,
        "console_cross_origin_commands_accepted": attack["console_cross_origin_commands_accepted"],
        "console_attacks": {k: v for k, v in attack.items() if k != "console_cross_origin_commands_accepted"},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--cases", type=int, default=1200, help="generated input cases (configs, overrides, maps, timelines)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--runtime-cases", type=int, default=24, help="accepted variants run in the simulator")
    parser.add_argument("--runtime-seconds", type=float, default=3.0, help="simulated seconds of each run")
    parser.add_argument("--inputs-only", action="store_true", help="skip the signal and console attack stages")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    tally = Tally()
    n_configs = int(args.cases * 0.6)
    n_overrides = int(args.cases * 0.15)
    n_maps = int(args.cases * 0.15)
    n_timelines = args.cases - n_configs - n_overrides - n_maps - 1  # one more: /dev/zero
    with tempfile.TemporaryDirectory(prefix="merrow-hardening-") as name:
        folder = Path(name)
        accepted = config_cases(tally, folder, args.seed, n_configs)
        t_configs = time.perf_counter()
        override_cases(tally, args.seed, n_overrides)
        map_cases(tally, folder, args.seed, n_maps)
        timeline_cases(tally, folder, args.seed, n_timelines)
        t_inputs = time.perf_counter()
        runtime = runtime_cases(accepted, folder, args.seed, args.runtime_cases, args.runtime_seconds)
    t_runtime = time.perf_counter()
    processes: dict[str, object] = {}
    if not args.inputs_only:
        processes = process_stages(args.seed)
    result = {
        "seed": args.seed,
        "fuzz_cases": tally.cases,
        "fuzz_tracebacks": tally.tracebacks,
        "fuzz_accepted_invalid": tally.accepted_invalid,
        **{k: v for k, v in runtime.items() if k != "runtime_examples"},
        **processes,
        "categories": dict(sorted(tally.categories.items())),
        "outcomes": dict(sorted(tally.outcomes.items())),
        "fuzz_examples": tally.examples,
        "runtime_examples": runtime["runtime_examples"],
        "wall_s": {
            "configs": round(t_configs - started, 1),
            "inputs": round(t_inputs - started, 1),
            "runtime": round(t_runtime - t_inputs, 1),
            "total": round(time.perf_counter() - started, 1),
        },
    }
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
