"""Case metrics, their aggregates and when a constraint is known missed before every case flew."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from merrow.check.case import CaseResult, Criterion
from merrow.config.tuning import ConstraintConfig, ObjectiveConfig
from merrow.tune.scores import CaseScore, aggregate, case_score, constraint_value, known_missed, suite_score


def _result(series: str | None, rms: float = 0.02) -> CaseResult:
    criterion = Criterion("tracking_rms", rms, 0.2, True, "m")
    return CaseResult("c", "c", "d", "passed", None, "", (criterion,), "pass", None, True, 1.0, series, {})


def test_series_metrics_are_the_rms_thrust_and_the_wrapped_heading_error(tmp_path: Path) -> None:
    n = 100
    yaw = np.full(n, 3.1)
    reference = np.zeros((n, 4))
    reference[:, 3] = -3.1  # 0.083 rad apart across the wrap, not 6.2
    thrust = np.tile([3.0, -4.0], (n, 1))
    np.savez(tmp_path / "series.npz", yaw=yaw, reference=reference, thrust=thrust)
    score = case_score(_result("series.npz"), tmp_path)
    assert score.metrics["yaw_rms"] == pytest.approx(2 * math.pi - 6.2)
    assert score.metrics["thrust_effort"] == pytest.approx(math.sqrt(12.5))
    assert score.metrics["tracking_rms"] == 0.02
    assert score.metrics["collisions"] is None  # not judged in this case
    empty = case_score(_result(None), tmp_path)
    assert empty.metrics["yaw_rms"] is None and empty.metrics["thrust_effort"] is None


def _case(rms: float | None, as_expected: bool = True) -> CaseScore:
    return CaseScore("c", "c", "passed" if as_expected else "failed", as_expected, None, {"tracking_rms": rms})


def test_aggregates_and_constraint_values() -> None:
    assert aggregate([1.0, 2.0, 6.0], "mean") == 3.0
    assert aggregate([1.0, 2.0, 6.0], "quantile", 0.5) == 2.0
    cases = [_case(0.1), _case(0.3)]
    assert constraint_value(cases, ConstraintConfig(metric="tracking_rms", max=0.2)) == pytest.approx(0.1)
    assert constraint_value(cases, ConstraintConfig(metric="tracking_rms", min=0.2)) == pytest.approx(0.1)
    assert constraint_value([_case(None)], ConstraintConfig(metric="tracking_rms", max=0.2)) == math.inf
    score = suite_score(cases, [ObjectiveConfig(metric="tracking_rms")], [])
    assert score.objectives == pytest.approx((0.2,))
    assert suite_score([_case(None)], [ObjectiveConfig(metric="tracking_rms")], []).objectives == (None,)


def test_only_a_worst_case_limit_is_known_missed_early() -> None:
    flown = [_case(0.5), _case(0.0, as_expected=False)]
    assert known_missed(flown[:1], ConstraintConfig(metric="tracking_rms", max=0.2))
    assert not known_missed(flown[:1], ConstraintConfig(metric="tracking_rms", aggregate="mean", max=0.2))
    assert known_missed(flown, ConstraintConfig(metric="failing_cases", max=0))
    assert not known_missed(flown[:1], ConstraintConfig(metric="failing_cases", max=0))
    assert not known_missed([], ConstraintConfig(metric="tracking_rms", max=0.2))
