"""The ``merrow tune`` command: an Optuna study of a vehicle file's settings over suites (registered in merrow.cli)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from merrow.cli_support import SetOption, fail, long_running, output_folder, require_extra
from merrow.config import ConfigError, load_config
from merrow.config.tuning import TuningConfig

__all__ = ["tune"]


@long_running
def tune(
    tuning_file: Annotated[Path, typer.Argument(metavar="TUNING", help="Tuning file (YAML, kind: tuning).")],
    out: Annotated[
        Path,
        typer.Option(help="Output folder: study.db, summary.json, report.html, report/, heldout/, evaluations/."),
    ] = Path("tune_out"),
    resume: Annotated[
        bool, typer.Option("--resume", help="Go on with the study stored in --out (or --storage) of this tuning file.")
    ] = False,
    storage: Annotated[
        Optional[str],
        typer.Option(
            metavar="URL",
            help="The study's database: any SQLAlchemy URL (postgresql://...); default: sqlite:///OUT/study.db.",
        ),
    ] = None,
    workers: Annotated[
        Optional[int],
        typer.Option(help="Local worker processes for the trials (at most search.batch at once); default: the CPUs."),
    ] = None,
    cluster: Annotated[
        Optional[str],
        typer.Option(
            metavar="tcp://HOST:8786",
            envvar="DASK_SCHEDULER_ADDRESS",
            help="Run the trials on the workers of this Dask scheduler (they need the same merrow installed).",
        ),
    ] = None,
    trials: Annotated[Optional[int], typer.Option(help="Trials in all (default: the file's search.trials).")] = None,
    trial: Annotated[
        Optional[int], typer.Option(help="Export this trial instead of the best (a point of the Pareto front).")
    ] = None,
    export: Annotated[
        Optional[Path], typer.Option(metavar="VEHICLE.yaml", help="Write a new vehicle file with the chosen values.")
    ] = None,
    overrides: SetOption = None,
) -> None:
    """Tune a vehicle file's controller and estimator settings with an Optuna study over case suites.

    Each trial flies the training suite with its values; the chosen trial and the vehicle
    file's own values are then compared on the held-out suite. Exit code 0 when done, 1
    when no trial met every constraint, 2 for bad input. Ctrl-C (130) or SIGTERM (143)
    keeps every finished trial; the same command with --resume goes on.
    """
    require_extra("sim", "merrow tune")
    require_extra("tune", "merrow tune")
    if cluster:
        require_extra("check", "merrow tune --cluster")
    from merrow.check.command import default_workers, worker_problem

    count = default_workers() if workers is None else workers
    problems = [problem for problem in [worker_problem(count)] if problem]
    if trials is not None and trials < 1:
        problems.append(f"--trials: expected a whole number >= 1, got {trials}")
    if problems:
        raise fail(problems)
    from merrow.tune.setup import load_tuning

    try:
        config = load_config(tuning_file, "tuning", overrides or ())
        assert isinstance(config, TuningConfig)
        tuning = load_tuning(tuning_file, config)
    except ConfigError as exc:
        raise fail(exc.problems) from None
    output_folder(out)
    from merrow.tune.command import tune as run_tuning

    code = run_tuning(
        tuning,
        out,
        resume=resume,
        storage=storage,
        workers=count,
        cluster=cluster or None,
        trials=trials,
        trial=trial,
        export=export,
    )
    if code:
        raise typer.Exit(code)
