"""``merrow vehicle``: a runtime config wired to the vehicle runtime, and its outputs.

:func:`run_vehicle` builds the vehicle (the simulator behind the vehicle interface,
paced in its own process or on its own clock), the EKF started at the runtime's epoch,
the controllers (the configured one and the PD fallback), the autonomy (in a child
process or inline) and the :class:`merrow.vehicle.runtime.VehicleRuntime`; runs it;
leaves the vehicle as configured; and writes the outputs (``metrics.json``,
``events.jsonl``, ``control.npz``, ``states.npz``, ``map.bt``, ``log.mcap``).
"""

from __future__ import annotations

import functools
import gc
import json
import logging
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from merrow import __version__
from merrow.config import MissionConfig, RuntimeConfig, ScenarioConfig
from merrow.control.vehicle_model import VehicleModel
from merrow.estimation.ekf import NavigationEkf
from merrow.frames import Pose
from merrow.mission import COVERAGE_SPACING, make_engine, make_operator
from merrow.signals import hold_signals
from merrow.types import CameraIntrinsics, Controller, ReferenceSample, VehicleState
from merrow.vehicle.autonomy import AutonomyLink, AutonomyLoop, InlineAutonomy, ProcessAutonomy
from merrow.vehicle.runtime import VehicleRuntime
from merrow.vehicle.timing import Clock, MonotonicClock, ordinary_scheduling, realtime_scheduling
from merrow.wiring import estimator_settings, make_controller

logger = logging.getLogger(__name__)

__all__ = ["build_autonomy", "build_sim_vehicle", "ready_controllers", "run_vehicle"]


def _camera(mission: MissionConfig) -> tuple[CameraIntrinsics, Pose]:
    camera = mission.scenario.sensors.depth_camera
    intrinsics = CameraIntrinsics.from_fov(camera.width, camera.height, math.radians(camera.horizontal_fov_deg))
    mount = Pose(np.asarray(camera.mount.position, dtype=float), np.radians(camera.mount.rpy_deg))
    return intrinsics, mount


def _start_eta(mission: MissionConfig) -> np.ndarray:
    pose = mission.scenario.initial_pose
    return np.concatenate([np.asarray(pose.position, dtype=float), np.radians(pose.rpy_deg)])


def ready_controllers(
    name: str, scenario: ScenarioConfig, model: VehicleModel, start_eta: np.ndarray
) -> tuple[Controller, Controller]:
    """The configured controller and the PD fallback, each stepped once holding ``start_eta``.

    The first step builds (and compiles) a solver: done before the runtime's clock runs,
    it does not cost the first control period.
    """
    controller = make_controller(name, scenario, model)
    fallback = make_controller("pd", scenario, model)
    start = VehicleState(0.0, np.asarray(start_eta, dtype=float))
    hold = ReferenceSample(0.0, start.eta[[0, 1, 2, 5]], np.zeros(4), np.zeros(4))
    for c in (controller, fallback):
        c.step(0.0, start, hold)
    return controller, fallback


def build_autonomy(mission: MissionConfig, horizon: float, step: float, out_dir: str | None) -> AutonomyLoop:
    """The mission's engine (its operator, started at the scenario's initial pose) in an :class:`AutonomyLoop`."""
    scenario = mission.scenario
    model = VehicleModel(scenario.vehicle, scenario.water.density)
    intrinsics, mount = _camera(mission)
    engine = make_engine(
        mission, make_operator(mission), model, intrinsics, mount, VehicleState(eta=_start_eta(mission))
    )
    return AutonomyLoop(engine, mount, horizon, step, Path(out_dir) if out_dir else None)


def build_sim_vehicle(config: RuntimeConfig) -> Any:
    """The simulated vehicle of a runtime config (a :class:`merrow.sim.sim_vehicle.SimVehicle`)."""
    from merrow.sim.sim_vehicle import SimVehicle
    from merrow.sim.simulator import SimulatorSettings

    mission = config.mission
    return SimVehicle(
        mission.scenario,
        seed=config.vehicle.seed,
        faults=config.faults,
        coverage_spacing=COVERAGE_SPACING,
        coverage_seed=mission.seed,
        command_timeout=config.vehicle.command_timeout,
        settings=SimulatorSettings(controller_rate=config.loops.control_rate),
    )


