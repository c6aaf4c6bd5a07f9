"""A simulated inspection mission: the simulator, the full stack and the metrics.

:class:`MissionRunner` wires one :class:`merrow.sim.simulator.Simulator` (vehicle,
current, sensors, controller and estimator) to one
:class:`merrow.planner.engine.AutonomyEngine`: depth frames go into the map at the
*estimated* camera pose, the engine's reference drives the controller, and the
coverage of the true structure surface is measured from the *true* camera poses.
Lifecycle: ``__init__`` builds, :meth:`setup` connects, :meth:`step` advances one
autonomy tick (:meth:`step_simulator` and :meth:`tick_engine` are its two halves),
:meth:`run` goes to the end; :func:`write_outputs` saves the results.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from scipy.spatial import cKDTree

from merrow import __version__
from merrow.config import MissionConfig
from merrow.control.vehicle_model import VehicleModel
from merrow.frames import Pose
from merrow.mapping.occupancy import OccupancyMap
from merrow.planner.engine import AutonomyEngine
from merrow.planner.operators import NoOperator, Operator, ScriptedOperator
from merrow.provenance import source_revision
from merrow.sim.coverage import CoverageTracker
from merrow.sim.sim_log import StepResult
from merrow.sim.simulator import Simulator, SimulatorSettings
from merrow.types import CameraIntrinsics, DepthFrame, ReferenceSample, VehicleState
from merrow.wiring import controller_rate, make_controller, make_estimator, mission_autonomy

logger = logging.getLogger(__name__)

TICK_PERIOD = 0.5
"""Seconds of mission time between two ticks of the autonomy engine."""
COVERAGE_SPACING = 0.25
"""Spacing (m) of the ground-truth surface samples coverage is measured on."""


class _EngineReference:
    """The engine's reference as a :class:`merrow.types.Trajectory` for the simulator."""

    def __init__(self, engine: AutonomyEngine) -> None:
        self._engine = engine

    @property
    def start_time(self) -> float:
        """Always 0: the reference spans the whole mission."""
        return 0.0

    @property
    def duration(self) -> float:
        """Unbounded."""
        return math.inf

    def sample(self, t: float) -> ReferenceSample:
        """The engine's reference at ``t``."""
        return self._engine.reference(t)


def make_operator(config: MissionConfig) -> Operator:
    """The operator a mission config names (``none`` or ``scripted``).

    Raises:
        ValueError: for ``console`` (built by the console itself) or a bad timeline.
    """
    operator = config.operator
    if operator.type == "none":
        return NoOperator()
    if operator.type == "scripted":
        assert operator.timeline is not None
        return ScriptedOperator.from_file(operator.timeline)
    raise ValueError("operator.type 'console': start the mission with `merrow mission --console`")


def make_engine(
    config: MissionConfig,
    operator: Operator,
    model: VehicleModel,
    intrinsics: CameraIntrinsics,
    camera_mount: Pose,
    start: VehicleState | None = None,
    occupancy_map: OccupancyMap | None = None,
) -> AutonomyEngine:
    """The autonomy engine of a mission.

    Built from its sections, the scenario's bounds and seabed and the mission seed,
    started at ``start`` (the scenario's initial pose at rest when None).
    """
    scenario = config.scenario
    if start is None:
        eta = np.zeros(6)
        eta[:3] = scenario.initial_pose.position
        eta[3:] = np.radians(scenario.initial_pose.rpy_deg)
        start = VehicleState(eta=eta)
    tilt = scenario.sensors.depth_camera.tilt
    return AutonomyEngine(
        mission_autonomy(config),
        config.mapping,
        config.motion,
        operator=operator,
        model=model,
        intrinsics=intrinsics,
        camera_mount=camera_mount,
        camera_pitch_limits=None if tilt is None else tilt.pitch_limits,
        bounds=scenario.bounds,
        start=start,
        seabed_depth=scenario.water.depth if scenario.water.seabed else None,
        seed=config.seed,
        occupancy_map=occupancy_map,
    )


