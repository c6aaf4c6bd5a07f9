"""The ``merrow`` command line.

Every command reports bad input as one line per problem naming file, key and
expectation, and exits with code 2; it never shows a traceback for a config error.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Optional

import typer
from rich.markup import escape

from merrow import __version__
from merrow.cli_logs import epoch_problems as _epoch_problems
from merrow.cli_logs import replay
from merrow.cli_sim import sim
from merrow.cli_support import (
    LogEpochOption,
    OriginOption,
    PublicViewOption,
    SetOption,
    TokenFileOption,
    TokenOption,
    console,
    console_access,
    exit_on_error,
    fail,
    long_running,
    output_folder,
    require_extra,
)
from merrow.cli_tune import tune
from merrow.config import ConfigError, MissionConfig, load_config
from merrow.config.overrides import write_resolved
from merrow.signals import checkpoint, hold_signals

if TYPE_CHECKING:
    from merrow.console import AccessSettings

app = typer.Typer(
    help="merrow: shared-autonomy underwater inspection.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """merrow: shared-autonomy underwater inspection."""


@app.command()
def validate(
    files: Annotated[list[Path], typer.Argument(help="Launch config files (vehicle, scenario, mission or runtime).")],
    overrides: SetOption = None,
) -> None:
    """Check launch config files without running anything; report every error found."""
    problems: list[str] = []
    for file in files:
        try:
            config = load_config(file, overrides=overrides or ())
        except ConfigError as exc:
            problems.extend(exc.problems)
        else:
            console.print(
                f"[green]ok[/green] {escape(str(file))} ({config.kind} '{escape(config.name)}')", highlight=False
            )
    if problems:
        raise fail(problems)


app.command()(sim)


@app.command()
@long_running
def mission(
    mission_file: Annotated[
        Optional[Path],
        typer.Argument(metavar="MISSION", help="Mission file (YAML); default: the built-in gravity-base inspection."),
    ] = None,
    out: Annotated[
        Path, typer.Option(help="Output folder for metrics.json, plots, map.bt, states.npz and log.mcap.")
    ] = Path("mission_out"),
    time_limit: Annotated[
        Optional[float], typer.Option(help="Override the mission's time limit (simulated s).")
    ] = None,
    seed: Annotated[Optional[int], typer.Option(help="Override the mission's seed.")] = None,
    strategy: Annotated[
        Optional[str], typer.Option(help="Override the strategy: shared_autonomy, classic_frontier or greedy_nbv.")
    ] = None,
    with_console: Annotated[
        bool, typer.Option("--console", help="Serve the operator console and let it command every vehicle.")
    ] = False,
    host: Annotated[
        str, typer.Option(help="Console interface (the page and websocket check Host and Origin on every bind).")
    ] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Console TCP port.")] = 8080,
    token: TokenOption = None,
    token_file: TokenFileOption = None,
    public_view: PublicViewOption = False,
    origins: OriginOption = None,
    speed: Annotated[
        Optional[float],
        typer.Option(help="Simulated s per wall s; default 1 with the console, as fast as possible without."),
    ] = None,
    log_epoch: LogEpochOption = None,
    overrides: SetOption = None,
) -> None:
    """Run a simulated inspection mission to its end (or its time limit) and write its results.

    The operator named in the mission file commands it; with none, the robot goes
    autonomous after each timeout. With --console the operator console commands it,
    paced to real time. A mission with a ``fleet:`` section runs every vehicle listed.
    Ctrl-C (exit 130) or SIGTERM (exit 143) stops the mission and still writes the
    results of what was done.
    """
    require_extra("sim", "merrow mission")
    if with_console:
        require_extra("console", "merrow mission --console")
    from rich.progress import BarColumn, Progress, TextColumn

    from merrow.config import default_mission_path, load_mission
    from merrow.mission import MissionRunner, write_outputs
    from merrow.run_log import close_mission_log, open_mission_log
    from merrow.snapshots import MissionJournal

    path = mission_file or default_mission_path()
    settings = list(overrides or ())
    problems = []
    if token is not None:
        problems.append(
            "--token: a token on the command line is visible to every local user; "
            "use MERROW_CONSOLE_TOKEN or --token-file PATH (mode 600)"
        )
    if time_limit is not None:
        if not (time_limit > 0 and math.isfinite(time_limit)):
            problems.append(f"--time-limit: expected a finite number of seconds > 0, got {time_limit}")
        settings.append(f"time_limit={time_limit!r}")
    if seed is not None:
        settings.append(f"seed={seed}")
    if strategy is not None:
        settings.append(f"autonomy.strategy={strategy}")
    if speed is not None and not (speed > 0 and math.isfinite(speed)):
        problems.append(f"--speed: expected simulated seconds per wall second > 0, got {speed}")
    problems += _epoch_problems(log_epoch)
    if problems:
        raise fail(problems)
    access = console_access(token_file, public_view, origins) if with_console else None
    try:
        config = load_mission(path, settings)
    except ConfigError as exc:
        raise fail(exc.problems) from None
    if config.operator.type == "console" and not with_console:
        raise fail(
            [f"{path}: operator.type: 'console' needs `merrow mission {path} --console` (or `merrow console {path}`)"]
        )
    output_folder(out)
    write_resolved(config, out, __version__)
    if with_console or config.fleet is not None:
        _run_fleet(
            config,
            path,
            out,
            with_console,
            host,
            port,
            access,
            speed if speed is not None else (1.0 if with_console else None),
            log_epoch,
        )
        return
    try:
        runner = MissionRunner(config)
        runner.setup()
    except ValueError as exc:
        raise fail([f"{path}: {exc}"]) from None
    out.mkdir(parents=True, exist_ok=True)
    recorder = open_mission_log(runner, out / "log.mcap", log_epoch)
    journal = MissionJournal(runner, out)
    error: BaseException | None = None
    columns = (
        TextColumn("[bold]mission[/bold]"),
        BarColumn(),
        TextColumn(
            "{task.completed:.0f}/{task.total:.0f} s  coverage {task.fields[coverage]:5.1f} %  {task.fields[mode]}"
        ),
    )
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task("mission", total=config.time_limit, coverage=0.0, mode="")
        try:
            while not runner.done:
                runner.step()
                journal.after_tick()
                checkpoint()
                bar.update(
                    task,
                    completed=runner.t,
                    coverage=100 * runner.coverage.fraction,
                    mode=runner.engine.arbiter.mode.value,
                )
        except (KeyboardInterrupt, Exception) as exc:  # keep the results of what was done
            error = exc
        finally:
            hold_signals()
            journal.close()
            close_mission_log(runner, recorder)
            metrics = write_outputs(runner, out, error)
    t95 = metrics["time_to_95_s"]
    console.print(
        f"{'[yellow]interrupted[/yellow]' if error else '[green]done[/green]'}: "
        f"{metrics['finish_reason']} after {metrics['duration_s']:.0f} s; "
        f"coverage {100 * metrics['coverage_final']:.1f} %"
        + (f" (95 % at {t95:.0f} s)" if t95 is not None else "")
        + f", {metrics['path_length_m']:.0f} m flown, {metrics['collisions']} collision(s), "
        f"{metrics['realtime_factor'] or 0:.0f}x real time; results in {escape(str(out))}",
        highlight=False,
    )
    exit_on_error(error, "mission", metrics["duration_s"])


def _run_fleet(
    config: MissionConfig,
    path: Path,
    out: Path,
    with_console: bool,
    host: str,
    port: int,
    access: Optional[tuple[str, "AccessSettings"]],
    speed: Optional[float],
    log_epoch: Optional[float] = None,
) -> None:
    """Run a mission's vehicles (a fleet of one without a ``fleet:`` section), with the console if asked.

    Each vehicle's log goes into its folder (``out/NAME/log.mcap``; ``out/log.mcap`` for a
    fleet of one), all with the same run-start epoch.
    """
    import json

    from merrow.console import OperatorConsole
    from merrow.fleet import FleetRunner, fleet_names, run_live
    from merrow.mission import write_outputs
    from merrow.planner.operators import Operator, QueueOperator
    from merrow.run_log import close_mission_log, open_mission_log
    from merrow.sim.recording import atomic_write_text, run_epoch
    from merrow.snapshots import FleetJournal

    queues = {name: QueueOperator(name) for name in fleet_names(config)} if with_console else {}
    console_server = None
    if with_console and access is not None:
        try:
            token, access_settings = access
            console_server = OperatorConsole(queues, host=host, port=port, token=token, access_settings=access_settings)
        except ValueError as exc:
            raise fail([f"--host/--port: {exc}"]) from None
    try:
        operators: dict[str, Operator] = dict(queues)
        fleet = FleetRunner(config, operators)
        fleet.setup()
    except ValueError as exc:
        raise fail([f"{path}: {exc}"]) from None
    epoch = run_epoch(log_epoch)
    several = len(fleet.runners) > 1
    recorders = {
        name: open_mission_log(runner, (out / name if several else out) / "log.mcap", epoch, name)
        for name, runner in fleet.runners.items()
    }
    if console_server is not None:
        try:
            console_server.setup()
        except OSError as exc:
            for recorder in recorders.values():
                recorder.close()
            raise fail([f"--host/--port: cannot serve the console on {host}:{port} ({exc})"]) from None
        # Printed once, as Jupyter does: opening this URL unlocks the console.
        console.print(f"operator console: {console_server.url}", highlight=False, soft_wrap=True)
    error: BaseException | None = None
    journal = FleetJournal(fleet, out)

    def after_tick(t: float, coverage: float) -> None:
        journal.after_tick()
        checkpoint()

    try:
        if console_server is not None:
            metrics = run_live(fleet, console_server, speed, progress=after_tick)
        else:
            metrics = fleet.run(progress=after_tick)
    except (KeyboardInterrupt, Exception) as exc:  # keep the results of what was done
        error = exc
        metrics = fleet.metrics()
    finally:
        hold_signals()
        journal.close()
        for name, recorder in recorders.items():
            close_mission_log(fleet.runners[name], recorder)
        if console_server is not None:
            metrics_actions = [vars(a) for a in console_server.actions]
            console_server.close()
        else:
            metrics_actions = []
    out.mkdir(parents=True, exist_ok=True)
    for name, runner in fleet.runners.items():
        write_outputs(runner, out / name if len(fleet.runners) > 1 else out, error)
    metrics["console_actions"] = metrics_actions
    metrics["complete"] = True
    metrics["interrupted"] = error is not None
    atomic_write_text(out / "fleet_metrics.json", json.dumps(metrics, indent=2, default=str) + "\n")
    t95 = metrics["time_to_95_s"]
    console.print(
        f"{'[yellow]interrupted[/yellow]' if error else '[green]done[/green]'}: "
        f"{len(fleet.runners)} vehicle(s), {metrics['duration_s']:.0f} s; "
        f"coverage {100 * metrics['coverage_final']:.1f} %"
        + (f" (95 % at {t95:.0f} s)" if t95 is not None else "")
        + f", {metrics['collisions']} collision(s), {metrics['vehicle_contacts']} vehicle contact(s); "
        f"results in {escape(str(out))}",
        highlight=False,
    )
    exit_on_error(error, "mission", metrics["duration_s"])


@app.command(name="vehicle")
@long_running
def vehicle_command(
    runtime_file: Annotated[Path, typer.Argument(metavar="RUNTIME", help="Runtime file (YAML, kind: runtime).")],
    out: Annotated[
        Path,
        typer.Option(help="Output folder for metrics.json, events.jsonl, control.npz, states.npz, map.bt, log.mcap."),
    ] = Path("vehicle_out"),
    duration: Annotated[Optional[float], typer.Option(help="Override the run's duration (s).")] = None,
    log_epoch: LogEpochOption = None,
    overrides: SetOption = None,
) -> None:
    """Fly a runtime file's mission against its vehicle through the vehicle runtime and write the results.

    Estimation at the IMU rate, control at the configured rate and autonomy at 1-2 Hz, with
    deadline statistics and failsafes; SIGINT (exit 130) or SIGTERM (exit 143) leaves the
    vehicle holding or disarmed as configured and still writes the results.
    """
    require_extra("sim", "merrow vehicle with the simulated vehicle")
    from merrow.config import load_runtime
    from merrow.vehicle_run import run_vehicle

    settings = list(overrides or ())
    if duration is not None:
        if not (duration > 0 and math.isfinite(duration)):
            raise fail([f"--duration: expected a finite number of seconds > 0, got {duration}"])
        settings.append(f"duration={duration!r}")
    if _epoch_problems(log_epoch):
        raise fail(_epoch_problems(log_epoch))
    try:
        config = load_runtime(runtime_file, settings)
    except ConfigError as exc:
        raise fail(exc.problems) from None
    output_folder(out)
    write_resolved(config, out, __version__)

    def progress(runtime: Any) -> None:
        stats = runtime.control_stats
        console.print(
            f"t={runtime.mission_time():6.1f} s  control ticks {stats.ticks}  overruns {stats.overruns}  "
            f"failsafe {runtime.supervisor.action}",
            highlight=False,
        )

    try:
        metrics = run_vehicle(config, out, checkpoint, progress, log_epoch)
    except KeyboardInterrupt:
        raise
    except Exception as exc:
        console.print(f"[red]error:[/red] merrow vehicle: {type(exc).__name__}: {escape(str(exc))}", highlight=False)
        raise typer.Exit(1) from None
    console.print(
        f"[green]done[/green]: {metrics['duration_s']:.0f} s, control {metrics['control_rate_hz'] or 0:.2f} Hz "
        f"(jitter p99 {metrics['control_period_jitter_ms_p99'] or 0:.2f} ms, {metrics['deadline_overruns']} overruns), "
        f"coverage {100 * (metrics['coverage_final'] or 0):.1f} %; results in {escape(str(out))}",
        highlight=False,
    )


@app.command(name="console")
@long_running
def console_command(
    mission_file: Annotated[
        Optional[Path],
        typer.Argument(metavar="MISSION", help="Mission file (YAML); default: the built-in gravity-base inspection."),
    ] = None,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("mission_out"),
    host: Annotated[
        str, typer.Option(help="Console interface (the page and websocket check Host and Origin on every bind).")
    ] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Console TCP port.")] = 8080,
    token: TokenOption = None,
    token_file: TokenFileOption = None,
    public_view: PublicViewOption = False,
    origins: OriginOption = None,
    speed: Annotated[float, typer.Option(help="Simulated s per wall s.")] = 1.0,
    log_epoch: LogEpochOption = None,
    overrides: SetOption = None,
) -> None:
    """Short form of `merrow mission MISSION --console`: run a mission with the operator console."""
    mission(
        mission_file,
        out,
        None,
        None,
        None,
        True,
        host,
        port,
        token,
        token_file,
        public_view,
        origins,
        speed,
        log_epoch,
        overrides,
    )


@app.command()
def recover(
    path: Annotated[Path, typer.Argument(metavar="LOG.mcap|RUN_FOLDER", help="A cut-off MCAP log, or a run's folder.")],
    out: Annotated[
        Optional[Path],
        typer.Option(help="Write the recovered MCAP here (default: replace it, keeping the original as .partial)."),
    ] = None,
) -> None:
    """Make the outputs of a killed run readable.

    Recovers the MCAP log and metrics.json (from its snapshot and events.jsonl), and
    checks map.bt and states.npz.
    """
    from merrow.recover import NotMcapError, recover_mcap, recover_run

    if path.is_dir():
        if out is not None:
            raise fail(["--out: only for an MCAP file, not a run folder"])
        reports = recover_run(path)
        if not reports:
            raise fail([f"{path}: no run outputs found (log.mcap, metrics.json, summary.json, events.jsonl)"])
        unreadable = []
        for report in reports:
            for line in report.findings:
                console.print(f"{escape(str(report.folder))}: {escape(line)}", highlight=False, soft_wrap=True)
            unreadable += [f"{report.folder / name}" for name, ok in report.readable.items() if not ok]
        if unreadable:
            listed = escape(", ".join(unreadable))
            console.print(f"[yellow]not readable:[/yellow] {listed}", highlight=False, soft_wrap=True)
            raise typer.Exit(1)
        return
    if not path.exists():
        raise fail([f"{path}: no such file or folder"])
    try:
        result = recover_mcap(path, out)
    except NotMcapError as exc:
        raise fail([str(exc)]) from None
    except OSError as exc:
        raise fail([f"{out or path}: cannot write ({exc.strerror or exc})"]) from None
    if result.valid and result.output is None:
        console.print(
            f"[green]valid[/green]: {escape(str(path))} reads whole "
            f"({result.messages} messages, {result.channels} channels); nothing to recover",
            highlight=False,
        )
        return
    kept = f"; the original is kept as {escape(str(result.partial))}" if result.partial is not None else ""
    cut = f" (the file was cut off: {escape(result.stopped_by)})" if result.stopped_by else ""
    console.print(
        f"[green]recovered[/green] {result.messages} messages on {result.channels} channels "
        f"from {escape(str(path))}{cut} into {escape(str(result.output))}{kept}",
        highlight=False,
        soft_wrap=True,
    )


app.command()(replay)
app.command()(tune)


@app.command()
@long_running
def check(
    suite_file: Annotated[Path, typer.Argument(metavar="SUITE", help="Suite file (YAML, kind: suite).")],
    out: Annotated[
        Path, typer.Option(help="Output folder: report.json, junit.xml, report.md, report.html, cases/<case_id>/.")
    ] = Path("check_out"),
    workers: Annotated[
        Optional[int], typer.Option(help="Local worker processes (1: in this process); default: the CPUs available.")
    ] = None,
    cluster: Annotated[
        Optional[str],
        typer.Option(
            metavar="tcp://HOST:8786",
            envvar="DASK_SCHEDULER_ADDRESS",
            help="Run the cases on the workers of this Dask scheduler (they need the same merrow installed).",
        ),
    ] = None,
    fresh: Annotated[
        bool, typer.Option("--fresh", help="Run every case again instead of reusing the results stored in --out.")
    ] = False,
    overrides: SetOption = None,
) -> None:
    """Run a suite's cases in the closed-loop simulator, judge each against its criteria and write the reports.

    Exit code 0 when every case is as expected (a case that must fail failed with its
    reason), 1 when any is not, 2 for bad input. Ctrl-C (exit 130) or SIGTERM (exit 143)
    keeps the results stored so far; the same command resumes from them, and reuses the
    result of every case whose spec did not change.
    """
    require_extra("sim", "merrow check")
    if cluster:
        require_extra("check", "merrow check --cluster")
    from merrow.check.command import check_cases, default_workers, worker_problem

    count = default_workers() if workers is None else workers
    problem = worker_problem(count)
    if problem is not None:
        raise fail([problem])
    from merrow.check.suite import load_suite

    try:
        suite = load_suite(suite_file, overrides or ())
    except ConfigError as exc:
        raise fail(exc.problems) from None
    output_folder(out)
    code = check_cases(suite.name, suite.cases, out, workers=count, cluster=cluster or None, resume=not fresh)
    if code:
        raise typer.Exit(code)


@app.command()
def tree() -> None:
    """Print the mission's behaviour tree."""
    from merrow.planner.behaviour import build_tree, render

    typer.echo(render(build_tree()))


def main() -> None:
    """Entry point of the ``merrow`` console script."""
    app()
