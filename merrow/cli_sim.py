"""The ``merrow sim`` command: the closed-loop simulator on a scenario (registered in :mod:`merrow.cli`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Optional

import typer
from rich.markup import escape

from merrow import __version__
from merrow.cli_logs import epoch_problems
from merrow.cli_support import (
    LogEpochOption,
    SetOption,
    console,
    exit_on_error,
    fail,
    long_running,
    output_folder,
    require_extra,
)
from merrow.config import ConfigError, load_scenario
from merrow.config.overrides import write_resolved
from merrow.signals import checkpoint, hold_signals

if TYPE_CHECKING:
    from merrow.types import Trajectory

__all__ = ["sim"]


@long_running
def sim(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (YAML).")],
    duration: Annotated[float, typer.Option(help="Simulated time (s).")] = 60.0,
    out: Annotated[
        Path, typer.Option(help="Output folder for log.mcap, states.npz, summary.json, trajectory.png.")
    ] = Path("sim_out"),
    controller: Annotated[str, typer.Option(help="Controller: pd or mpc (merrow.wiring).")] = "pd",
    estimator: Annotated[
        str, typer.Option(help="Estimator: truth (the controller sees the true state) or ekf (merrow.wiring).")
    ] = "truth",
    seed: Annotated[Optional[int], typer.Option(help="Seed of every random source; default: the scenario's.")] = None,
    trajectory: Annotated[
        Optional[Path],
        typer.Option(
            help="Reference to fly: a CSV of t,x,y,z,yaw (NED m, yaw in rad; or yaw_deg) or a run's states.npz. "
            "The vehicle starts at its first pose. Default: one orbit of the structures."
        ),
    ] = None,
    log_epoch: LogEpochOption = None,
    overrides: SetOption = None,
) -> None:
    """Run the closed-loop simulator on a scenario and write its outputs.

    With ``--trajectory`` the vehicle starts at the file's first pose and flies it as a
    time-indexed reference (no planning, no collision check: ``merrow check`` does
    those). Without it the vehicle orbits the structures once at its start distance
    and depth, facing them. Ctrl-C (exit 130) or SIGTERM (exit 143) stops the run and
    still writes readable outputs.
    """
    require_extra("sim", "merrow sim")
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from merrow.check.references import read_trajectory
    from merrow.control.mpc import MPCController
    from merrow.sim.recording import record_run
    from merrow.sim.references import default_orbit
    from merrow.sim.simulator import Simulator, SimulatorSettings
    from merrow.wiring import controller_rate, make_controller, make_estimator

    start: list[str] = []
    recorded: Trajectory | None = None
    if trajectory is not None:
        try:
            recorded = read_trajectory(trajectory)
        except (OSError, ValueError) as exc:
            raise fail([f"--trajectory: {trajectory}: {exc}"]) from None
        x, y, z, yaw = (float(v) for v in recorded.poses[0])
        start = [
            f"initial_pose.position=[{x!r}, {y!r}, {z!r}]",
            f"initial_pose.rpy_deg=[0.0, 0.0, {math.degrees(yaw)!r}]",
        ]
    try:
        config = load_scenario(scenario, [*(overrides or ()), *start])
    except ConfigError as exc:
        raise fail(exc.problems) from None
    problems = []
    if not (duration > 0 and math.isfinite(duration)):
        problems.append(f"--duration: expected a finite number of seconds > 0, got {duration}")
    problems += epoch_problems(log_epoch)
    reference: Trajectory | None = recorded
    if reference is None:
        try:
            reference = default_orbit(config)
        except ValueError as exc:
            problems.append(f"{scenario}: {exc}")
    simulator = Simulator(
        config, seed=seed, settings=SimulatorSettings(controller_rate=controller_rate(controller, config))
    )
    try:
        simulator.controller = make_controller(controller, config, simulator.model)
    except ValueError as exc:
        problems.append(f"--{exc}")
    if isinstance(simulator.controller, MPCController):
        simulator.controller.trajectory = reference  # the MPC previews the reference over its horizon
    try:
        simulator.estimator = make_estimator(estimator, config, simulator.model)
    except ValueError as exc:
        problems.append(f"--{exc}")
    if problems:
        raise fail(problems)
    output_folder(out)
    write_resolved(config, out, __version__)
    names = {
        "scenario_file": str(scenario),
        "controller": controller,
        "estimator": estimator,
        "merrow_version": __version__,
    }
    columns = (
        TextColumn("[bold]sim[/bold]"),
        BarColumn(),
        TextColumn("{task.completed:.1f}/{task.total:.1f} s"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task("sim", total=duration)
        outcome = record_run(
            simulator,
            duration,
            out,
            reference,
            progress=lambda t: bar.update(task, completed=t),
            names=names,
            after_step=checkpoint,
            before_outputs=hold_signals,
            epoch=log_epoch,
        )
    summary = outcome.summary
    console.print(
        f"{'[yellow]interrupted[/yellow]' if outcome.interrupted else '[green]done[/green]'}: "
        f"{summary['duration']:.1f} s simulated, "
        f"{summary['distance']:.1f} m travelled, {summary['collisions']} collision(s), "
        f"{summary['realtime_factor'] or 0:.0f}x real time; outputs in {escape(str(out))}",
        highlight=False,
    )
    exit_on_error(outcome.error, "simulation", summary["duration"])
