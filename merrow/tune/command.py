"""The body of ``merrow tune``: run the study, compare on the held-out suite, write the report, export.

Outputs in ``--out``: ``study.db`` (the Optuna study, unless ``--storage`` names
another database), ``evaluations/<key>/cases/<case_id>/`` (each training case of each
set of values), ``heldout/default/`` and ``heldout/tuned/`` (the held-out suite with the
vehicle file's values and the chosen trial's), ``summary.json``, ``report.html`` and
``report/*.png``. Exit codes: 0 done, 1 no trial could be chosen (none met every
constraint), 2 bad input; a stop (130/143) keeps every told trial, and ``--resume``
goes on.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import optuna
from optuna.trial import FrozenTrial, TrialState
from rich.markup import escape

from merrow.check.command import cluster_client
from merrow.cli_support import console, fail
from merrow.config.errors import ConfigError
from merrow.tune.choice import ChoiceError, choose_trial, compare_heldout, summarise
from merrow.tune.export import export_vehicle
from merrow.tune.setup import Tuning
from merrow.tune.study import StudyError, count_budget, default_storage, open_study, optimise, shown_url
from merrow.tune.summary import TuningSummary

__all__ = ["EXIT_NO_TRIAL", "tune"]

EXIT_NO_TRIAL = 1
"""No trial is complete and meets every constraint."""


def _password(url: str) -> str | None:
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).password
    except Exception:  # not a URL: nothing to hide
        return None


def _values(values: Any) -> str:
    return ", ".join(f"{value:.4g}" if value is not None else "-" for value in values)


def _trial_line(trial: FrozenTrial, done: int, budget: int) -> str:
    if trial.state == TrialState.COMPLETE:
        feasible = all(value <= 0 for value in trial.constraints.values())
        what = f"[green]{_values(trial.values)}[/green]" + (
            "" if feasible else " [yellow](misses a constraint)[/yellow]"
        )
    elif trial.state == TrialState.PRUNED:
        what = f"[yellow]pruned[/yellow]: {escape(str(trial.user_attrs.get('pruned_by')))}"
    else:
        what = f"[red]failed[/red]: {escape(str(trial.user_attrs.get('error', 'interrupted')))}"
    baseline = " (the vehicle file's values)" if trial.user_attrs.get("baseline") else ""
    return f"trial {trial.number}{baseline} [{done}/{budget}]: {what}"


def _print_summary(summary: TuningSummary) -> None:
    console.print(f"chosen: trial {summary.trial} of study {escape(summary.name)!r}", highlight=False)
    for label, default, tuned, ratio in zip(
        summary.objective_labels,
        summary.heldout.default.objectives,
        summary.heldout.tuned.objectives,
        summary.improvement,
        strict=True,
    ):
        shown = "-" if ratio is None else f"{ratio:.3f}"
        console.print(
            f"  held-out {escape(label)}: default {_values([default])}, tuned {_values([tuned])} "
            f"(tuned/default {shown})",
            highlight=False,
        )
    console.print(
        f"  held-out cases not as expected: default {summary.heldout.default.failing}, "
        f"tuned {summary.heldout.tuned.failing} of {len(summary.heldout.tuned.cases)}",
        highlight=False,
    )


def tune(
    tuning: Tuning,
    out: Path,
    *,
    resume: bool = False,
    storage: str | None = None,
    workers: int = 2,
    cluster: str | None = None,
    trials: int | None = None,
    trial: int | None = None,
    export: Path | None = None,
    connect_timeout: float = 10.0,
) -> int:
    """Run ``merrow tune`` on a loaded tuning file into ``out`` (an existing folder) and give the exit code.

    Raises:
        typer.Exit: Exit 2 for a study that cannot be opened, a cluster that cannot be
            used, or an export that cannot be written.
        KeyboardInterrupt: A stop signal (told trials stay in the study).
    """
    url = storage or default_storage(out)
    shown = shown_url(url)
    # The cheap checks first: a refused command leaves no new study behind.
    problems = []
    if export is not None and export.exists():
        problems.append(f"--export {export}: the file exists; the tuned vehicle is written to a new file only")
    if trial is not None and trial < 0:
        problems.append(f"--trial: expected a trial number >= 0, got {trial}")
    if problems:
        raise fail(problems)
    client = cluster_client(cluster, connect_timeout)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study = open_study(tuning, url, resume)
    except StudyError as exc:
        if client is not None:
            client.close()
        raise fail([str(exc)]) from None
    except Exception as exc:  # SQLAlchemy: a bad URL, a database that cannot be reached
        if client is not None:
            client.close()
        reason = (str(exc).strip().splitlines() or [""])[0]
        password = _password(url)
        if password:
            reason = reason.replace(password, "***")
        raise fail([f"--storage {shown}: cannot open the study database ({type(exc).__name__}: {reason})"]) from None
    budget = tuning.config.search.trials if trials is None else trials
    console.print(
        f"tuning {escape(tuning.config.name)}: {len(tuning.config.parameters)} parameter(s), "
        f"{len(tuning.training.cases)} training case(s), {len(tuning.heldout.cases)} held-out case(s); "
        f"{count_budget(study)} of {budget} trials done; study in {escape(shown)}",
        highlight=False,
    )
    batch = tuning.config.search.batch
    if client is None and workers > batch:
        console.print(
            f"note: {workers} workers, but search.batch is {batch}: at most {batch} trial(s) run at once",
            highlight=False,
        )
    if tuning.config.search.baseline and not tuning.defaults_in_range():
        console.print(
            "note: the vehicle file's own values are not a trial (one lies outside its range, or keys tied "
            "together differ in the file); the held-out comparison still flies them",
            highlight=False,
        )
    try:
        optimise(
            tuning,
            study,
            out,
            trials=budget,
            workers=workers,
            cluster=client,
            progress=lambda t, done, total: console.print(_trial_line(t, done, total), highlight=False),
        )
        try:
            chosen = choose_trial(study, trial)
        except ChoiceError as exc:
            console.print(f"[red]no trial chosen[/red]: {escape(str(exc))}", highlight=False)
            return EXIT_NO_TRIAL
        console.print(f"held-out suite: the vehicle file's values and trial {chosen.number}'s", highlight=False)
        heldout = compare_heldout(tuning, chosen, out, workers=workers, cluster=client)
    except KeyboardInterrupt:
        console.print(
            f"[yellow]stopped[/yellow]: {count_budget(study)} trial(s) stored in {escape(shown)}; "
            "the same command with --resume goes on",
            highlight=False,
        )
        raise
    finally:
        if client is not None:
            client.close()
    summary = summarise(tuning, study, shown, chosen, heldout)
    summary.write(out)
    from merrow.tune.report import write_report

    report = write_report(out, study, summary)
    _print_summary(summary)
    console.print(
        f"report: {escape(str(report))}; open the study with: optuna-dashboard {escape(shown)}", highlight=False
    )
    if export is not None:
        try:
            written = export_vehicle(tuning, summary, export)
        except ConfigError as exc:
            raise fail(exc.problems) from None
        console.print(f"tuned vehicle file: {escape(str(written))}", highlight=False)
    return 0
