"""Tuning: a shipped study stopped and resumed through ``merrow tune``, and the tuned values on the held-out suite.

Runs ``merrow tune FILE --out DIR --workers 2`` (``launch_configs/tuning/bluerov2_mpc.yaml``
by default), sends it SIGTERM once ``--stop-after`` trials are told, then runs the same
command with ``--resume --export DIR/tuned.yaml`` to the end. Keys:

* ``trials``: trials of the study that count against its budget.
* ``trials_per_hour_2_workers``: those trials per hour of the search's wall time (both
  runs, from the start of each to its last trial told; the held-out runs left out).
* ``trial_s_mean``: mean wall time of one trial (s), from Optuna's start and complete times.
* ``trials_pruned``, ``trials_failed``: of the trials, those stopped at a constraint and those broken.
* ``chosen_trial``: the trial exported; ``baseline_is_trial_0``: the vehicle file's own
  values were the first trial.
* ``training_objective_default`` / ``_tuned``: the objective on the training suite.
* ``heldout_objective_default``: the objective on the held-out suite with the vehicle
  file as it is; ``heldout_objective_tuned``: with the chosen trial's values;
  ``heldout_improvement``: tuned / default (target <= 0.8 for the shipped MPC example).
* ``heldout_cases_failing_default`` / ``_tuned``: held-out cases not as their suite
  expects (target 0 tuned).
* ``resumed_ok``: the stopped run exited 143 with an interrupted trial, the resumed run
  exited 0 with the full budget, flew the interrupted trials' values again (complete or
  pruned), and exported
  a vehicle file that validates and holds the chosen trial's values.
* ``wall_s_total``: wall time of both runs, held-out suite and report included.

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import TrialState

from merrow.config import load_vehicle
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.tune.setup import load_tuning, vehicle_value
from merrow.tune.study import count_budget, default_storage

optuna.logging.set_verbosity(optuna.logging.WARNING)


def _run(args: list[str], stop_after: int | None) -> tuple[int, float, str]:
    """Run ``merrow tune`` (stopped after ``stop_after`` trial lines): its exit code, search time and output."""
    started = time.perf_counter()
    process = subprocess.Popen(
        [sys.executable, "-m", "merrow", "tune", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "COLUMNS": "200"},
    )
    assert process.stdout is not None
    lines = []
    told = 0
    search_s = None
    for line in process.stdout:
        lines.append(line)
        print(line, end="", file=sys.stderr, flush=True)
        if line.startswith("trial "):
            told += 1
            if stop_after is not None and told >= stop_after:
                search_s = time.perf_counter() - started
                process.send_signal(signal.SIGTERM)
        elif line.startswith("held-out suite:") and search_s is None:
            search_s = time.perf_counter() - started
    process.wait()
    return process.returncode, search_s or (time.perf_counter() - started), "".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--file", type=Path, default=LAUNCH_CONFIGS_DIR / "tuning" / "bluerov2_mpc.yaml")
    parser.add_argument("--trials", type=int, default=None, help="budget (default: the file's)")
    parser.add_argument("--stop-after", type=int, default=4, help="trials told before the SIGTERM")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: a temporary one)")
    options = parser.parse_args()
    folder = options.out or Path(tempfile.mkdtemp(prefix="merrow-tuning-"))
    out = folder / "tune"
    tuned_file = folder / "tuned.yaml"
    base = [str(options.file), "--out", str(out), "--workers", "2"]
    if options.trials is not None:
        base += ["--trials", str(options.trials)]
    started = time.perf_counter()
    stopped_code, stopped_s, _ = _run(base, options.stop_after)
    study = optuna.load_study(study_name=load_tuning(options.file).config.name, storage=default_storage(out))
    interrupted = [t.params for t in study.get_trials() if t.state == TrialState.FAIL and "error" not in t.user_attrs]
    resumed_code, resumed_s, _ = _run([*base, "--resume", "--export", str(tuned_file)], None)
    wall = time.perf_counter() - started

    study = optuna.load_study(study_name=study.study_name, storage=default_storage(out))
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    trials = count_budget(study)
    budget = options.trials or load_tuning(options.file).config.search.trials
    complete = [t for t in study.get_trials() if t.state == TrialState.COMPLETE]
    chosen = next(t for t in complete if t.number == summary["trial"])
    tuning = load_tuning(options.file)
    exported = load_vehicle(tuned_file)
    exported_ok = all(
        abs(_value(exported, key) - chosen.params[p.label]) <= 1e-9 * max(1.0, abs(chosen.params[p.label]))
        for p in tuning.config.parameters
        for key in p.all_keys
    )
    finished = [t.params for t in study.get_trials() if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]
    reflown = all(params in finished for params in interrupted)
    durations = [
        (t.datetime_complete - t.datetime_start).total_seconds()
        for t in study.get_trials()
        if t.datetime_complete is not None and t.datetime_start is not None and t.state != TrialState.FAIL
    ]
    heldout = summary["heldout"]
    result = {
        "file": str(options.file),
        "trials": trials,
        "trials_per_hour_2_workers": round(trials / ((stopped_s + resumed_s) / 3600.0), 1),
        "trial_s_mean": round(sum(durations) / max(len(durations), 1), 1),
        "trials_pruned": summary["trials_pruned"],
        "trials_failed": summary["trials_failed"],
        "chosen_trial": summary["trial"],
        "baseline_is_trial_0": bool(study.get_trials()[0].user_attrs.get("baseline")),
        "training_objective_default": (summary["training_default"] or [None])[0],
        "training_objective_tuned": summary["training_tuned"][0],
        "heldout_objective_default": heldout["default"]["objectives"][0],
        "heldout_objective_tuned": heldout["tuned"]["objectives"][0],
        "heldout_improvement": summary["improvement"][0],
        "heldout_cases_failing_default": sum(not case["as_expected"] for case in heldout["default"]["cases"]),
        "heldout_cases_failing_tuned": sum(not case["as_expected"] for case in heldout["tuned"]["cases"]),
        "resumed_ok": stopped_code == 143
        and len(interrupted) >= 1
        and resumed_code == 0
        and trials == budget
        and reflown
        and exported_ok,
        "wall_s_total": round(wall, 1),
        "out": str(out),
    }
    print(json.dumps(result))


def _value(vehicle: Any, key: str) -> float:
    from merrow.config.overrides import config_data

    return float(vehicle_value(config_data(vehicle), key))


if __name__ == "__main__":
    main()
