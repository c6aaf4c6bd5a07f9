"""After the search: choose a trial, fly the held-out suite with it and with the vehicle file's own values.

The chosen trial is, among the complete trials that meet every constraint, the best one
(one objective) or the knee of the Pareto front (several: the smallest sum of the
objectives each scaled to 0..1 over the front); ``--trial N`` chooses another. The
held-out suite runs as ``merrow check`` runs it (:func:`merrow.check.execute.run_suite`:
stored results are reused), into ``OUT/heldout/default/`` and ``OUT/heldout/tuned/``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.trial import FrozenTrial, TrialState

from merrow.check.execute import Progress, case_folder, run_suite
from merrow.tune.scores import SuiteScore, case_score, suite_score
from merrow.tune.setup import Tuning
from merrow.tune.summary import HeldoutComparison, TuningSummary, ratio

__all__ = ["ChoiceError", "choose_trial", "compare_heldout", "feasible_trials", "summarise"]


class ChoiceError(ValueError):
    """No trial can be chosen (none feasible, or ``--trial`` names one that is not)."""


def _feasible(trial: FrozenTrial) -> bool:
    return trial.state == TrialState.COMPLETE and all(value <= 0 for value in trial.constraints.values())


def feasible_trials(study: optuna.Study) -> list[FrozenTrial]:
    """Complete trials that meet every constraint, in trial order."""
    return [trial for trial in study.get_trials(deepcopy=False) if _feasible(trial)]


def choose_trial(study: optuna.Study, number: int | None = None) -> FrozenTrial:
    """The trial whose values are exported: ``number``, or the best feasible one.

    Raises:
        ChoiceError: No feasible trial, or ``number`` is not a feasible trial of the study.
    """
    candidates = feasible_trials(study)
    if number is not None:
        chosen = [trial for trial in candidates if trial.number == number]
        if not chosen:
            known = ", ".join(str(trial.number) for trial in candidates) or "none"
            raise ChoiceError(f"--trial {number}: not a complete trial meeting every constraint (those are: {known})")
        return chosen[0]
    if not candidates:
        raise ChoiceError("no trial is complete and meets every constraint: widen the ranges or run more trials")
    signs = np.array([1.0 if d == optuna.study.StudyDirection.MINIMIZE else -1.0 for d in study.directions])
    values = np.array([trial.values for trial in candidates], dtype=float) * signs
    if values.shape[1] == 1:
        return candidates[int(np.argmin(values[:, 0]))]
    front = [i for i in range(len(candidates)) if not any(_dominates(values[j], values[i]) for j in range(len(values)))]
    points = values[front]
    span = np.ptp(points, axis=0)
    scaled = (points - points.min(axis=0)) / np.where(span > 0, span, 1.0)
    return candidates[front[int(np.argmin(scaled.sum(axis=1)))]]


def _dominates(a: Any, b: Any) -> bool:
    return bool(np.all(a <= b) and np.any(a < b))


def _score(
    tuning: Tuning, out: Path, values: dict[str, float] | None, workers: int, cluster: Any, progress: Any
) -> SuiteScore:
    cases = tuning.cases(tuning.heldout, values)
    run = run_suite(cases, out, workers=workers, cluster=cluster, progress=progress, plots=False)
    scores = [case_score(result, case_folder(out, result.case_id)) for result in run.results]
    return suite_score(scores, tuning.config.objectives, tuning.config.constraints)


def compare_heldout(
    tuning: Tuning,
    trial: FrozenTrial,
    out: Path,
    *,
    workers: int = 2,
    cluster: Any = None,
    progress: Progress | None = None,
) -> HeldoutComparison:
    """Fly the held-out suite with the vehicle file's values and with the trial's (stored results reused)."""
    default_folder = Path(out) / "heldout" / "default"
    tuned_folder = Path(out) / "heldout" / "tuned"
    default = _score(tuning, default_folder, None, workers, cluster, progress)
    tuned = _score(tuning, tuned_folder, dict(trial.params), workers, cluster, progress)
    return HeldoutComparison(default, tuned, default_folder, tuned_folder)


def _training_default(study: optuna.Study) -> tuple[float | None, ...] | None:
    for trial in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        if trial.user_attrs.get("baseline"):
            return tuple(trial.values)
    return None


def _count(trials: Sequence[FrozenTrial], state: TrialState) -> int:
    return sum(trial.state == state and (state != TrialState.FAIL or "error" in trial.user_attrs) for trial in trials)


def summarise(
    tuning: Tuning, study: optuna.Study, storage: str, trial: FrozenTrial, heldout: HeldoutComparison
) -> TuningSummary:
    """The summary of a tuning run (``summary.json``, the report)."""
    from merrow import __version__

    trials = study.get_trials(deepcopy=False)
    return TuningSummary(
        name=tuning.config.name,
        storage=storage,
        objective_labels=tuple(objective.label for objective in tuning.config.objectives),
        directions=tuple(objective.direction for objective in tuning.config.objectives),
        constraint_labels=tuple(constraint.label for constraint in tuning.config.constraints),
        parameter_labels=tuple(parameter.label for parameter in tuning.config.parameters),
        trials_complete=_count(trials, TrialState.COMPLETE),
        trials_pruned=_count(trials, TrialState.PRUNED),
        trials_failed=_count(trials, TrialState.FAIL),
        trial=trial.number,
        params={name: float(value) for name, value in trial.params.items()},
        defaults=dict(tuning.defaults),
        training_default=_training_default(study),
        training_tuned=tuple(trial.values),
        heldout=heldout,
        improvement=tuple(
            ratio(tuned, default)
            for tuned, default in zip(heldout.tuned.objectives, heldout.default.objectives, strict=True)
        ),
        seed=tuning.config.search.seed,
        version=__version__,
    )
