"""What a trial is scored on: each case's metrics, aggregated into objectives and constraint values.

A case's metrics are the values of its criteria (:mod:`merrow.check.criteria`, what the
simulator measured) and ``thrust_effort`` and ``yaw_rms`` from its series; a suite's objective is one
metric aggregated over the cases (:class:`~merrow.config.tuning.ObjectiveConfig`). A
constraint's value follows Optuna's convention: <= 0 when met, the amount by which it is
missed otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from merrow.check.case import CaseResult
from merrow.config.tuning import METRIC_NAMES, ConstraintConfig, ObjectiveConfig
from merrow.frames import wrap_angle

__all__ = [
    "CaseScore",
    "SuiteScore",
    "aggregate",
    "case_score",
    "constraint_value",
    "known_missed",
    "objective_value",
    "suite_score",
]


@dataclass(frozen=True)
class CaseScore:
    """One case of a trial (or of a held-out run).

    Attributes:
        case_id: The case's id in its suite.
        name: The case's name.
        verdict: ``passed`` or ``failed`` (judged on the suite's criteria).
        as_expected: Whether the verdict is what the suite expects of the case.
        reason: Why it failed (the first missed criterion, or a typed reason); None when it passed.
        metrics: Every metric of :data:`~merrow.config.tuning.METRIC_NAMES`; None where
            the case gave no value (it did not fly, or the criterion does not apply).
    """

    case_id: str
    name: str
    verdict: str
    as_expected: bool
    reason: str | None
    metrics: dict[str, float | None] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready mapping (what a trial stores in the study)."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> CaseScore:
        """The score back from :meth:`to_json`."""
        return cls(**data)


@dataclass(frozen=True)
class SuiteScore:
    """A suite's cases flown with one set of values, and what they add up to.

    Attributes:
        cases: One score per case flown, in the suite's order.
        objectives: One value per objective of the tuning file (None when a case gave no value for its metric).
        constraints: One value per constraint (<= 0 met, else by how much it is missed).
        pruned_by: The constraint (its label) known missed before every case flew, so
            the rest were not flown; None when every case flew.
    """

    cases: tuple[CaseScore, ...]
    objectives: tuple[float | None, ...]
    constraints: tuple[float, ...]
    pruned_by: str | None = None

    @property
    def failing(self) -> int:
        """Cases whose verdict is not what the suite expects."""
        return sum(not case.as_expected for case in self.cases)


def _series_metrics(folder: Path | None, series: str | None) -> dict[str, float]:
    """``thrust_effort`` and ``yaw_rms`` from a case's series (none if it has no series)."""
    if folder is None or series is None:
        return {}
    try:
        with np.load(folder / series) as data:
            thrust = np.asarray(data["thrust"], dtype=float)
            yaw_error = wrap_angle(
                np.asarray(data["yaw"], dtype=float) - np.asarray(data["reference"], dtype=float)[:, 3]
            )
    except (OSError, KeyError, ValueError, IndexError):
        return {}
    if thrust.size == 0 or yaw_error.size == 0:
        return {}
    return {"thrust_effort": float(np.sqrt(np.mean(thrust**2))), "yaw_rms": float(np.sqrt(np.mean(yaw_error**2)))}


def case_score(result: CaseResult, folder: Path | None) -> CaseScore:
    """The metrics of one case result (``folder`` holds its series, for ``thrust_effort`` and ``yaw_rms``)."""
    values: dict[str, float | None] = dict.fromkeys(METRIC_NAMES)
    for criterion in result.criteria:
        values[criterion.name] = criterion.value
    values.update(_series_metrics(folder, result.series))
    return CaseScore(result.case_id, result.name, result.verdict, result.as_expected, result.reason, values)


def aggregate(values: Sequence[float], how: str, quantile: float = 0.9) -> float:
    """``mean``, ``max``, ``min`` or ``quantile`` of the values (linear interpolation)."""
    data = np.asarray(values, dtype=float)
    if how == "mean":
        return float(np.mean(data))
    if how == "max":
        return float(np.max(data))
    if how == "min":
        return float(np.min(data))
    if how == "quantile":
        return float(np.quantile(data, quantile))
    raise ValueError(f"aggregate: expected mean, max, min or quantile, got {how!r}")


def _metric(cases: Sequence[CaseScore], metric: str) -> list[float] | None:
    values = [case.metrics.get(metric) for case in cases]
    if not values or any(value is None or not math.isfinite(value) for value in values):
        return None
    return [float(value) for value in values if value is not None]


def objective_value(cases: Sequence[CaseScore], objective: ObjectiveConfig) -> float | None:
    """The objective over the cases; None if any case has no value of its metric."""
    values = _metric(cases, objective.metric)
    return None if values is None else aggregate(values, objective.aggregate, objective.quantile)


def constraint_value(cases: Sequence[CaseScore], constraint: ConstraintConfig) -> float:
    """<= 0 when the constraint is met by these cases, else by how much it is missed (inf: no value to judge)."""
    if constraint.metric == "failing_cases":
        value: float = sum(not case.as_expected for case in cases)
    else:
        values = _metric(cases, constraint.metric)
        if values is None:
            return math.inf
        value = aggregate(values, constraint.how, constraint.quantile)
    if constraint.max is not None:
        return value - constraint.max
    assert constraint.min is not None
    return constraint.min - value


def known_missed(cases: Sequence[CaseScore], constraint: ConstraintConfig) -> bool:
    """Whether the constraint is missed whatever the cases not flown yet give.

    True for a count of failing cases over its ``max``, a ``max`` aggregate over its
    ``max`` and a ``min`` aggregate under its ``min``; a mean or quantile can still
    come back, so it is judged only on the whole suite.
    """
    if not cases:
        return False
    if constraint.metric == "failing_cases":
        return constraint.max is not None and constraint_value(cases, constraint) > 0
    monotone = (constraint.how == "max" and constraint.max is not None) or (
        constraint.how == "min" and constraint.min is not None
    )
    return monotone and constraint_value(cases, constraint) > 0


def suite_score(
    cases: Sequence[CaseScore],
    objectives: Sequence[ObjectiveConfig],
    constraints: Sequence[ConstraintConfig],
    pruned_by: str | None = None,
) -> SuiteScore:
    """The objectives and constraint values of the cases flown."""
    return SuiteScore(
        cases=tuple(cases),
        objectives=tuple(objective_value(cases, objective) for objective in objectives),
        constraints=tuple(constraint_value(cases, constraint) for constraint in constraints),
        pruned_by=pruned_by,
    )
