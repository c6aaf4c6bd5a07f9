"""A short fleet run compared with its stored expectation, so any change in fleet behaviour is seen.

The run (two vehicles on the small pile, shared map, PD + truth, 60 s) is deterministic
for its seeds: every goal each vehicle flies, the fleet's coverage and the closest
approach are compared with ``tests/expectations/fleet_small_pile.json``. A change that
moves them fails here with the first differences; when the change is meant, rewrite the
file with ``MERROW_WRITE_EXPECTATIONS=1 python -m pytest tests/test_fleet_expectation.py``
and commit it with the change.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import pytest

from merrow.config import load_mission
from merrow.fleet import FleetRunner
from tests.fleet_cases import FLEET, small_pile_mission

EXPECTATION = Path(__file__).parent / "expectations" / "fleet_small_pile.json"
POSITION_TOLERANCE = 1e-3  # m: goals agree to the millimetre
FRACTION_TOLERANCE = 1e-9


def _observed(tmp_path: Path) -> dict[str, Any]:
    path = small_pile_mission(tmp_path, time_limit=60.0, fleet=FLEET)
    fleet = FleetRunner(load_mission(path))
    metrics = fleet.run()
    return {
        "coverage_final": metrics["coverage_final"],
        "collisions": metrics["collisions"],
        "vehicle_contacts": metrics["vehicle_contacts"],
        "min_separation_m": metrics["min_separation_m"],
        "vehicles": {
            name: {
                "goals": [
                    {"t": t, "origin": origin, "goal": [round(float(v), 4) for v in goal]}
                    for t, goal, origin in runner.engine.state.goals
                ],
                "path_length_m": metrics["vehicles"][name]["path_length_m"],
                "goals_refused": metrics["vehicles"][name]["goals_refused"],
            }
            for name, runner in fleet.runners.items()
        },
    }


def _differences(expected: Any, observed: Any, where: str = "") -> list[str]:
    """Where ``observed`` departs from ``expected`` (numbers within the tolerances agree)."""
    if isinstance(expected, dict) and isinstance(observed, dict):
        out: list[str] = []
        for key in sorted(set(expected) | set(observed)):
            if key not in observed or key not in expected:
                out.append(f"{where}.{key}: only in the {'expectation' if key in expected else 'run'}")
            else:
                out += _differences(expected[key], observed[key], f"{where}.{key}")
        return out
    if isinstance(expected, list) and isinstance(observed, list):
        out = (
            [f"{where}: {len(expected)} entries expected, {len(observed)} now"]
            if len(expected) != len(observed)
            else []
        )
        for i, (e, o) in enumerate(zip(expected, observed, strict=False)):
            out += _differences(e, o, f"{where}[{i}]")
        return out
    if isinstance(expected, float | int) and isinstance(observed, float | int) and not isinstance(expected, bool):
        tolerance = POSITION_TOLERANCE if ".goal" in where or where.endswith("_m") else FRACTION_TOLERANCE
        return (
            []
            if math.isclose(expected, observed, rel_tol=0.0, abs_tol=tolerance)
            else [f"{where}: {expected} expected, {observed} now"]
        )
    return [] if expected == observed else [f"{where}: {expected!r} expected, {observed!r} now"]


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_short_fleet_run_flies_the_stored_goals(tmp_path: Path) -> None:
    observed = _observed(tmp_path)
    if os.environ.get("MERROW_WRITE_EXPECTATIONS") == "1":
        EXPECTATION.write_text(json.dumps(observed, indent=1) + "\n")
    expected = json.loads(EXPECTATION.read_text())
    differences = _differences(expected, observed)
    assert not differences, (
        f"the fleet run departs from {EXPECTATION.name} in {len(differences)} places, first:\n  "
        + "\n  ".join(differences[:10])
        + "\nif the change is meant: MERROW_WRITE_EXPECTATIONS=1 python -m pytest tests/test_fleet_expectation.py"
    )
    assert observed["vehicles"]["west"]["goals"] and observed["vehicles"]["east"]["goals"]


def test_the_comparison_sees_a_moved_goal_and_a_missing_one() -> None:
    expected = {"coverage_final": 0.5, "vehicles": {"a": {"goals": [{"goal": [1.0, 2.0]}, {"goal": [3.0, 4.0]}]}}}
    same = {"coverage_final": 0.5, "vehicles": {"a": {"goals": [{"goal": [1.0, 2.0004]}, {"goal": [3.0, 4.0]}]}}}
    moved = {"coverage_final": 0.5, "vehicles": {"a": {"goals": [{"goal": [1.0, 2.01]}]}}}
    assert _differences(expected, same) == []
    assert _differences(expected, moved) == [
        ".vehicles.a.goals: 2 entries expected, 1 now",
        ".vehicles.a.goals[0].goal[1]: 2.0 expected, 2.01 now",
    ]
    assert _differences(expected, {**same, "coverage_final": 0.51}) == [".coverage_final: 0.5 expected, 0.51 now"]
