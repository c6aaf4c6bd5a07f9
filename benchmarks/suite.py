"""Suite checks: throughput of local workers and of a Dask cluster, and whether planted failures are caught.

Runs the shipped regression suite (``launch_configs/suites/regression.yaml``, or
``--suite``) three times, each into a fresh folder: 2 local worker processes, then a
``distributed.LocalCluster`` of 1 and of 2 worker processes (one thread each). Keys:

* ``cases``: cases run (the first ``--limit`` of the suite, if given).
* ``cases_per_minute_local``: cases per wall minute with 2 local worker processes.
* ``dask_speedup_2_workers``: wall time on 1 Dask worker / on 2 (target >= 1.6; the
  machine needs 2 free cores for it).
* ``wall_s_local_2``, ``wall_s_dask_1``, ``wall_s_dask_2``: the wall times behind them (s),
  from the first case submitted to the last result stored: they include each worker's
  start-up (importing the stack on its first case, several seconds) and the plots.
* ``dask_same_results``: the Dask run's results equal the local run's (wall times aside).
* ``planted_failures_total``: cases that must fail; ``planted_failures_detected``: of
  those, the ones that failed with their expected reason (target: all).
* ``false_failures``: cases that must pass but failed (target 0).
* ``free_cores_of_2``: 2 x the wall time of a busy loop alone / of two at once, measured
  first (2.0 on an idle 2-core machine; near 1.0 when other work takes a core, and then no
  speed-up above it can show).
* ``replay_cases``, ``replay_max_position_diff_m``: the local run's flown EKF cases, each
  replayed from its ``log.mcap`` (``merrow.replay.replay_log``), and the largest distance
  (m) between a recorded and a replayed EKF position (0 when the replay is exact).

``--synthetic N`` runs N stand-in cases instead (a fixed amount of CPU work each, about
``--work`` s, and a series), to measure the executor alone; the output then says
``"synthetic": true`` and has no planted failures.

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from merrow.check.case import CaseResult, CaseSpec, Criterion
from merrow.check.execute import run_suite


def burn(spec: CaseSpec, out_dir: Path) -> CaseResult:
    """A stand-in case: ``fly["work"]`` seconds of single-thread CPU work, then a series."""
    started = time.perf_counter()
    rng = np.random.default_rng(spec.seed)
    state = rng.normal(size=64)
    matrix = rng.normal(size=(64, 64)) / 64
    steps = int(spec.fly["work"] * 40_000)
    for _ in range(steps):  # a closed loop's worth of small updates, as a simulator does
        state = np.tanh(matrix @ state)
    n = 200
    t = np.arange(n) * 0.1
    position = np.column_stack([t, np.zeros(n), np.full(n, 10.0)])
    np.savez(
        out_dir / "series.npz",
        t=t,
        position=position,
        yaw=np.zeros(n),
        reference=np.column_stack([position, np.zeros(n)]),
        tracking_error=np.full(n, abs(float(state[0]))),
        estimate_error=np.zeros(n),
        thrust=np.zeros((n, 8)),
        saturated=np.zeros(n, dtype=bool),
        clearance_t=t[::10],
        clearance=np.full(20, 2.0),
    )
    criterion = Criterion("tracking_max_error", abs(float(state[0])), 10.0, True, "m")
    return CaseResult(
        spec.case_id, spec.name, spec.digest(), "passed", None, "", (criterion,), spec.expect,
        spec.expect_reason, True, time.perf_counter() - started, "series.npz", asdict(spec),
    )  # fmt: skip


def spin(seconds: float) -> float:
    """Busy-loop for about ``seconds`` of CPU; gives the wall time it took."""
    started = time.perf_counter()
    deadline = time.process_time() + seconds
    while time.process_time() < deadline:
        pass
    return time.perf_counter() - started


def parallelism(seconds: float = 2.0) -> float:
    """Cores free for two processes: 2 x (one busy loop alone) / (two at once), 2.0 on an idle 2-core machine."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        list(pool.map(spin, [0.1, 0.1]))  # both workers started
        alone = pool.submit(spin, seconds).result()
        started = time.perf_counter()
        list(pool.map(spin, [seconds, seconds]))
        both = time.perf_counter() - started
    return 2 * alone / both


def synthetic_cases(count: int, work: float) -> list[CaseSpec]:
    return [
        CaseSpec(case_id=f"burn-{i}", name=f"burn[{i}]", scenario="-", fly={"kind": "waypoints", "work": work}, seed=i)
        for i in range(count)
    ]


