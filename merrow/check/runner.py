"""Run one case: build its scenario and map, plan, fly it in the closed-loop simulator, judge it.

:func:`run_case` is a pure function of the :class:`~merrow.check.case.CaseSpec`: the
planner, the simulator (sensor noise, a perturbed vehicle), the sampled maps and the
EKF take their seeds from ``spec.seed``, so the same spec gives the same criteria
values on any machine (the wall time aside). A case that cannot run comes back as a
``failed`` result with a typed reason, never as an exception:

* ``config:scenario`` (the scenario does not load with the case's overrides, e.g. a
  start inside a structure), ``config:map``, ``config:trajectory``, ``config:stack``;
* ``planning:<status>`` with a :class:`~merrow.planner.path_types.PathStatus` value
  (``planning:goal_in_collision``, ``planning:goal_in_unknown``,
  ``planning:goal_unreachable``, ``planning:timeout``, ...);
* ``trajectory:in_collision`` / ``trajectory:out_of_bounds`` (the sampled reference
  leaves the checked space), ``trajectory:error`` (ruckig could not build it);
* ``config:bounds`` (no volume left between the depth limits), ``simulation:diverged``
  (the vehicle's state became non-finite).

A flown case is judged on :mod:`merrow.check.criteria`; its time series
(:data:`~merrow.check.case.SERIES_KEYS`) go to ``out_dir/series.npz``, its run log to
``out_dir/log.mcap`` beside the scenario it flew (``config.resolved.yaml``), so
``merrow replay`` re-runs its estimator.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from merrow.check.case import CaseResult, CaseSpec, Criterion, Verdict, as_expected
from merrow.check.criteria import FlightRecord, judge, measure
from merrow.check.flights import (
    CaseProblemError,
    build_map,
    build_reference,
    fly,
    load_case_scenario,
    make_planner,
    start_pose,
)

__all__ = ["SERIES_NAME", "run_case"]

logger = logging.getLogger(__name__)

SERIES_NAME = "series.npz"
"""File name of a flown case's time series, in its output folder."""


def _write_series(record: FlightRecord, out_dir: Path) -> str:
    out_dir.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, Any] = {
        "t": record.t,
        "position": record.position,
        "yaw": record.yaw,
        "reference": record.reference,
        "tracking_error": record.tracking_error,
        "estimate_error": record.estimate_error,
        "thrust": record.thrust,
        "saturated": record.saturated,
        "clearance_t": record.clearance_t,
        "clearance": record.clearance,
    }
    temporary = out_dir / (SERIES_NAME + ".part")
    with temporary.open("wb") as handle:
        np.savez_compressed(handle, **arrays)
    temporary.replace(out_dir / SERIES_NAME)
    return SERIES_NAME


def _result(
    spec: CaseSpec,
    started: float,
    reason: str | None,
    message: str,
    criteria: tuple[Criterion, ...] = (),
    series: str | None = None,
) -> CaseResult:
    verdict: Verdict = "passed" if reason is None else "failed"
    return CaseResult(
        case_id=spec.case_id,
        name=spec.name,
        digest=spec.digest(),
        verdict=verdict,
        reason=reason,
        message=message,
        criteria=criteria,
        expect=spec.expect,
        expect_reason=spec.expect_reason,
        as_expected=as_expected(verdict, reason, spec.expect, spec.expect_reason),
        wall_time=time.perf_counter() - started,
        series=series,
        spec=json.loads(json.dumps(asdict(spec))),  # plain JSON data: the same after a round trip
    )


def run_case(spec: CaseSpec, out_dir: Path) -> CaseResult:
    """Fly one case and judge it.

    Args:
        spec: The case.
        out_dir: The case's folder; ``series.npz`` is written there when the case flew.

    Returns:
        The result: ``passed`` when every criterion is met, else ``failed`` with the first
        missed criterion or the typed reason the case could not run.
    """
    started = time.perf_counter()
    try:
        scenario = load_case_scenario(spec)
        from merrow.sim.scene import Scene

        scene = Scene.from_scenario(scenario)
        start = start_pose(scenario)
        world = build_map(spec, scenario, scene, start)
        planner = make_planner(world, scenario, spec.seed)
        reference = build_reference(spec, scenario, planner, start)
        record = fly(spec, scenario, scene, reference, Path(out_dir))
    except CaseProblemError as problem:
        logger.info("case %s cannot run: %s", spec.case_id, problem)
        return _result(spec, started, problem.reason, problem.message)
    criteria, reason, message = judge(measure(record, spec.estimator), spec.criteria)
    series = _write_series(record, Path(out_dir))
    return _result(spec, started, reason, message, criteria, series)
