"""Score one trial: fly the training cases with its values, one after another, and stop at a constraint missed.

:func:`evaluate` is what a worker process or a Dask worker runs for a trial; its
:class:`TrialTask` is plain, picklable data. The cases run as ``merrow check`` runs them
(:func:`merrow.check.execute.execute_case`). With a folder, each case's result is
stored in ``FOLDER/cases/<case_id>/`` and reused when the same case is flown with the same
values again (a trial retried after an interruption, the baseline run twice); without
one (a Dask worker with no shared file system) each case runs in a scratch folder.
"""

from __future__ import annotations

import hashlib
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from merrow.check.case import CaseSpec
from merrow.check.execute import case_folder, execute_case, store_result, stored_result
from merrow.config.tuning import ConstraintConfig, ObjectiveConfig
from merrow.tune.scores import CaseScore, SuiteScore, case_score, known_missed, suite_score

__all__ = ["Evaluate", "TrialTask", "evaluate", "evaluation_key"]


@dataclass(frozen=True)
class TrialTask:
    """What a worker needs to score one trial.

    Attributes:
        number: The trial's number in the study.
        cases: The training cases, with the trial's values in their overrides.
        folder: Where the cases' outputs are kept (shared with the study's process);
            None: scratch folders on the worker.
        objectives: The tuning file's objectives.
        constraints: The tuning file's constraints (a known-missed one stops the trial).
    """

    number: int
    cases: tuple[CaseSpec, ...]
    folder: str | None
    objectives: tuple[ObjectiveConfig, ...]
    constraints: tuple[ConstraintConfig, ...]


Evaluate = Callable[[TrialTask], SuiteScore]
"""Scores a trial (:func:`evaluate`; a test may pass another)."""


def evaluation_key(overrides: Sequence[str]) -> str:
    """The folder name of the outputs of one set of values (the same values share their cases' results)."""
    return hashlib.sha256("\n".join(overrides).encode()).hexdigest()[:16]


def _run(spec: CaseSpec, folder: Path | None) -> CaseScore:
    if folder is None:
        with tempfile.TemporaryDirectory(prefix="merrow-trial-") as scratch:
            result, _ = execute_case(spec, scratch, None, False)
            return case_score(result, Path(scratch))
    stored = stored_result(folder, spec)
    if stored is None:
        result, _ = execute_case(spec, str(folder), None, False)
        stored = store_result(folder, result, None)
    return case_score(stored, folder)


def evaluate(task: TrialTask) -> SuiteScore:
    """Fly the trial's cases in order and score them.

    After each case, a constraint that the remaining cases cannot bring back (a
    failing case, a ``max`` over its limit) stops the trial: the score is then of the
    cases flown, with ``pruned_by`` naming the constraint.
    """
    scores: list[CaseScore] = []
    for index, spec in enumerate(task.cases):
        folder = None if task.folder is None else case_folder(Path(task.folder), spec.case_id)
        scores.append(_run(spec, folder))
        missed = next((c.label for c in task.constraints if known_missed(scores, c)), None)
        if missed is not None and index < len(task.cases) - 1:
            return suite_score(scores, task.objectives, task.constraints, pruned_by=missed)
    return suite_score(scores, task.objectives, task.constraints)
