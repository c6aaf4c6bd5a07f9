"""The Optuna study of `merrow tune`: real flights, a real SQLite study, worker processes and a Dask cluster."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import distributed
import optuna
import pytest
from optuna.trial import TrialState
from tuning_files import write_tuning

from merrow.config import load_vehicle
from merrow.tune.choice import ChoiceError, choose_trial
from merrow.tune.evaluate import TrialTask
from merrow.tune.scores import CaseScore, SuiteScore
from merrow.tune.setup import load_tuning
from merrow.tune.study import count_budget, default_storage, open_study, optimise
from merrow.tune.summary import SUMMARY_FILE, TuningSummary

pytestmark = pytest.mark.slow


def _history(study: optuna.Study) -> list[tuple]:
    return [(t.number, t.state, t.params, t.values) for t in study.get_trials()]


def _study(folder: Path, **changes: object) -> tuple:
    tuning = load_tuning(write_tuning(folder, **changes))
    out = folder / "out"
    out.mkdir()
    return tuning, open_study(tuning, default_storage(out), resume=False), out


def _tune(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "merrow", "tune", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "COLUMNS": "200"},
    )


def test_a_stopped_study_resumes_and_exports_the_best_trial(tmp_path: Path) -> None:
    path = write_tuning(tmp_path)
    out = tmp_path / "out"
    first = _tune(str(path), "--out", str(out), "--workers", "1")
    assert first.stdout is not None
    for line in first.stdout:
        if line.startswith("trial 1"):  # the first batch is told; the next one is flying
            first.send_signal(signal.SIGTERM)
            break
    output = first.communicate(timeout=120)[0]
    assert first.returncode == 143, output
    assert "--resume goes on" in output
    study = optuna.load_study(study_name="small", storage=default_storage(out))
    assert count_budget(study) == 2
    interrupted = [t for t in study.get_trials() if t.state == TrialState.FAIL]
    assert len(interrupted) == 1 and "error" not in interrupted[0].user_attrs

    again = _tune(str(path), "--out", str(out), "--workers", "1")
    assert again.wait(timeout=60) == 2  # a study is there: it is not overwritten without --resume

    tuned = tmp_path / "tuned.yaml"
    resumed = _tune(str(path), "--out", str(out), "--workers", "1", "--resume", "--export", str(tuned))
    output = resumed.communicate(timeout=300)[0]
    assert resumed.returncode == 0, output
    study = optuna.load_study(study_name="small", storage=default_storage(out))
    assert count_budget(study) == 3
    complete = [t for t in study.get_trials() if t.state == TrialState.COMPLETE]
    assert interrupted[0].params in [t.params for t in complete]  # the interrupted values flew on resuming
    # ... and the study is the one an unstopped run makes.
    unstopped, unstopped_study, unstopped_out = _study(tmp_path / "unstopped")
    optimise(unstopped, unstopped_study, unstopped_out, workers=1)
    assert [(t.params, t.values) for t in complete] == [(t.params, t.values) for t in unstopped_study.get_trials()]
    assert complete[0].user_attrs["baseline"] and complete[0].params == {
        "position_weight_xy": 200.0,
        "mpc.thrust_weight": 1.0e-4,
    }
    best = min(complete, key=lambda t: t.values[0])
    summary = TuningSummary.from_json(json.loads((out / SUMMARY_FILE).read_text()))
    assert summary.trial == best.number
    vehicle = load_vehicle(tuned)
    assert vehicle.mpc.position_weight[:2] == pytest.approx([best.params["position_weight_xy"]] * 2)
    assert vehicle.mpc.position_weight[2:] == (200.0, 50.0)  # untouched elements kept
    assert vehicle.mpc.thrust_weight == pytest.approx(best.params["mpc.thrust_weight"])
    assert vehicle.provenance is not None and vehicle.provenance["trial"] == best.number
    assert vehicle.provenance["seeds"] == {"search": 5, "training": [1, 2], "heldout": [7]}
    assert (out / "report.html").is_file()
    existing = _tune(str(path), "--out", str(out), "--workers", "1", "--resume", "--export", str(tuned))
    assert existing.wait(timeout=120) == 2  # never overwrites


def test_the_same_seed_gives_the_same_study_on_any_number_of_workers(tmp_path: Path) -> None:
    histories = []
    for workers in (1, 2):
        tuning, study, out = _study(tmp_path / f"workers{workers}")
        optimise(tuning, study, out, workers=workers)
        histories.append(_history(study))
    assert histories[0] == histories[1]
    assert len(histories[0]) == 3 and all(state == TrialState.COMPLETE for _, state, _, _ in histories[0])
    tuning, study, out = _study(
        tmp_path / "other_seed", search={"trials": 3, "seed": 6, "batch": 2, "startup_trials": 2}
    )
    optimise(tuning, study, out, workers=1)
    assert [params for _, _, params, _ in _history(study)][1:] != [params for _, _, params, _ in histories[0]][1:]


def test_a_trial_missing_a_max_constraint_stops_at_its_first_case(tmp_path: Path) -> None:
    constraints = [{"metric": "tracking_max_error", "aggregate": "max", "max": 1.0e-4}]
    tuning, study, out = _study(tmp_path, constraints=constraints)
    optimise(tuning, study, out, trials=1, workers=1)
    (trial,) = study.get_trials()
    assert trial.state == TrialState.PRUNED
    assert trial.user_attrs["pruned_by"] == "max tracking_max_error <= 0.0001"
    assert len(trial.user_attrs["cases"]) == 1  # the second case never flew
    with pytest.raises(ChoiceError, match="no trial is complete and meets every constraint"):
        choose_trial(study)


def _broken(task: TrialTask) -> SuiteScore:
    """Trial 1 crashes (in the worker process with 2 workers: the process dies); the others score their number."""
    if task.number == 1:
        if os.environ.get("MERROW_TEST_DIE"):
            os._exit(3)
        raise RuntimeError("the solver library crashed")
    case = CaseScore("c", "c", "passed", True, None, {"tracking_rms": 1.0 / (1 + task.number)})
    return SuiteScore((case,), (case.metrics["tracking_rms"],), (0.0,))


@pytest.mark.parametrize("workers", [1, 2])
def test_a_crashing_trial_is_recorded_failed_and_the_study_goes_on(
    tmp_path: Path, workers: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    if workers == 2:
        monkeypatch.setenv("MERROW_TEST_DIE", "1")
    tuning, study, out = _study(tmp_path, search={"trials": 5, "seed": 5, "batch": 2, "startup_trials": 2})
    optimise(tuning, study, out, workers=workers, evaluate_trial=_broken)
    states = [t.state for t in study.get_trials()]
    assert states == [TrialState.COMPLETE, TrialState.FAIL, *[TrialState.COMPLETE] * 3]
    error = study.get_trials()[1].user_attrs["error"]
    assert ("WorkerDied" if workers == 2 else "RuntimeError: the solver library crashed") in error
    assert choose_trial(study).number == 4


DASHBOARD = "from optuna_dashboard._cli import main; main()"  # what its console script runs


def test_the_study_opens_in_optuna_dashboard(tmp_path: Path) -> None:
    tuning, study, out = _study(tmp_path, search={"trials": 3, "seed": 5, "batch": 2, "startup_trials": 2})
    optimise(tuning, study, out, workers=1, evaluate_trial=_broken)
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    dashboard = subprocess.Popen(
        [sys.executable, "-c", DASHBOARD, default_storage(out), "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/studies", timeout=5) as response:
                    studies = json.load(response)["study_summaries"]
                break
            except OSError:
                assert time.monotonic() < deadline and dashboard.poll() is None, "optuna-dashboard did not serve"
                time.sleep(0.5)
        (summary,) = studies
        assert summary["study_name"] == "small"
        url = f"http://127.0.0.1:{port}/api/studies/{summary['study_id']}?after=0"
        with urllib.request.urlopen(url, timeout=5) as response:
            trials = json.load(response)["trials"]
        assert [trial["state"] for trial in trials] == ["Complete", "Fail", "Complete"]
    finally:
        dashboard.terminate()
        dashboard.wait(timeout=10)


def test_trials_run_on_a_dask_cluster(tmp_path: Path) -> None:
    tuning, study, out = _study(tmp_path, search={"trials": 2, "seed": 5, "batch": 2, "startup_trials": 2})
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            optimise(tuning, study, out, cluster=client)
    local, local_study, local_out = _study(
        tmp_path / "local", search={"trials": 2, "seed": 5, "batch": 2, "startup_trials": 2}
    )
    optimise(local, local_study, local_out, workers=1)
    assert _history(study) == _history(local_study)
    assert all(t.state == TrialState.COMPLETE for t in study.get_trials())
