"""Running a suite's cases: in process, in worker processes, on a Dask cluster; resume; broken cases.

The cases here are flown by small module-level run functions (picklable, so they go to
worker processes and Dask workers): each draws a trajectory from its seed, writes the
series a real case writes and judges its tracking error against the case's threshold.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import time
from dataclasses import asdict, replace
from pathlib import Path

import distributed
import numpy as np
import pytest

from merrow.check.case import SERIES_KEYS, CaseResult, CaseSpec, Criterion, Verdict, as_expected
from merrow.check.execute import (
    LOG_FILE,
    RESULT_FILE,
    THREAD_LIMITS,
    ClusterError,
    SuiteRun,
    case_folder,
    connect,
    run_suite,
    stored_result,
)
from merrow.check.report_html import PLOT_FILE
from merrow.check.reports import report_data, write_reports
from merrow.signals import stop_signals


def fly(spec: CaseSpec, out_dir: Path) -> CaseResult:
    """A deterministic stand-in flight: the seed draws the tracking error; ``fly`` options break it."""
    started = time.perf_counter()
    options = spec.fly
    if "log" in options:
        with open(options["log"], "a") as log:
            log.write(spec.case_id + "\n")
    if options.get("raise"):
        raise ValueError(f"cannot fly {spec.name}")
    if options.get("die"):
        os._exit(3)
    if options.get("signal"):
        os.kill(os.getpid(), getattr(signal, options["signal"]))
    time.sleep(options.get("sleep", 0.0))
    logging.getLogger("merrow.control.mpc").warning("solve overran its deadline in %s", spec.case_id)
    rng = np.random.default_rng(spec.seed)
    n = 120
    t = np.arange(n) * 0.1
    reference = np.column_stack([np.cos(t / 4), np.sin(t / 4), 10 + 0.1 * t, t / 4])
    position = reference[:, :3] + rng.normal(0.0, 0.05, (n, 3))
    tracking = np.linalg.norm(position - reference[:, :3], axis=1)
    thrust = rng.normal(0.0, 20.0, (n, 8))
    series = {
        "t": t,
        "position": position,
        "yaw": reference[:, 3],
        "reference": reference,
        "tracking_error": tracking,
        "estimate_error": np.abs(rng.normal(0.0, 0.02, n)),
        "thrust": thrust,
        "saturated": np.abs(thrust).max(axis=1) > 45.0,
        "clearance_t": t[::10],
        "clearance": 2.0 + np.sin(t[::10]),
    }
    assert set(series) == set(SERIES_KEYS)
    np.savez(out_dir / "series.npz", **series)
    (out_dir / "logs").mkdir()
    (out_dir / "logs" / "run.txt").write_text(spec.name)
    limit = spec.criteria.get("tracking_max_error", 1.0)
    value = float(tracking.max())
    criteria = (
        Criterion("tracking_max_error", value, limit, value <= limit, "m"),
        Criterion("tracking_rms", float(np.sqrt(np.mean(tracking**2))), 1.0, True, "m"),
    )
    verdict: Verdict = "passed" if all(c.passed for c in criteria) else "failed"
    reason = None if verdict == "passed" else "tracking_max_error"
    return CaseResult(
        case_id=spec.case_id,
        name=spec.name,
        digest=spec.digest(),
        verdict=verdict,
        reason=reason,
        message="" if reason is None else f"tracking error {value:.3f} m > {limit} m",
        criteria=criteria,
        expect=spec.expect,
        expect_reason=spec.expect_reason,
        as_expected=as_expected(verdict, reason, spec.expect, spec.expect_reason),
        wall_time=time.perf_counter() - started,
        series="series.npz",
        spec=asdict(spec),
    )


def cases(count: int = 4, **fly_options) -> list[CaseSpec]:
    made = []
    for i in range(count):
        expect_fail = i % 3 == 2  # a threshold it cannot meet: a planted failure
        made.append(
            CaseSpec(
                case_id=f"case-{i}",
                name=f"circle[seed={i}]",
                scenario="/nowhere/scenario.yaml",
                fly={"kind": "waypoints", "poses": [[0, 0, 10, 0]], **fly_options},
                seed=i,
                criteria={"tracking_max_error": 0.01 if expect_fail else 1.0},
                expect="fail" if expect_fail else "pass",
                expect_reason="tracking_max_error" if expect_fail else None,
            )
        )
    return made


def without_wall_times(data):
    if isinstance(data, dict):
        return {key: without_wall_times(value) for key, value in data.items() if key != "wall_time"}
    if isinstance(data, list):
        return [without_wall_times(value) for value in data]
    return data


def logged(log: Path) -> list[str]:
    return log.read_text().split() if log.exists() else []


def test_in_process_run_stores_every_result_in_order(tmp_path: Path) -> None:
    specs = cases(4)
    seen: list[tuple[int, int, str]] = []
    outcome = run_suite(
        specs, tmp_path, workers=1, run=fly, progress=lambda d, n, r: seen.append((d, n, r.case_id)), plots=False
    )
    assert isinstance(outcome, SuiteRun)
    assert [r.case_id for r in outcome.results] == [s.case_id for s in specs]
    assert [d for d, _, _ in seen] == [1, 2, 3, 4] and {n for _, n, _ in seen} == {4}
    assert outcome.reused == frozenset()
    for spec, result in zip(specs, outcome.results, strict=True):
        folder = case_folder(tmp_path, spec.case_id)
        stored = CaseResult.from_json(json.loads((folder / RESULT_FILE).read_text()))
        assert stored == result
        assert set(np.load(folder / "series.npz").files) == set(SERIES_KEYS)
    assert [r.verdict for r in outcome.results] == ["passed", "passed", "failed", "passed"]
    assert all(r.as_expected for r in outcome.results)
    log = (case_folder(tmp_path, "case-2") / LOG_FILE).read_text()
    assert log == "WARNING merrow.control.mpc: solve overran its deadline in case-2\n"


def test_resume_reuses_stored_results_and_reruns_changed_specs(tmp_path: Path) -> None:
    log = tmp_path / "runs.log"
    specs = cases(4, log=str(log))
    first = run_suite(specs, tmp_path / "out", workers=1, run=fly, plots=False)
    assert logged(log) == ["case-0", "case-1", "case-2", "case-3"]
    again = run_suite(specs, tmp_path / "out", workers=1, run=fly, plots=False)
    assert logged(log) == ["case-0", "case-1", "case-2", "case-3"]  # nothing ran again
    assert again.reused == {s.case_id for s in specs}
    assert again.results == first.results
    changed = list(specs)
    changed[1] = replace(specs[1], seed=41)
    third = run_suite(changed, tmp_path / "out", workers=1, run=fly, plots=False)
    assert logged(log)[4:] == ["case-1"]
    assert third.reused == {"case-0", "case-2", "case-3"}
    assert third.results[1].digest == changed[1].digest() != specs[1].digest()
    assert third.results[1].criteria != first.results[1].criteria  # another seed, another flight
    fresh = run_suite(changed, tmp_path / "out", workers=1, run=fly, resume=False, plots=False)
    assert fresh.reused == frozenset() and len(logged(log)) == 9


def test_a_raising_case_becomes_a_failed_result_and_is_rerun(tmp_path: Path) -> None:
    log = tmp_path / "runs.log"
    specs = cases(3, log=str(log))
    specs[1] = replace(specs[1], fly={**specs[1].fly, "raise": True})
    outcome = run_suite(specs, tmp_path / "out", workers=1, run=fly, plots=False)
    broken = outcome.results[1]
    assert broken.verdict == "failed" and broken.reason == "error:ValueError"
    assert "cannot fly circle[seed=1]" in broken.message
    assert broken.series is None and not broken.as_expected
    assert [r.verdict for r in outcome.results] == ["passed", "failed", "failed"]
    assert outcome.results[2].reason == "tracking_max_error"
    assert stored_result(case_folder(tmp_path / "out", "case-1"), specs[1]) is None
    run_suite(specs, tmp_path / "out", workers=1, run=fly, plots=False)
    assert logged(log) == ["case-0", "case-1", "case-2", "case-1"]


def test_an_expected_failure_without_a_reason_is_not_met_by_a_broken_run(tmp_path: Path) -> None:
    spec = replace(cases(1)[0], expect="fail", fly={"kind": "waypoints", "raise": True})
    (result,) = run_suite([spec], tmp_path, workers=1, run=fly, plots=False).results
    assert result.reason == "error:ValueError" and not result.as_expected


def test_bad_cases_and_worker_counts_are_refused(tmp_path: Path) -> None:
    spec = cases(1)[0]
    for case_id in ("", "..", "a/b", "a b"):
        with pytest.raises(ValueError, match="case_id"):
            run_suite([replace(spec, case_id=case_id)], tmp_path, run=fly, plots=False)
    with pytest.raises(ValueError, match="used by two cases"):
        run_suite([spec, replace(spec, seed=3)], tmp_path, run=fly, plots=False)
    for workers in (0, -1, True):
        with pytest.raises(ValueError, match="workers"):
            run_suite([spec], tmp_path, workers=workers, run=fly, plots=False)


def test_a_stop_signal_keeps_the_stored_results_and_a_rerun_resumes(tmp_path: Path) -> None:
    log = tmp_path / "runs.log"
    specs = cases(3, log=str(log))
    specs[0] = replace(specs[0], fly={**specs[0].fly, "signal": "SIGTERM"})
    with stop_signals(), pytest.raises(KeyboardInterrupt):
        run_suite(specs, tmp_path / "out", workers=1, run=fly, plots=False)
    # The signal arrived during the first case: it finished and was stored, the next did not start.
    assert logged(log) == ["case-0"]
    assert stored_result(case_folder(tmp_path / "out", "case-0"), specs[0]) is not None
    outcome = run_suite(specs, tmp_path / "out", workers=1, run=fly, plots=False)
    assert outcome.reused == {"case-0"} and logged(log) == ["case-0", "case-1", "case-2"]


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_an_unreachable_cluster_is_named(tmp_path: Path) -> None:
    address = f"tcp://127.0.0.1:{_free_port()}"
    with pytest.raises(ClusterError, match=address):
        connect(address, timeout=1.0)
    with pytest.raises(ClusterError, match=address):
        run_suite(cases(1), tmp_path, cluster=address, run=fly, connect_timeout=1.0, plots=False)
    for bad, why in (("http://127.0.0.1:8786", "unknown address scheme"), ("scheduler", "missing port")):
        with pytest.raises(ClusterError, match=why):
            connect(bad, timeout=1.0)


@pytest.mark.slow
def test_worker_processes_give_the_in_process_results(tmp_path: Path) -> None:
    specs = cases(5)
    specs[3] = replace(specs[3], fly={**specs[3].fly, "raise": True})
    local = run_suite(specs, tmp_path / "one", workers=1, run=fly, plots=False)
    pooled = run_suite(specs, tmp_path / "two", workers=2, run=fly, plots=False)
    assert pooled.where == "2 local worker processes"
    assert without_wall_times([r.to_json() for r in pooled.results]) == without_wall_times(
        [r.to_json() for r in local.results]
    )
    for spec in specs:
        one = case_folder(tmp_path / "one", spec.case_id) / "series.npz"
        two = case_folder(tmp_path / "two", spec.case_id) / "series.npz"
        assert one.exists() == two.exists()
        if one.exists():
            with np.load(one) as a, np.load(two) as b:
                assert all(np.array_equal(a[key], b[key]) for key in SERIES_KEYS)


@pytest.mark.slow
def test_a_dying_worker_fails_only_its_case(tmp_path: Path) -> None:
    specs = cases(6)
    for index in (1, 4):
        specs[index] = replace(specs[index], fly={**specs[index].fly, "die": True})
    outcome = run_suite(specs, tmp_path, workers=2, run=fly, plots=False)
    died = "error:WorkerDied"
    assert [r.reason for r in outcome.results] == [None, died, "tracking_max_error", None, died, "tracking_max_error"]
    assert [r.as_expected for r in outcome.results] == [True, False, True, True, False, True]


@pytest.mark.slow
def test_a_dask_cluster_gives_the_report_of_the_local_run(tmp_path: Path) -> None:
    specs = cases(5)
    specs[4] = replace(specs[4], fly={**specs[4].fly, "raise": True})
    local = run_suite(specs, tmp_path / "local", workers=2, run=fly)
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as cluster:
        remote = run_suite(specs, tmp_path / "dask", cluster=cluster.scheduler_address, run=fly)
        client = connect(cluster.scheduler_address)
        try:  # a client of the caller's is used and left open
            again = run_suite(specs, tmp_path / "dask", cluster=client, run=fly, plots=False)
            assert again.where == f"Dask cluster {cluster.scheduler_address}"
            assert client.status == "running"
        finally:
            client.close()
    assert again.reused == {s.case_id for s in specs[:4]}  # the broken case ran again
    assert remote.where.startswith("Dask cluster tcp://")
    for outcome, folder in ((local, tmp_path / "local"), (remote, tmp_path / "dask")):
        write_reports("circles", outcome.results, folder, outcome.reused, outcome.wall_time, html=False)
    local_report = json.loads((tmp_path / "local" / "report.json").read_text())
    dask_report = json.loads((tmp_path / "dask" / "report.json").read_text())
    assert without_wall_times(dask_report) == without_wall_times(local_report)
    assert dask_report["totals"] == {
        "cases": 5, "passed": 3, "failed": 2, "as_expected": 4, "unexpected": 1, "reused": 0
    }  # fmt: skip
    assert report_data("circles", remote.results)["cases"][4]["reason"] == "error:ValueError"
    for spec in specs[:4]:  # the series and plots came back from the workers
        assert (case_folder(tmp_path / "dask", spec.case_id) / PLOT_FILE).is_file()
        assert (case_folder(tmp_path / "dask", spec.case_id) / "logs" / "run.txt").read_text() == spec.name
        assert spec.case_id in (case_folder(tmp_path / "dask", spec.case_id) / LOG_FILE).read_text()
        with np.load(case_folder(tmp_path / "local", spec.case_id) / "series.npz") as a:
            with np.load(case_folder(tmp_path / "dask", spec.case_id) / "series.npz") as b:
                assert all(np.array_equal(a[key], b[key]) for key in SERIES_KEYS)


@pytest.mark.slow
def test_a_stop_signal_ends_the_worker_processes_and_keeps_the_stored_results(tmp_path: Path) -> None:
    import multiprocessing

    specs = cases(4, sleep=60.0)
    specs[0] = replace(specs[0], fly={"kind": "waypoints"})  # done at once; the others would take a minute

    before = set(multiprocessing.active_children())  # an earlier test's processes may still be ending
    stopped: list[float] = []

    def stop_after_first(done: int, total: int, result: CaseResult) -> None:
        stopped.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGTERM)

    with stop_signals(), pytest.raises(KeyboardInterrupt):
        run_suite(specs, tmp_path, workers=2, run=fly, progress=stop_after_first, plots=False)
    assert time.monotonic() - stopped[0] < 30.0  # the running cases (60 s each) were abandoned, not waited for
    assert set(multiprocessing.active_children()) - before == set()
    assert stored_result(case_folder(tmp_path, "case-0"), specs[0]) is not None
    assert all(stored_result(case_folder(tmp_path, s.case_id), s) is None for s in specs[1:])


def threads(spec: CaseSpec, out_dir: Path) -> CaseResult:
    """A case whose message is the thread limits its process started with (before numpy read them)."""
    result = fly(spec, out_dir)
    started_with = dict(
        entry.split("=", 1) for entry in Path("/proc/self/environ").read_text().split("\0") if "=" in entry
    )
    limits = {name: started_with.get(name) for name in THREAD_LIMITS}
    return replace(result, message=json.dumps(limits, sort_keys=True))


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="needs /proc (Linux)")
def test_worker_processes_start_with_one_blas_thread_as_dask_workers_do(tmp_path: Path) -> None:
    before = {name: os.environ.get(name) for name in THREAD_LIMITS}
    outcome = run_suite(cases(2), tmp_path, workers=2, run=threads, plots=False)
    expected = {name: os.environ.get(name, value) for name, value in THREAD_LIMITS.items()}
    assert [json.loads(r.message) for r in outcome.results] == [expected, expected]
    assert {name: os.environ.get(name) for name in THREAD_LIMITS} == before


@pytest.mark.slow
def test_a_case_that_kills_its_dask_worker_fails_alone(tmp_path: Path) -> None:
    import dask

    specs = cases(3)
    specs[0] = replace(specs[0], fly={**specs[0].fly, "die": True})
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        with distributed.LocalCluster(
            n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None
        ) as cluster:
            outcome = run_suite(specs, tmp_path, cluster=cluster.scheduler_address, run=fly, plots=False)
    assert [r.reason for r in outcome.results] == ["error:KilledWorker", None, "tracking_max_error"]
    assert not outcome.results[0].as_expected and outcome.results[0].series is None


@pytest.mark.slow
def test_real_cases_on_a_dask_cluster_give_the_local_report(tmp_path: Path) -> None:
    """The shipped stack itself (OMPL, ruckig, PD, EKF) on 2 Dask worker processes and in process."""
    from merrow.launch_configs import LAUNCH_CONFIGS_DIR

    monopile = str(LAUNCH_CONFIGS_DIR / "scenarios" / "monopile.yaml")
    plain = CaseSpec(
        case_id="sideways",
        name="sideways",
        scenario=monopile,
        fly={"kind": "goals", "poses": [[-10.0, 1.5, 20.0, 0.0]]},
        controller="pd",
        estimator="ekf",
        seed=3,
        settle_time=2.0,
    )
    inside = replace(plain, case_id="inside", name="inside", fly={"kind": "goals", "poses": [[0.0, 0.0, 20.0, 0.0]]})
    specs = [plain, inside]
    local = run_suite(specs, tmp_path / "local", workers=1, plots=False)
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as cluster:
        remote = run_suite(specs, tmp_path / "dask", cluster=cluster.scheduler_address, plots=False)
    for outcome, folder in ((local, tmp_path / "local"), (remote, tmp_path / "dask")):
        write_reports("real", outcome.results, folder, outcome.reused, outcome.wall_time, html=False)
    local_report = json.loads((tmp_path / "local" / "report.json").read_text())
    assert [case["reason"] for case in local_report["cases"]] == [None, "planning:goal_in_collision"]
    assert without_wall_times(json.loads((tmp_path / "dask" / "report.json").read_text())) == without_wall_times(
        local_report
    )
    with np.load(case_folder(tmp_path / "local", "sideways") / "series.npz") as a:
        with np.load(case_folder(tmp_path / "dask", "sideways") / "series.npz") as b:
            assert all(np.array_equal(a[key], b[key]) for key in SERIES_KEYS)
    assert (case_folder(tmp_path / "dask", "sideways") / "log.mcap").stat().st_size > 0  # the run log came back
