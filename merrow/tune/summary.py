"""The outcome of a tuning run: the chosen trial, and the vehicle file's values against it on the held-out suite.

:class:`TuningSummary` is what ``merrow tune`` writes as ``summary.json`` and what its
report (:mod:`merrow.tune.report`) draws beside the study's own plots.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from merrow.tune.scores import CaseScore, SuiteScore

__all__ = ["SUMMARY_FILE", "HeldoutComparison", "TuningSummary", "ratio"]

SUMMARY_FILE = "summary.json"
"""The summary in the output folder."""


def ratio(tuned: float | None, default: float | None) -> float | None:
    """``tuned / default`` (below 1: the tuned values do better on a metric to minimise); None if undefined."""
    if tuned is None or default is None or default == 0:
        return None
    return tuned / default


@dataclass(frozen=True)
class HeldoutComparison:
    """The held-out suite flown with the vehicle file's own values and with the chosen trial's.

    Attributes:
        default: The scores with the vehicle file as it is.
        tuned: The scores with the chosen trial's values.
        default_folder: The ``merrow check`` output folder of the default run
            (``cases/<case_id>/series.npz``, :data:`merrow.check.case.SERIES_KEYS`).
        tuned_folder: The same for the tuned run.
    """

    default: SuiteScore
    tuned: SuiteScore
    default_folder: Path
    tuned_folder: Path


@dataclass(frozen=True)
class TuningSummary:
    """What a tuning run found.

    Attributes:
        name: The study's name.
        storage: The study's storage URL (the SQLite file in the output folder by default).
        objective_labels: One label per objective (``mean tracking_rms``).
        directions: ``minimize`` or ``maximize`` per objective.
        constraint_labels: One label per constraint (``max collisions <= 0``).
        parameter_labels: The searched parameters' names.
        trials_complete: Trials that flew every training case (feasible or not).
        trials_pruned: Trials stopped at a constraint known missed.
        trials_failed: Trials whose run broke (a crash) or was interrupted.
        trial: Number of the chosen trial.
        params: The chosen trial's values by parameter name.
        defaults: The vehicle file's own values by parameter name (the first key's).
        training_default: The objectives of the vehicle file's values on the training
            suite (its baseline trial), None without one.
        training_tuned: The chosen trial's objectives on the training suite.
        heldout: The held-out comparison.
        improvement: ``tuned / default`` per objective on the held-out suite.
        seed: The search seed.
        version: The merrow version that ran the study.
    """

    name: str
    storage: str
    objective_labels: tuple[str, ...]
    directions: tuple[str, ...]
    constraint_labels: tuple[str, ...]
    parameter_labels: tuple[str, ...]
    trials_complete: int
    trials_pruned: int
    trials_failed: int
    trial: int
    params: dict[str, float]
    defaults: dict[str, float]
    training_default: tuple[float | None, ...] | None
    training_tuned: tuple[float | None, ...]
    heldout: HeldoutComparison
    improvement: tuple[float | None, ...]
    seed: int
    version: str

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready mapping."""
        data = asdict(self)
        data["heldout"]["default_folder"] = str(self.heldout.default_folder)
        data["heldout"]["tuned_folder"] = str(self.heldout.tuned_folder)
        return data

    def write(self, out: Path) -> Path:
        """Write ``summary.json`` into ``out``."""
        from merrow.sim.run_files import atomic_write

        path = Path(out) / SUMMARY_FILE
        text = json.dumps(self.to_json(), indent=1, default=str) + "\n"
        atomic_write(path, lambda handle: handle.write(text.encode()))
        return path

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TuningSummary:
        """The summary back from :meth:`to_json`."""

        def suite(item: dict[str, Any]) -> SuiteScore:
            return SuiteScore(
                cases=tuple(CaseScore.from_json(case) for case in item["cases"]),
                objectives=tuple(item["objectives"]),
                constraints=tuple(item["constraints"]),
                pruned_by=item.get("pruned_by"),
            )

        fields = dict(data)
        held = data["heldout"]
        fields["heldout"] = HeldoutComparison(
            default=suite(held["default"]),
            tuned=suite(held["tuned"]),
            default_folder=Path(held["default_folder"]),
            tuned_folder=Path(held["tuned_folder"]),
        )
        for name in ("objective_labels", "directions", "constraint_labels", "parameter_labels", "training_tuned"):
            fields[name] = tuple(data[name])
        fields["improvement"] = tuple(data["improvement"])
        if data.get("training_default") is not None:
            fields["training_default"] = tuple(data["training_default"])
        return cls(**fields)