@dataclass
class MissionRunner:
    """Runs one simulated mission.

    Attributes:
        config: The mission.
        operator: Who commands it (from the config when None).
        seed: Seed of the simulator's random sources (the scenario's when None); the
            autonomy uses ``config.seed``.
        simulator: The simulator (after :meth:`setup`).
        engine: The autonomy engine (after :meth:`setup`).
        coverage: Coverage of the true surface (after :meth:`setup`).
        min_clearance: Smallest distance between the vehicle centre and the true
            structure surface so far (m).
        wall_time: Wall-clock seconds spent simulating and ticking (listeners, e.g. a
            recorder or the pacing of a live run, not counted).
    """

    config: MissionConfig
    operator: Operator | None = None
    seed: int | None = None
    simulator: Simulator = field(init=False)
    engine: AutonomyEngine = field(init=False)
    coverage: CoverageTracker = field(init=False)
    min_clearance: float = field(default=math.inf, init=False)
    wall_time: float = field(default=0.0, init=False)

    def __post_init__(self) -> None:
        scenario = self.config.scenario
        if self.operator is None:
            self.operator = make_operator(self.config)
        rate = controller_rate(self.config.control.controller, scenario)
        self.simulator = Simulator(scenario, seed=self.seed, settings=SimulatorSettings(controller_rate=rate))
        # the stack gets the nominal vehicle file; the simulator flies its own truth (scenario ``truth:``)
        model = self.simulator.model
        self.simulator.controller = make_controller(self.config.control.controller, scenario, model)
        self.simulator.estimator = make_estimator(self.config.control.estimator, scenario, model)
        self._listeners: list[Callable[[StepResult], None]] = []
        self._ready = False

    def add_listener(self, listener: Callable[[StepResult], None]) -> None:
        """Call ``listener`` with every simulator step (e.g. an MCAP recorder)."""
        self._listeners.append(listener)

    def setup(self, occupancy_map: OccupancyMap | None = None, scene: Any = None) -> None:
        """Build the scene, sensors, map, motion layer and tree at the start pose.

        Args:
            occupancy_map: A map shared with other vehicles; None gives the engine its own.
            scene: A ready scene shared with other simulators; None builds one.
        """
        sim = self.simulator
        sim.setup(scene)
        camera = sim.depth_camera
        assert self.operator is not None  # set in __post_init__
        self.engine = make_engine(
            self.config, self.operator, sim.model, camera.intrinsics, camera.mount, sim.state, occupancy_map
        )
        samples = sim.scene.surface_samples(COVERAGE_SPACING, self.config.scenario.bounds, seed=self.config.seed)
        self.coverage = CoverageTracker.for_camera(samples, sim.scene, self.config.scenario.sensors.depth_camera)
        self._surface = cKDTree(samples.points) if len(samples) else None
        self._reference = _EngineReference(self.engine)
        self._camera_mount = camera.mount
        self._steps_per_tick = max(1, int(round(TICK_PERIOD / sim.dt)))
        # The runtime monitor runs at the controller's rate, on the estimate it sees.
        self._steps_per_control = max(1, int(round(1.0 / (sim.settings.controller_rate * sim.dt))))
        self._steps = 0
        self._last_estimate = sim.state
        self._ready = True

    @property
    def t(self) -> float:
        """Mission time (s)."""
        return self.simulator.t

    @property
    def done(self) -> bool:
        """True when the mission ended or reached its time limit."""
        return self.engine.state.finished or self.t >= self.config.time_limit - 1e-9

    @property
    def steps_per_tick(self) -> int:
        """Simulator steps in one autonomy tick (after :meth:`setup`)."""
        return self._steps_per_tick

    def step(self) -> None:
        """Simulate one autonomy tick (``TICK_PERIOD`` s), then tick the engine."""
        if not self._ready:
            self.setup()
        for _ in range(self._steps_per_tick):
            self.step_simulator()
        self.tick_engine()

    def step_simulator(self) -> StepResult:
        """One simulator step: depth frames go into the map, listeners are called.

        :meth:`step` is ``steps_per_tick`` of these and one :meth:`tick_engine`; a fleet
        interleaves its vehicles' simulator steps with these two calls.
        """
        started = time.perf_counter()
        sim = self.simulator
        result = sim.step(self._reference)
        self._steps += 1
        if self._steps % self._steps_per_control == 0:
            self.engine.monitor(result.t, result.estimate)
        for message in result.messages:
            if isinstance(message, DepthFrame):
                estimated = Pose.from_eta(result.estimate.eta).compose(message.mount_or(self._camera_mount))
                self.engine.ingest_depth(message, estimated)
                self.coverage.observe(message.t, message.camera_pose)
        self._last_estimate = result.estimate
        self.wall_time += time.perf_counter() - started
        for listener in self._listeners:
            listener(result)
        return result

    def tick_engine(self) -> None:
        """Tick the autonomy engine with the latest estimate (and track the clearance)."""
        started = time.perf_counter()
        sim = self.simulator
        if self._surface is not None:
            distance, _ = self._surface.query(sim.state.eta[:3])
            self.min_clearance = min(self.min_clearance, float(distance))
        self.engine.tick(sim.t, self._last_estimate)
        if sim.depth_camera is not None:
            sim.depth_camera.command_pitch(self.engine.camera_pitch(sim.t))
        self.wall_time += time.perf_counter() - started

    def run(self, progress: Callable[[float, float], None] | None = None) -> dict[str, Any]:
        """Run until the mission ends or its time limit; returns :meth:`metrics`.

        Args:
            progress: Called after every tick with the mission time and the coverage.
        """
        if not self._ready:
            self.setup()
        while not self.done:
            self.step()
            if progress is not None:
                progress(self.t, self.coverage.fraction)
        return self.metrics()

    def metrics(self) -> dict[str, Any]:
        """The mission's figures (JSON-ready)."""
        sim, state = self.simulator, self.engine.state
        history = np.array(self.coverage.history, dtype=float).reshape(-1, 2)
        eta = sim.log.states["eta"]
        times = sim.log.states["t"]
        path = (
            np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(eta[:, :3], axis=0), axis=1))])
            if len(eta)
            else np.zeros(1)
        )

        def reached(level: float) -> tuple[float | None, float | None]:
            hits = np.flatnonzero(history[:, 1] >= level)  # history is (N, 2), N may be 0
            if len(hits) == 0:
                return None, None
            t_hit = float(history[hits[0], 0])
            return t_hit, float(path[min(int(np.searchsorted(times, t_hit)), len(path) - 1)])

        nav_error = (
            np.linalg.norm(eta[:, :3] - sim.log.states["eta_estimate"][:, :3], axis=1) if len(eta) else np.zeros(1)
        )
        estimator_status = getattr(sim.estimator, "status", None)
        t90, p90 = reached(0.90)
        t95, p95 = reached(0.95)
        cycle_ms = [c.compute_ms for c in state.cycles]
        operator_actions = [{"t": e.t, "detail": e.detail} for e in self.engine.arbiter.events if e.what == "command"]
        return {
            "mission": self.config.name,
            "merrow_version": __version__,
            "source": source_revision().as_dict(),
            "scenario": self.config.scenario.name,
            "strategy": self.config.autonomy.strategy,
            "seed": self.config.seed,
            "duration_s": float(sim.t),
            "finished": state.finished,
            "finish_reason": state.finish_reason or ("time limit" if self.done else "running"),
            "coverage_final": float(self.coverage.fraction),
            "coverage_history": history.tolist(),
            "time_to_90_s": t90,
            "time_to_95_s": t95,
            "path_length_to_90_m": p90,
            "path_length_to_95_m": p95,
            "path_length_m": float(path[-1]),
            "collisions": len(sim.log.collisions),
            "min_clearance_m": None if not math.isfinite(self.min_clearance) else self.min_clearance,
            "suggestion_cycles": len(state.cycles),
            "suggestion_cycle_ms_median": float(np.median(cycle_ms)) if cycle_ms else None,
            "suggestion_cycle_candidates_median": float(np.median([c.candidates for c in state.cycles]))
            if state.cycles
            else None,
            "goals": len(state.goals),
            "goals_refused": sum(1 for e in state.events if e.what == "refused"),
            "replans": sum(1 for e in state.events if e.what == "replan"),
            "arrivals": sum(1 for e in state.events if e.what == "arrived"),
            "goals_dropped": state.goals_dropped,
            "monitor_stops": state.monitor_stops,
            "tracking_violations": state.tracking_violations,
            "safety_events": state.safety_events,
            "estimated_clearance_violations": state.estimated_clearance_violations,
            "mode_switches": state.mode_switches,
            "operator_actions": operator_actions,
            "navigation_error_mean_m": float(np.mean(nav_error)),
            "navigation_error_final_m": float(nav_error[-1]),
            "navigation_error_max_m": float(np.max(nav_error)),
            "estimator_updates": dict(estimator_status.accepted) if estimator_status is not None else None,
            "dvl_pings": sim.dvl.pings if sim.dvl is not None else None,
            "dvl_locked": sim.dvl.locked if sim.dvl is not None else None,
            "truth": sim.truth.summary(),
            "wall_time_s": self.wall_time,
            "realtime_factor": float(sim.t / self.wall_time) if self.wall_time > 0 else None,
        }