def shipped_cases(path: Path | None, limit: int | None) -> tuple[str, list[CaseSpec]]:
    from merrow.check.suite import load_suite
    from merrow.launch_configs import LAUNCH_CONFIGS_DIR

    suite = load_suite(path or LAUNCH_CONFIGS_DIR / "suites" / "regression.yaml")
    cases = list(suite.cases)
    return suite.name, cases[:limit] if limit else cases


def timed(
    cases: Sequence[CaseSpec],
    run: Callable[..., Any] | None,
    after: Callable[[Path, list[CaseResult]], Any] | None = None,
    **where: Any,
) -> tuple[float, list[CaseResult]]:
    with tempfile.TemporaryDirectory(prefix="merrow-suite-bench-") as out:
        outcome = run_suite(cases, Path(out), run=run, resume=False, **where)
        if after is not None:
            after(Path(out), list(outcome.results))
    return outcome.wall_time, list(outcome.results)


def replayed(out: Path, results: Sequence[CaseResult], into: dict[str, Any]) -> None:
    """Replay the EKF of every flown EKF case from its ``log.mcap``; the largest position difference to its record."""
    from merrow.replay import replay_log

    diffs = [
        replay_log(out / "cases" / r.case_id / "log.mcap").max_position_diff_m
        for r in results
        if r.series is not None and r.spec["estimator"] == "ekf"
    ]
    into["replay_cases"] = len(diffs)
    into["replay_max_position_diff_m"] = max(diffs) if diffs else None


def on_dask(cases: Sequence[CaseSpec], run: Callable[..., Any] | None, workers: int) -> tuple[float, list[CaseResult]]:
    from distributed import LocalCluster

    with LocalCluster(n_workers=workers, processes=True, threads_per_worker=1, dashboard_address=None) as cluster:
        return timed(cases, run, cluster=cluster.scheduler_address)


def comparable(results: Sequence[CaseResult]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.to_json().items() if k != "wall_time"} for r in results]


def planted(results: Sequence[CaseResult]) -> dict[str, int]:
    must_fail = [r for r in results if r.expect == "fail"]
    detected = [
        r for r in must_fail
        if r.verdict == "failed" and not (r.reason or "").startswith("error:")
        and (r.expect_reason is None or r.reason == r.expect_reason)
    ]  # fmt: skip
    false = [r for r in results if r.expect == "pass" and r.verdict == "failed"]
    return {
        "planted_failures_detected": len(detected),
        "planted_failures_total": len(must_fail),
        "false_failures": len(false),
    }


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", type=Path, help="suite file (default: the shipped regression suite)")
    parser.add_argument("--limit", type=int, help="run only the first N cases")
    parser.add_argument("--synthetic", type=int, metavar="N", help="N stand-in cases instead of a suite")
    parser.add_argument("--work", type=float, default=2.0, help="CPU seconds of a stand-in case (about)")
    parser.add_argument("--no-dask", action="store_true", help="only the local run")
    args = parser.parse_args(argv)
    if args.synthetic:
        name, cases, run = "synthetic", synthetic_cases(args.synthetic, args.work), burn
    else:
        (name, cases), run = shipped_cases(args.suite, args.limit), None
    free = parallelism()
    replay: dict[str, Any] = {"replay_cases": 0, "replay_max_position_diff_m": None}
    keep = None if args.synthetic else (lambda out, results: replayed(out, results, replay))
    local_s, local = timed(cases, run, keep, workers=2)
    report: dict[str, Any] = {
        "suite": name,
        "synthetic": bool(args.synthetic),
        "free_cores_of_2": round(free, 2),
        "cases": len(cases),
        "cases_per_minute_local": round(60 * len(cases) / local_s, 2),
        "wall_s_local_2": round(local_s, 2),
    }
    if not args.no_dask:
        one_s, _ = on_dask(cases, run, 1)
        two_s, two = on_dask(cases, run, 2)
        report |= {
            "dask_speedup_2_workers": round(one_s / two_s, 3),
            "wall_s_dask_1": round(one_s, 2),
            "wall_s_dask_2": round(two_s, 2),
            "dask_same_results": comparable(two) == comparable(local),
        }
    else:
        report["dask_speedup_2_workers"] = None
    report |= planted(local) if not args.synthetic else {}
    report |= replay
    return report


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1:])))
