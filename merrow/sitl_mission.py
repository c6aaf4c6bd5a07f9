"""A runtime mission flown by ArduSub SITL on merrow's simulator (JSON physics).

:func:`run_sitl_mission` flies a runtime config's mission with the real autopilot in
the loop: merrow's simulator (the scenario's vehicle, currents, structures) answers
ArduSub SITL's physics frames in its own process (:mod:`merrow.sim.ardupilot_json`);
the runtime (EKF, controller, supervision, the autonomy in its own process) talks to
ArduSub over MAVLink with the ``manual`` command path: the controller's wrench becomes
``MANUAL_CONTROL`` in STABILIZE, where ArduSub keeps the vehicle level (roll and pitch
are not MANUAL_CONTROL axes, and this vehicle's small metacentric height does not keep
it level under surge thrust by itself) and maps surge, sway and heave to thrust and the
yaw input to a turn rate. The EKF takes ArduSub's IMU, ATTITUDE and pressure streams;
visual odometry and the depth frames for the map come from the simulator on the same
truth, and the simulator measures coverage and collisions.

Before the run the plant is held at the scenario's start pose while ArduSub boots and
arms, so the mission starts where the in-process mission starts.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from merrow import __version__
from merrow.config import RuntimeConfig
from merrow.control.vehicle_model import VehicleModel
from merrow.estimation.ekf import NavigationEkf
from merrow.mission import COVERAGE_SPACING
from merrow.sim.ardupilot_json import JsonBridgeSettings, JsonPhysics, full_stick_wrench, sitl_parameters
from merrow.sim.ardupilot_json_process import ArduSubInTheLoop, JsonPhysicsProcess, PhysicsClock
from merrow.vehicle.ardusub import ArduSubVehicle
from merrow.vehicle.ardusub_settings import MANUAL_WRENCH_PARAMETERS, ArduSubSettings
from merrow.vehicle.autonomy import ProcessAutonomy
from merrow.vehicle.mavlink_conversions import WrenchLimits
from merrow.vehicle.runtime import VehicleRuntime
from merrow.vehicle.sitl import ArduSubSitl
from merrow.vehicle.timing import Clock, MonotonicClock
from merrow.vehicle_run import build_autonomy, ready_controllers

logger = logging.getLogger(__name__)

__all__ = ["run_sitl_mission"]


def run_sitl_mission(
    config: RuntimeConfig,
    out_dir: str | Path,
    instance: int = 20,
    duration: float | None = None,
    bridge: JsonBridgeSettings | None = None,
    arm_timeout: float = 60.0,
    attitude_variance: float = 0.01,
    sensors: Literal["autopilot", "simulator"] = "autopilot",
    clock: Literal["physics", "wall"] = "physics",
) -> dict[str, Any]:
    """Fly ``config``'s mission with ArduSub SITL in the loop; writes ``metrics.json`` and ``events.jsonl``.

    Args:
        config: The runtime config (its mission, loops, failsafes and faults; the vehicle
            section is replaced by SITL on the JSON physics).
        out_dir: Output folder (created).
        instance: SITL instance (``-I``): MAVLink TCP 5760 + 10 instance, JSON UDP 9002 + 10 instance.
        duration: Seconds of the mission (wall clock); None: the config's run time.
        bridge: The physics settings.
        arm_timeout: Seconds to wait for ArduSub to accept arming after its boot.
        attitude_variance: Variance (rad^2) given to ArduSub's ATTITUDE angles in the EKF:
            its yaw comes from its compass fusion and differs from the truth by degrees.
        sensors: Where the EKF's IMU, attitude and pressure come from: ``autopilot``
            (ArduSub's streams) or ``simulator`` (the simulator's, as in the in-process
            mission; ArduSub is then only the command path).
        clock: The runtime's and the adapter's clock: ``physics`` (SITL's and the
            simulator's lock-step time: slows down with them on a busy machine) or
            ``wall`` (the monotonic clock, as on a vehicle).

    Returns:
        The metrics: the runtime's summary, the simulator's truth (``coverage_final``,
        ``collisions``) and ArduSub's side (mode, status texts).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    bridge = bridge or JsonBridgeSettings()
    if sensors == "simulator":
        bridge = replace(bridge, forward=("vo", "depth", "imu", "pressure", "ahrs"))
    mission = config.mission
    scenario = mission.scenario
    loops = replace(config.loops, realtime_priority=None)
    # SITL's simulated battery reads 12.6 V, below a 4S pack's threshold; its own failsafes stay on.
    failsafes = replace(config.failsafes, battery_min_voltage=None)
    model = VehicleModel(scenario.vehicle, scenario.water.density)
    surge, sway, heave, yaw = full_stick_wrench(model, bridge)
    run_time = duration if duration is not None else config.run_time
    sitl = ArduSubSitl(instance, model="JSON", parameters=(*sitl_parameters(bridge), *MANUAL_WRENCH_PARAMETERS))
    physics = JsonPhysicsProcess(
        functools.partial(
            JsonPhysics,
            scenario,
            bridge,
            seed=config.vehicle.seed,
            faults=config.faults,
            coverage_spacing=COVERAGE_SPACING,
            coverage_seed=mission.seed,
        ),
        sitl.json_port,
        physics_stamps=clock == "physics",
    )
    physics.hold(True)
    runtime_clock: Clock = PhysicsClock(physics) if clock == "physics" else MonotonicClock()
    autopilot: ArduSubVehicle | None = None
    autonomy: ProcessAutonomy | None = None
    try:
        # the solvers and the autonomy first: a long build would stop merrow's heartbeats to ArduSub
        step = 1.0 / loops.control_rate
        autonomy = ProcessAutonomy(
            functools.partial(build_autonomy, mission, loops.reference_horizon, step, str(out)),
            priority=loops.autonomy_priority,
        )
        name = loops.controller or mission.control.controller
        start_eta = np.asarray(physics.initial_eta, dtype=float)
        controller, fallback = ready_controllers(name, scenario, model, start_eta)
        started = time.monotonic()
        sitl.start()
        autopilot = ArduSubVehicle(
            ArduSubSettings(
                connection=sitl.connection,
                command_path="manual",
                pressure_message="SCALED_PRESSURE",  # SITL's water-pressure sensor is baro 1
                imu_rate_hz=50.0,
                attitude_rate_hz=20.0,
                pressure_rate_hz=10.0,
                attitude_variance=attitude_variance,
                wrench_limits=WrenchLimits(surge=surge, sway=sway, heave=heave, yaw=yaw),
            ),
            clock=runtime_clock.now,
        )
        if not autopilot.wait_connected(30.0):
            raise RuntimeError(f"no heartbeat from ArduSub SITL: {sitl.log_tail()}")
        vehicle = ArduSubInTheLoop(autopilot, physics, autopilot_sensors=sensors == "autopilot")
        yaw_log: list[tuple[float, float]] = []
        autopilot.add_listener(lambda t, m: yaw_log.append((t, m.yaw)) if m.get_type() == "ATTITUDE" else None)
        deadline = time.monotonic() + arm_timeout
        # STABILIZE once ArduSub's EKF has an attitude (a few seconds after boot), then arm
        for what, done in (
            ("STABILIZE", lambda: autopilot.set_mode("STABILIZE")),
            ("arming", lambda: autopilot.arm(True)),
        ):
            while not done():
                if time.monotonic() > deadline:
                    raise RuntimeError(f"ArduSub refused {what}: {autopilot.statustexts[-5:]}")
                vehicle.poll(time.monotonic())
                time.sleep(1.0)
        boot_s = time.monotonic() - started
        epoch = runtime_clock.now() + 0.2
        vehicle.poll(epoch)  # what came before the start is not the mission's
        physics.hold(False)
        runtime_clock.sleep_until(epoch)
        # without the model update: ArduSub turns the wrench into thrust its own way (yaw as a
        # rate, its attitude controller on top), so the commanded wrench is not the thrust
        # ArduSub's attitude is fused with the variance its messages carry (attitude_variance),
        # not the vehicle file's AHRS noise.
        base = scenario.vehicle.estimator
        ekf_settings = replace(base, use_model=False, ahrs=replace(base.ahrs, noise_std=None))
        estimator = NavigationEkf(model, ekf_settings, initial_eta=start_eta, t0=epoch)
        with (out / "events.jsonl").open("w", encoding="utf-8") as events:
            runtime = VehicleRuntime(
                vehicle,
                runtime_clock,
                estimator,
                controller,
                fallback,
                model,
                autonomy,
                loops,
                failsafes,
                config.faults,
                events=events,
                epoch=epoch,
            )
            runtime.event(0.0, "runtime", "start", f"{config.name}: {name} through ArduSub SITL (JSON physics)")
            error: BaseException | None = None
            try:
                runtime.run(run_time)
            except (KeyboardInterrupt, Exception) as exc:
                error = exc
                runtime.event(runtime.mission_time(), "runtime", "stopped", f"{type(exc).__name__}: {exc}")
            finally:
                runtime.shutdown()
                autonomy_summary = autonomy.close()
                autonomy = None
                for entry in autonomy_summary.pop("late_events", []):
                    runtime.event(entry["t"], entry["source"], entry["what"], entry["detail"])
        status = autopilot.status(time.monotonic())
        texts = [text for _, text in autopilot.statustexts]
    finally:
        if autonomy is not None:
            autonomy.close()
        if autopilot is not None:
            autopilot.close()
        sitl.stop()
        truth = physics.close()
    metrics = {
        "runtime": config.name,
        "mission": mission.name,
        "merrow_version": __version__,
        "seed": mission.seed,
        "vehicle": "ardusub_sitl_json",
        "sensors": sensors,
        "controller": name,
        "boot_and_arm_s": boot_s,
        "clock": clock,
        "ardusub_yaw_error_rms_deg": _yaw_error_rms(yaw_log, physics, clock == "physics"),
        **runtime.summary(),
        "coverage_final": truth.get("coverage_final"),
        "collisions": truth.get("collisions"),
        "estimator_gated": dict(getattr(getattr(estimator, "status", None), "gated", {}) or {}),
        "truth": truth,
        "autopilot": {"mode": status.mode, "armed": status.armed, "failsafe": status.failsafe, "texts": texts[-30:]},
        "autonomy": autonomy_summary,
        "interrupted": error is not None,
        "error": None if error is None else f"{type(error).__name__}: {error}",
        "events": runtime.events,
    }
    runtime.record.save(out / "control.npz")
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=float) + "\n")
    if error is not None:
        raise error
    return metrics


def _yaw_error_rms(log: list[tuple[float, float]], physics: JsonPhysicsProcess, physics_time: bool) -> float | None:
    """RMS (deg) of ArduSub's ATTITUDE yaw (at arrival) minus the true yaw at that time."""
    states = physics.states
    if not log or len(states) < 2:
        return None
    walls = np.array([s.t if physics_time else s.wall for s in states])
    yaws = np.unwrap(np.array([s.eta[5] for s in states]))
    errors = [
        math.remainder(yaw - float(np.interp(t, walls, yaws)), 2 * math.pi)
        for t, yaw in log
        if walls[0] <= t <= walls[-1]
    ]
    return math.degrees(math.sqrt(float(np.mean(np.square(errors))))) if errors else None