def mission_metrics(runner: MissionRunner, error: BaseException | None = None, complete: bool = True) -> dict[str, Any]:
    """:meth:`MissionRunner.metrics` with the events and how the run ended, as ``metrics.json`` holds them.

    Args:
        runner: A runner that was set up.
        error: What stopped the run early, if anything.
        complete: False for a snapshot written while the run goes on.
    """
    metrics = runner.metrics()
    metrics["complete"] = complete
    metrics["interrupted"] = error is not None
    metrics["error"] = None if error is None else f"{type(error).__name__}: {error}"
    metrics["events"] = [{"t": e.t, "what": e.what, "detail": e.detail} for e in runner.engine.state.events]
    return metrics


def save_map(runner: MissionRunner, path: Path) -> None:
    """Write the runner's map (atomically, with the permissions of any new output file)."""
    from merrow.sim.recording import fix_mode

    runner.engine.map.save(path)
    fix_mode(path)


def write_outputs(runner: MissionRunner, out_dir: str | Path, error: BaseException | None = None) -> dict[str, Any]:
    """Write metrics.json, the final map (.bt), the state log and the plots into ``out_dir``.

    Every file is written atomically: one a killed run snapshotted (``"complete": false``
    in metrics.json) is replaced only by a whole new one.

    Args:
        runner: A runner that was set up (and run, possibly only in part).
        out_dir: Output folder (created).
        error: What stopped the run early, if anything (recorded in the metrics).

    Returns:
        The metrics written.
    """
    from merrow.sim.recording import atomic_write_text, save_states

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics = mission_metrics(runner, error)
    save_states(out / "states.npz", runner.simulator.log, [th.name for th in runner.config.scenario.vehicle.thrusters])
    save_map(runner, out / "map.bt")
    # Last: a complete metrics.json says every other output is complete too.
    atomic_write_text(out / "metrics.json", json.dumps(metrics, indent=2, default=float) + "\n")
    try:
        plot_mission(out, runner)
    except Exception:  # plots must never hide the run's data
        logger.exception("could not draw the mission plots")
    return metrics