class _Watchdog:
    """systemd readiness and watchdog notifications; nothing when not run under systemd."""

    def __init__(self, enabled: bool) -> None:
        self._notifier: Any = None
        if enabled and os.environ.get("NOTIFY_SOCKET"):
            import sdnotify

            self._notifier = sdnotify.SystemdNotifier()
        usec = os.environ.get("WATCHDOG_USEC")
        self.period = max(0.05, int(usec) / 2e6) if usec and usec.isdigit() else 1.0
        self._next = 0.0

    def notify(self, state: str) -> None:
        if self._notifier is not None:
            self._notifier.notify(state)

    def kick(self) -> None:
        """Send ``WATCHDOG=1`` at half the watchdog period (cheap: a clock read otherwise)."""
        if self._notifier is None:
            return
        now = time.monotonic()
        if now >= self._next:
            self._next = now + self.period
            self._notifier.notify("WATCHDOG=1")


def run_vehicle(
    config: RuntimeConfig,
    out_dir: str | Path,
    checkpoint: Callable[[], None] | None = None,
    progress: Callable[[VehicleRuntime], None] | None = None,
    log_epoch: float | None = None,
) -> dict[str, Any]:
    """Fly a runtime config and write its outputs into ``out_dir``; returns the metrics.

    Args:
        config: The runtime config.
        out_dir: Output folder (created).
        checkpoint: Called between ticks; may raise (KeyboardInterrupt on SIGINT/SIGTERM) to stop.
        progress: Called about once a second with the runtime.
        log_epoch: Wall-clock time (Unix s) of mission time 0 in ``log.mcap``; None: the
            wall clock when the runtime starts.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mission = config.mission
    scenario = mission.scenario
    loops = config.loops
    realtime = config.vehicle.pacing == "realtime"
    watchdog = _Watchdog(config.watchdog)
    model = VehicleModel(scenario.vehicle, scenario.water.density)
    step = 1.0 / loops.control_rate
    factory = functools.partial(build_autonomy, mission, loops.reference_horizon, step, str(out))
    autonomy: AutonomyLink
    vehicle: Any
    clock: Clock
    if realtime:
        from merrow.sim.sim_vehicle_process import RemoteSimVehicle

        vehicle = RemoteSimVehicle(
            functools.partial(build_sim_vehicle, config),
            states=str(out / "states.npz"),
            priority=config.vehicle.realtime_priority,
        )
        clock = MonotonicClock()
    else:
        vehicle = build_sim_vehicle(config)
        clock = vehicle.clock
    try:
        autonomy = (
            ProcessAutonomy(factory, priority=loops.autonomy_priority) if loops.processes else InlineAutonomy(factory())
        )
    except BaseException:
        vehicle.close()
        raise
    name = loops.controller or mission.control.controller
    controller, fallback = ready_controllers(name, scenario, model, _start_eta(mission))
    scheduling = "ordinary scheduling (simulated clock)"
    if realtime:
        scheduling = realtime_scheduling(loops.realtime_priority)
        gc.collect()
        gc.freeze()  # what exists now is never scanned again: shorter collections in the loop
        epoch = clock.now() + 0.2
        vehicle.start(epoch)
        clock.sleep_until(epoch)
    else:
        epoch = clock.now()
    vehicle.arm(True)
    wall_epoch = time.time() if log_epoch is None else float(log_epoch)
    estimator = NavigationEkf(model, estimator_settings(scenario), initial_eta=_start_eta(mission), t0=epoch)
    events_file = (out / "events.jsonl").open("w", encoding="utf-8")
    runtime = VehicleRuntime(
        vehicle,
        clock,
        estimator,
        controller,
        fallback,
        model,
        autonomy,
        loops,
        config.failsafes,
        config.faults,
        events=events_file,
        epoch=epoch,
    )
    runtime.event(
        0.0,
        "runtime",
        "start",
        f"{config.name}: {name} at {loops.control_rate} Hz, vehicle {config.vehicle.type} "
        f"({config.vehicle.pacing}), autonomy {'in its own process' if loops.processes else 'inline'}, {scheduling}",
    )
    watchdog.notify("READY=1")
    last_progress = [time.monotonic()]

    def between_ticks() -> None:
        watchdog.kick()
        if checkpoint is not None:
            checkpoint()
        if progress is not None and time.monotonic() - last_progress[0] >= 1.0:
            last_progress[0] = time.monotonic()
            progress(runtime)

    error: BaseException | None = None
    try:
        runtime.run(config.run_time, between_ticks)
    except (KeyboardInterrupt, Exception) as exc:  # leave the vehicle safe and keep the results
        error = exc
        runtime.event(runtime.mission_time(), "runtime", "stopped", f"{type(exc).__name__}: {exc}")
    finally:
        hold_signals()  # the vehicle is left safe and the outputs written whatever arrives now
        watchdog.notify("STOPPING=1")
        runtime.shutdown()
        autonomy_summary = autonomy.close()
        for entry in autonomy_summary.pop("late_events", []):
            runtime.event(entry["t"], entry["source"], entry["what"], entry["detail"])
        vehicle.close()
        events_file.close()
        if realtime:
            ordinary_scheduling()
            gc.unfreeze()
    truth = vehicle.truth if realtime else vehicle.truth()
    if not realtime:
        from merrow.sim.recording import save_states

        save_states(out / "states.npz", vehicle.sim.log, [th.name for th in scenario.vehicle.thrusters])
    metrics = {
        "runtime": config.name,
        "mission": mission.name,
        "merrow_version": __version__,
        "seed": mission.seed,
        "pacing": config.vehicle.pacing,
        "processes": loops.processes,
        "controller": name,
        **runtime.summary(),
        "coverage_final": truth.get("coverage_final"),
        "collisions": truth.get("collisions"),
        "vehicle": truth,
        "autonomy": autonomy_summary,
        "interrupted": error is not None,
        "error": None if error is None else f"{type(error).__name__}: {error}",
        "events": runtime.events,
    }
    runtime.record.save(out / "control.npz")
    _write_mcap(out / "log.mcap", runtime, out / "states.npz", wall_epoch, config.name)
    from merrow.sim.recording import atomic_write_text

    atomic_write_text(out / "metrics.json", json.dumps(metrics, indent=2, default=float) + "\n")
    if error is not None:
        raise error
    return metrics


def _write_mcap(path: Path, runtime: VehicleRuntime, states: Path, epoch: float, name: str) -> None:
    """The run's poses (true, from the simulator's states when there, and estimated), control and events as MCAP.

    Per control tick: the reference (position and yaw), the commanded wrench and the
    failsafe action in force (as an event when it changes); mission time 0 is ``epoch``.
    """
    try:
        from merrow.sim.recording import RUN_METADATA, McapRecorder
    except ImportError:
        return
    rec = runtime.record
    if not rec.t:
        return
    times = np.asarray(rec.t)
    estimated = np.asarray(rec.eta)
    true = estimated
    if states.exists():
        with np.load(states) as data:
            t_sim, eta_sim = data["t"], data["eta"]
        if len(t_sim):
            true = np.stack([np.interp(times, t_sim, eta_sim[:, i]) for i in range(6)], axis=1)
    recorder = McapRecorder(path, epoch=epoch)
    unknown = np.full(4, np.nan)
    try:
        recorder.write_metadata(RUN_METADATA, {"run_kind": "vehicle", "runtime": name, "merrow_version": __version__})
        for t, eta, estimate in zip(times, true, estimated, strict=True):
            recorder.write_pose(float(t), eta, estimate)
        action = "none"
        for t, reference, wrench, sent, now in zip(rec.t, rec.reference, rec.wrench, rec.sent, rec.action, strict=True):
            t = max(0.0, float(t))
            sample = ReferenceSample(t, np.asarray(reference, dtype=float), unknown, unknown) if sent else None
            recorder.write_control(t, sample, np.asarray(wrench, dtype=float) if sent else None, to_estimator=False)
            if now != action:
                recorder.write_event(t, f"failsafe action: {now}")
                action = now
        for entry in runtime.events:
            t = entry["t"] if entry["t"] is not None else 0.0
            recorder.write_event(max(0.0, float(t)), f"{entry['source']} {entry['what']}: {entry['detail']}")
    finally:
        recorder.close()
