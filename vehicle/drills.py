"""Failsafe drills: each failsafe fired by an injected fault on the simulated vehicle.

A :class:`Drill` is a fault plan, the failsafe settings it runs under, a duration and
the check that the runtime reacted as stated (the trigger logged, the action taken,
the vehicle in the safe state). :func:`run_drill` flies it on the simulator's clock with
the real estimator, controllers and supervision and no mission (:class:`HoldStation`),
so each drill is reproducible and takes seconds. The tests run every drill; so does
``benchmarks/runtime.py`` (``failsafes_tested`` / ``failsafes_passed``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from merrow.estimation.ekf import NavigationEkf
from merrow.estimation.settings import EkfSettings
from merrow.sim.sim_vehicle import SimVehicle
from merrow.sim.simulator import SimulatorSettings
from merrow.sim.world import World
from merrow.types import Controller
from merrow.vehicle.autonomy import HoldStation
from merrow.vehicle.runtime import VehicleRuntime
from merrow.vehicle.settings import FailsafeSettings, FaultSettings, LoopSettings

__all__ = ["DRILLS", "Drill", "DrillOutcome", "run_drill"]

FAULT_AT = 5.0
"""Mission time (s) the drills' faults start (the estimator has settled by then)."""


@dataclass
class DrillOutcome:
    """What a drill left behind.

    Attributes:
        runtime: The runtime after the run.
        vehicle: The simulated vehicle after the run.
        autonomy: The station-keeping autonomy (ticks, goals refused).
        problem: Why the check failed, or None when it passed.
    """

    runtime: VehicleRuntime
    vehicle: SimVehicle
    autonomy: HoldStation
    problem: str | None = None

    def events(self, what: str) -> list[dict[str, object]]:
        """The failsafe events whose ``what`` is ``what`` (e.g. ``trigger imu_timeout``)."""
        return [e for e in self.runtime.events if e["source"] == "failsafe" and e["what"] == what]

    def actions(self) -> set[str]:
        """Every failsafe action that was in force at some tick."""
        return set(self.runtime.record.action)

    def true_depth(self, t: float) -> float:
        """True depth (m) at mission time ``t`` (from the simulator's log)."""
        states = self.vehicle.sim.log.states
        i = min(int(np.searchsorted(states["t"], t)), states.size - 1)
        return float(states["eta"][i, 2])


def _need(ok: bool, problem: str) -> str | None:
    return None if ok else problem


def _triggered(o: DrillOutcome, name: str, action: str) -> str | None:
    if not o.events(f"trigger {name}"):
        return f"no 'trigger {name}' event"
    if action not in o.actions():
        return f"action {action!r} never taken (took {sorted(o.actions())})"
    return None


def _recovered(o: DrillOutcome, name: str) -> str | None:
    return _need(bool(o.events(f"recover {name}")), f"no 'recover {name}' event")


def _surfaced(o: DrillOutcome, rise: float = 1.0) -> str | None:
    start, end = o.true_depth(FAULT_AT), o.true_depth(o.runtime.mission_time())
    return _need(end < start - rise, f"did not surface: depth {start:.2f} m -> {end:.2f} m")


def _check_sensor(o: DrillOutcome) -> str | None:
    return _triggered(o, "imu_timeout", "hold") or _recovered(o, "imu_timeout")


def _check_operator(o: DrillOutcome) -> str | None:
    problem = _triggered(o, "operator_lost", "hold") or _triggered(o, "operator_surface", "surface")
    if problem:
        return problem
    hold_t = float(o.events("trigger operator_lost")[0]["t"])  # type: ignore[arg-type]
    surface_t = float(o.events("trigger operator_surface")[0]["t"])  # type: ignore[arg-type]
    s = o.runtime.failsafes
    assert s.operator_timeout is not None
    if not (hold_t >= FAULT_AT + s.operator_timeout - 0.1 and surface_t >= hold_t + s.operator_surface_after - 0.1):
        return f"operator failsafes at the wrong times: hold at {hold_t:.2f} s, surface at {surface_t:.2f} s"
    return _surfaced(o)


def _check_link(o: DrillOutcome) -> str | None:
    problem = _triggered(o, "vehicle_link_lost", "stop") or _recovered(o, "vehicle_link_lost")
    if problem:
        return problem
    rec = o.runtime.record
    t, sent = np.asarray(rec.t), np.asarray(rec.sent)
    during = (t > FAULT_AT + 0.2) & (t < FAULT_AT + 3.0)
    if sent[during].any():
        return f"{int(sent[during].sum())} commands sent while the vehicle link was lost"
    if o.vehicle.ignored_commands:
        return f"the vehicle ignored {o.vehicle.ignored_commands} commands (sent into a lost link)"
    return _need(bool(sent[t > t[during][-1] + 3.0].all()), "commanding did not resume after the recovery")


def _check_estimator(o: DrillOutcome) -> str | None:
    problem = _triggered(o, "estimator_diverged", "depth_heading")
    return problem or _need(o.autonomy.refused > 0, "new goals were not refused")


