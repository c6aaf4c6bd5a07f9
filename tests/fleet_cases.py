"""The small-pile mission file of the mission, fleet and replay tests, and the two-vehicle fleet they fly."""

from __future__ import annotations

from pathlib import Path

import yaml

from merrow.launch_configs import LAUNCH_CONFIGS_DIR

SMALL_PILE = LAUNCH_CONFIGS_DIR / "scenarios" / "small_pile.yaml"
"""The small pile: a structure a short mission covers."""

FLEET = {
    "shared_map": True,
    "separation_margin": 0.8,
    "claim_radius": 3.0,
    "vehicles": [
        {"name": "west", "initial_pose": {"position": [-4.0, 0.0, 8.5], "rpy_deg": [0.0, 0.0, 0.0]}},
        {
            "name": "east",
            "initial_pose": {"position": [4.0, 0.5, 8.5], "rpy_deg": [0.0, 0.0, 180.0]},
            "vehicle": "vehicles/bluerov2_heavy.yaml",
        },
    ],
}
"""West and east of the pile, facing it; east names its vehicle file (the scenario's own)."""


def small_pile_mission(tmp_path: Path, **mission: object) -> Path:
    """A PD + truth mission file on the small pile in ``tmp_path``; ``mission`` adds or replaces keys (``fleet``)."""
    data = {
        "kind": "mission",
        "name": "small_pile",
        "scenario": str(SMALL_PILE),
        "control": {"controller": "pd", "estimator": "truth"},
    } | mission
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(data))
    return path
