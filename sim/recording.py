"""Outputs of a simulation run: MCAP log (foxglove-sdk), states array file, summary, plot.

* ``log.mcap``: the Foxglove log of :mod:`merrow.sim.mcap_recorder` (poses, scene, depth
  points, events, raw sensors, controller, estimator and truth channels), stamped with
  the run-start epoch plus the simulated time.
* ``states.npz``: the :class:`~merrow.sim.sim_log.SimulationLog` columns.
* ``summary.json``: duration, distance, collisions, ``min_clearance`` (the smallest
  distance in m between the vehicle box and a structure, the seabed not counted, see
  :attr:`~merrow.sim.simulator.Simulator.min_clearance`), realtime factor, config names.
* ``trajectory.png``: top view and depth profile with the structure outline
  (:mod:`merrow.sim.plotting`).

:func:`record_run` runs a simulator into these outputs and, whatever happens (Ctrl-C,
an exception), closes the MCAP file properly and writes the other outputs of what was
simulated up to then, marked ``interrupted``. The file helpers (atomic writes, states,
summary) live in :mod:`merrow.sim.run_files` and the recorder in
:mod:`merrow.sim.mcap_recorder`; both are importable from here as before.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import trimesh
from foxglove.messages import LogLevel

from merrow.sim.mcap_recorder import (
    CLOCK_METADATA,
    RUN_METADATA,
    VIEWER_BODY_FRAME,
    VIEWER_WORLD_FRAME,
    McapRecorder,
    RecorderSettings,
    run_epoch,
    viewer_pose,
)
from merrow.sim.plotting import plot_trajectory
from merrow.sim.run_files import (
    Periodic,
    SnapshotSettings,
    atomic_write,
    atomic_write_text,
    file_mode,
    fix_mode,
    save_states,
    sync_folder,
    travelled_distance,
    write_summary,
)
from merrow.sim.sim_log import StepResult
from merrow.sim.simulator import Simulator
from merrow.sim.structures import seabed_mesh
from merrow.types import Trajectory

__all__ = [
    "CLOCK_METADATA",
    "MCAP_NAME",
    "PLOT_NAME",
    "RUN_METADATA",
    "STATES_NAME",
    "SUMMARY_NAME",
    "VIEWER_BODY_FRAME",
    "VIEWER_WORLD_FRAME",
    "McapRecorder",
    "Periodic",
    "RecorderSettings",
    "RunOutcome",
    "SnapshotSettings",
    "atomic_write",
    "atomic_write_text",
    "file_mode",
    "fix_mode",
    "record_run",
    "run_epoch",
    "save_states",
    "sync_folder",
    "travelled_distance",
    "viewer_pose",
    "write_summary",
]

logger = logging.getLogger(__name__)

MCAP_NAME = "log.mcap"
STATES_NAME = "states.npz"
SUMMARY_NAME = "summary.json"
PLOT_NAME = "trajectory.png"


@dataclass(frozen=True)
class RunOutcome:
    """What :func:`record_run` did.

    Attributes:
        summary: The summary written to ``summary.json``.
        interrupted: True when Ctrl-C or an exception stopped the run early.
        error: The exception that stopped it, if any (KeyboardInterrupt included).
    """

    summary: dict[str, Any]
    interrupted: bool
    error: BaseException | None


def record_run(
    simulator: Simulator,
    duration: float,
    out_dir: str | Path,
    reference: Trajectory | None = None,
    progress: Callable[[float], None] | None = None,
    names: dict[str, str] | None = None,
    settings: RecorderSettings | None = None,
    snapshots: SnapshotSettings | None = None,
    after_step: Callable[[], None] | None = None,
    before_outputs: Callable[[], None] | None = None,
    epoch: float | None = None,
) -> RunOutcome:
    """Run a simulator and write the four outputs into ``out_dir``.

    Ctrl-C (KeyboardInterrupt, SIGTERM included) and exceptions raised during the run
    are caught: the MCAP file is closed properly, ``states.npz``, ``summary.json`` (with
    ``"interrupted": true`` and the error) and the plot hold what was simulated up to
    then, and the exception is returned in the outcome for the caller to report. While
    the run goes, ``summary.json`` (``"complete": false``) and ``states.npz`` are
    rewritten atomically every few simulated seconds, so a killed run leaves them too.

    Args:
        simulator: A simulator (set up here if it is not yet).
        duration: Simulated time (s).
        out_dir: Output folder (created).
        reference: Trajectory for the controller.
        progress: Called with the simulated time as the run advances.
        names: Extra names for the summary (scenario file, controller, estimator, ...).
        settings: MCAP recording settings.
        snapshots: How often the summary and the states are rewritten during the run.
        after_step: Called after every simulator step; may raise KeyboardInterrupt to stop
            the run between two steps (e.g. on a stop signal).
        before_outputs: Called when the run ended, before the final outputs are written
            (e.g. to stop signals from interrupting those).
        epoch: The run-start epoch of the log (Unix s, see :class:`McapRecorder`); None
            reads the wall clock once.

    Returns:
        The outcome.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not simulator.ready:
        simulator.setup()
    meshes: dict[str, trimesh.Trimesh] = {}
    if simulator.scene is not None:
        meshes = simulator.scene.structure_meshes()
    recorder = McapRecorder(out / MCAP_NAME, settings, epoch)
    recorder.attach(simulator, {"run_kind": "sim", **(names or {})})
    snapshots = snapshots or SnapshotSettings()
    thrusters = [th.name for th in simulator.scenario.vehicle.thrusters]
    error: BaseException | None = None
    wall_start = time.perf_counter()

    def summary_now(error: BaseException | None, complete: bool) -> dict[str, Any]:
        wall = time.perf_counter() - wall_start
        log = simulator.log
        simulated = float(log.states["t"][-1] + simulator.dt) if log.states.size else 0.0
        return {
            "scenario": simulator.scenario.name,
            "vehicle": simulator.scenario.vehicle.name,
            "seed": simulator.seed,
            "requested_duration": float(duration),
            "duration": simulated,
            "steps": int(log.states.size),
            "distance": travelled_distance(log.states["eta"]),
            "collisions": len(log.collisions),
            "collision_details": [
                {"t": c.t, "what": c.what, "penetration": c.penetration, "position": [float(v) for v in c.position]}
                for c in log.collisions
            ],
            # m, vehicle box to the nearest structure; null without contact checks
            "min_clearance": simulator.min_clearance,
            "wall_time": wall,
            "realtime_factor": simulated / wall if wall > 0 else None,
            "complete": complete,
            "interrupted": error is not None,
            "error": None if error is None else f"{type(error).__name__}: {error}",
            **(names or {}),
        }

    summary_due = Periodic(snapshots.metrics_period, simulator.t)
    states_due = Periodic(snapshots.states_period, simulator.t)

    def listener(result: StepResult) -> None:
        recorder(result)
        if summary_due.due(result.t):
            write_summary(out / SUMMARY_NAME, summary_now(None, complete=False))
        if states_due.due(result.t):
            save_states(out / STATES_NAME, simulator.log, thrusters)
        if after_step is not None:
            after_step()

    try:
        scene_meshes = dict(meshes)
        if simulator.scene is not None and simulator.scene.seabed_depth is not None:
            scene_meshes["seabed"] = seabed_mesh(simulator.scene.seabed_depth, simulator.scenario.bounds)
        recorder.write_scene(scene_meshes, simulator.t)
        recorder.write_event(simulator.t, f"simulation of {simulator.scenario.name} started (seed {simulator.seed})")
        simulator.run(duration, reference, progress=progress, listener=listener)
        recorder.write_event(simulator.t, "simulation finished")
    except (KeyboardInterrupt, Exception) as exc:  # leave readable outputs whatever stopped the run
        error = exc
        if isinstance(exc, KeyboardInterrupt):
            reason = f"interrupted ({exc.args[0] if exc.args and exc.args[0] != 'SIGINT' else 'Ctrl-C'})"
        else:
            reason = f"stopped by {type(exc).__name__}: {exc}"
        logger.info("simulation %s at t=%.2f s", reason, simulator.t)
        try:
            recorder.write_event(simulator.t, f"simulation {reason}", LogLevel.Error)
        except Exception:  # the recorder itself may be what failed
            logger.exception("could not log the interruption")
    finally:
        if before_outputs is not None:
            before_outputs()
        recorder.close()
        summary = summary_now(error, complete=True)
        log = simulator.log
        save_states(out / STATES_NAME, log, thrusters)
        write_summary(out / SUMMARY_NAME, summary)
        try:
            seabed = simulator.scene.seabed_depth if simulator.scene is not None else None
            title = f"{simulator.scenario.name}: {summary['duration']:.1f} s"
            plot_trajectory(out / PLOT_NAME, log, meshes, reference, title=title, seabed_depth=seabed)
        except Exception:  # a plot must never hide the run's data
            logger.exception("could not draw the trajectory plot")
    return RunOutcome(summary=summary, interrupted=error is not None, error=error)
