"""Small tuning files for the tests: short real flights along the harbour wall."""

from __future__ import annotations

from pathlib import Path

import yaml

SUITE = """kind: suite
name: {name}
defaults: {{controller: mpc, estimator: truth, vehicle: perturbed, settle_time: 1.0}}
cases:
  - name: wall_leg
    scenario: scenarios/harbour_wall.yaml
    start: [3.0, -0.8, 4.0, 180.0]
    waypoints: [[3.0, 0.8, 4.0, 180.0]]
    current: {{type: constant, velocity: [0.0, 0.2, 0.0]}}
    seeds: {seeds}
"""


def write_tuning(folder: Path, **changes: object) -> Path:
    """A tuning file of two MPC weights over a two-case training suite and a one-case held-out suite.

    ``changes`` replace top-level keys of the tuning file (``search=...``, ``constraints=...``).
    """
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "training.yaml").write_text(SUITE.format(name="training", seeds="[1, 2]"))
    (folder / "heldout.yaml").write_text(SUITE.format(name="heldout", seeds="[7]"))
    data: dict[str, object] = {
        "kind": "tuning",
        "name": "small",
        "vehicle": "vehicles/bluerov2_heavy.yaml",
        "training": "training.yaml",
        "heldout": "heldout.yaml",
        "parameters": [
            {
                "name": "position_weight_xy",
                "keys": ["mpc.position_weight.0", "mpc.position_weight.1"],
                "low": 50.0,
                "high": 5000.0,
                "scale": "log",
            },
            {"key": "mpc.thrust_weight", "low": 1.0e-5, "high": 1.0e-3, "scale": "log"},
        ],
        "objectives": [{"metric": "tracking_rms", "aggregate": "mean"}],
        "constraints": [{"metric": "failing_cases", "max": 0}],
        "search": {"trials": 3, "seed": 5, "batch": 2, "startup_trials": 2},
    }
    data.update(changes)
    path = folder / "tuning.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path