def plot_mission(out: Path, runner: MissionRunner) -> None:
    """Draw the mission's plots into ``out``.

    coverage.png (coverage against time), trajectory.png (top view and side view with
    the structure and the visited viewpoints) and map.png (the occupied and frontier
    voxels).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    history = np.array(runner.coverage.history, dtype=float).reshape(-1, 2)
    fig, ax = plt.subplots(figsize=(7, 4))
    if len(history):
        ax.plot(history[:, 0], 100 * history[:, 1], color="tab:blue")
    ax.axhline(95, color="grey", linestyle=":", label="95 %")
    ax.set_xlabel("mission time (s)")
    ax.set_ylabel("surface coverage (%)")
    ax.set_ylim(0, 100)
    ax.set_title(f"{runner.config.name} ({runner.config.autonomy.strategy})")
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(out / "coverage.png", dpi=110)
    plt.close(fig)

    eta = runner.simulator.log.states["eta"]
    surface = runner.coverage.samples.points
    seen = runner.coverage.seen
    goals = np.array([goal[:3] for _, goal, _ in runner.engine.state.goals]).reshape(-1, 3)
    fig, (top, side) = plt.subplots(1, 2, figsize=(12, 5.5))
    top.scatter(surface[~seen, 1], surface[~seen, 0], s=1, color="lightgrey", label="surface not seen")
    top.scatter(surface[seen, 1], surface[seen, 0], s=1, color="tab:green", label="surface seen")
    top.plot(eta[:, 1], eta[:, 0], color="tab:blue", linewidth=1, label="vehicle")
    if len(goals):
        top.scatter(goals[:, 1], goals[:, 0], marker="x", color="tab:red", label="goals")
    top.set_xlabel("east (m)")
    top.set_ylabel("north (m)")
    top.set_aspect("equal")
    top.legend(loc="upper right", fontsize=8, markerscale=4)
    top.set_title("top view")
    side.scatter(surface[:, 0], surface[:, 2], s=1, c=np.where(seen, "tab:green", "lightgrey"))
    side.plot(eta[:, 0], eta[:, 2], color="tab:blue", linewidth=1)
    side.invert_yaxis()
    side.set_xlabel("north (m)")
    side.set_ylabel("depth (m)")
    side.set_title("side view (looking east)")
    fig.tight_layout()
    fig.savefig(out / "trajectory.png", dpi=110)
    plt.close(fig)

    occupied = runner.engine.map.occupied_centers()
    frontier = runner.engine.map.frontier_centers()
    fig, (top, side) = plt.subplots(1, 2, figsize=(12, 5.5))
    for axis, (a, b) in ((top, (1, 0)), (side, (0, 2))):
        if len(occupied):
            axis.scatter(occupied[:, a], occupied[:, b], s=1, c=occupied[:, 2], cmap="viridis_r", label="occupied")
        if len(frontier):
            axis.scatter(frontier[:, a], frontier[:, b], s=2, color="lime", label="frontier")
    top.set_aspect("equal")
    top.set_xlabel("east (m)")
    top.set_ylabel("north (m)")
    side.invert_yaxis()
    side.set_xlabel("north (m)")
    side.set_ylabel("depth (m)")
    top.legend(loc="upper right", fontsize=8, markerscale=4)
    fig.suptitle(f"map: {len(occupied)} occupied, {len(frontier)} frontier voxels")
    fig.tight_layout()
    fig.savefig(out / "map.png", dpi=110)
    plt.close(fig)