def _check_saturation(o: DrillOutcome) -> str | None:
    problem = _triggered(o, "thrust_saturated", "hold")
    return problem or _need(o.autonomy.abandoned > 0, "the goal was not abandoned")


def _check_overruns(o: DrillOutcome) -> str | None:
    if not o.events("trigger control_overruns"):
        return "no 'trigger control_overruns' event"
    return _need(o.runtime.controller is o.runtime.fallback, "the controller did not fall back to the PD controller")


def _check_surface(name: str) -> Callable[[DrillOutcome], str | None]:
    def check(o: DrillOutcome) -> str | None:
        return _triggered(o, name, "surface") or _surfaced(o)

    return check


@dataclass(frozen=True)
class Drill:
    """One failsafe drill.

    Attributes:
        name: The failsafe it exercises.
        faults: The injected faults.
        duration: Seconds of mission time to run.
        check: Why the outcome is wrong, or None.
        failsafes: Changes to the default failsafe settings (field -> value).
    """

    name: str
    faults: tuple[FaultSettings, ...]
    duration: float
    check: Callable[[DrillOutcome], str | None]
    failsafes: dict[str, object] = field(default_factory=dict)


DRILLS: tuple[Drill, ...] = (
    Drill(
        "imu_timeout",
        (FaultSettings(kind="sensor_dropout", sensor="imu", at=FAULT_AT, duration=2.0),),
        11.0,
        _check_sensor,
    ),
    Drill(
        "operator_lost",
        (FaultSettings(kind="operator_link_loss", at=FAULT_AT),),
        20.0,
        _check_operator,
        {"operator_timeout": 2.0, "operator_surface_after": 3.0},
    ),
    Drill("vehicle_link_lost", (FaultSettings(kind="heartbeat_loss", at=FAULT_AT, duration=3.0),), 14.0, _check_link),
    Drill(
        "estimator_diverged",
        (FaultSettings(kind="vo_corrupt", at=FAULT_AT, magnitude=0.5),),
        12.0,
        _check_estimator,
        {"gated_limit": 4},
    ),
    Drill(
        "thrust_saturated",
        (FaultSettings(kind="current_surge", at=FAULT_AT, magnitude=3.0),),
        12.0,
        _check_saturation,
        # a 3 m/s surge also makes the VO updates fail the gate: drill the saturation alone
        {"saturation_time": 2.0, "gated_limit": 1000, "position_std_limit": 100.0},
    ),
    Drill(
        "control_overruns",
        (FaultSettings(kind="control_delay", at=FAULT_AT, duration=1.0, magnitude=0.08),),
        8.0,
        _check_overruns,
    ),
    Drill("leak", (FaultSettings(kind="leak", at=FAULT_AT),), 13.0, _check_surface("leak")),
    Drill(
        "low_battery",
        (FaultSettings(kind="low_battery", at=FAULT_AT, magnitude=12.0),),
        13.0,
        _check_surface("low_battery"),
    ),
    Drill(
        "vehicle_failsafe",
        (FaultSettings(kind="vehicle_failsafe", at=FAULT_AT),),
        13.0,
        _check_surface("vehicle_failsafe"),
    ),
)
"""One drill per failsafe."""


def run_drill(
    drill: Drill,
    scenario: World,
    controllers: Callable[[str], Controller],
    controller: str = "mpc",
    loops: LoopSettings | None = None,
    estimator: EkfSettings | None = None,
) -> DrillOutcome:
    """Fly a drill on the simulator's clock and check it.

    Args:
        drill: The drill.
        scenario: The scenario simulated (its initial pose is held).
        controllers: Builds a controller by name (``mpc``, ``pd``).
        controller: The primary controller (the fallback is ``pd``).
        loops: Loop settings (inline autonomy); default 20 Hz control.
        estimator: The EKF's settings (the vehicle file's ``estimator:``).
    """
    loops = loops or LoopSettings(processes=False)
    vehicle = SimVehicle(
        scenario,
        faults=drill.faults,
        coverage_spacing=None,
        settings=SimulatorSettings(controller_rate=loops.control_rate),
    )
    model = vehicle.sim.model
    eta = vehicle.sim.state.eta
    vehicle.arm(True)
    ekf = NavigationEkf(model, estimator, initial_eta=eta, t0=vehicle.clock.now())
    autonomy = HoldStation(
        np.array([eta[0], eta[1], eta[2], eta[5]]), loops.reference_horizon, 1.0 / loops.control_rate
    )
    failsafes = replace(FailsafeSettings(), **drill.failsafes)  # type: ignore[arg-type]
    runtime = VehicleRuntime(
        vehicle,
        vehicle.clock,
        ekf,
        controllers(controller),
        controllers("pd"),
        model,
        autonomy,
        loops,
        failsafes,
        drill.faults,
    )
    runtime.run(drill.duration)
    outcome = DrillOutcome(runtime, vehicle, autonomy)
    outcome.problem = drill.check(outcome)
    return outcome
