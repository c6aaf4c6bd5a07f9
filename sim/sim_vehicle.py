"""The simulator behind the :class:`merrow.vehicle.interface.VehicleInterface`.

:class:`SimVehicle` wraps a :class:`merrow.sim.simulator.Simulator` (plant, current,
sensors, contact) without its in-process controller and estimator: sensor messages go
out stamped on the runtime's clock, :class:`WrenchCommand` comes in and is allocated to
the thrusters. Its :attr:`SimVehicle.clock` is the simulated time: the runtime's
``sleep_until`` steps the simulation, so a run goes as fast as the machine allows and is
reproducible. For real time, :mod:`merrow.sim.sim_vehicle_process` runs it in its own
process paced by the monotonic clock.

It obeys the vehicle faults of a fault plan (``sensor_dropout``, ``vo_corrupt``,
``heartbeat_loss``, ``current_surge``, ``leak``, ``low_battery``, ``vehicle_failsafe``)
and, like an autopilot, zeroes its thrust when no command arrived for
``command_timeout`` seconds. It also measures what only a simulator knows: the coverage
of the true structure surface from the true camera poses, collisions and clearance.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np

from merrow.control.allocation import ThrusterAllocator
from merrow.estimation.sensors import DvlSample
from merrow.frames import FloatArray, Pose
from merrow.sim.currents import CurrentModel
from merrow.sim.simulator import Simulator, SimulatorSettings, StepResult
from merrow.sim.world import World
from merrow.types import (
    AttitudeSample,
    DepthFrame,
    ImuSample,
    PressureDepthSample,
    ReferenceSample,
    VisualOdometrySample,
)
from merrow.vehicle.interface import (
    CameraPitchCommand,
    LinkState,
    SensorMessage,
    SetpointCommand,
    VehicleCommand,
    VehicleStatus,
    WrenchCommand,
)
from merrow.vehicle.settings import FaultSettings, active_faults

__all__ = ["SimClock", "SimVehicle"]

NOMINAL_BATTERY_VOLTAGE = 16.0
"""Battery voltage (V) the simulated vehicle reports without a ``low_battery`` fault."""

_SENSOR_TYPES: dict[str, type] = {
    "imu": ImuSample,
    "pressure": PressureDepthSample,
    "ahrs": AttitudeSample,
    "vo": VisualOdometrySample,
    "depth": DepthFrame,
}


class _SurgedCurrent:
    """The scenario's current plus the active ``current_surge`` faults (from the north)."""

    def __init__(self, base: CurrentModel, faults: tuple[FaultSettings, ...]) -> None:
        self.base = base
        self.faults = faults

    def velocity(self, t: float, position: FloatArray) -> FloatArray:
        v = np.asarray(self.base.velocity(t, position), dtype=float)
        surge = sum(f.magnitude for f in active_faults(self.faults, "current_surge", t))
        if surge:
            v = v + np.array([-surge, 0.0, 0.0])  # from the north: flowing south
        return v


class SimClock:
    """The simulated vehicle's time: :meth:`sleep_until` steps the simulation."""

    def __init__(self, vehicle: SimVehicle) -> None:
        self._vehicle = vehicle

    def now(self) -> float:
        """Simulated time (s)."""
        return self._vehicle.t

    def sleep_until(self, t: float) -> None:
        """Step the simulation up to ``t`` (s)."""
        self._vehicle.advance_to(t)


class SimVehicle:
    """A simulated vehicle implementing :class:`merrow.vehicle.interface.VehicleInterface`.

    Args:
        scenario: The scenario (vehicle, water, structures, current, sensors).
        seed: Seed of the simulator's random sources (the scenario's when None).
        faults: The fault plan; the vehicle obeys its own kinds and ignores the others.
        coverage_spacing: Spacing (m) of the surface samples coverage is measured on;
            None measures no coverage.
        coverage_seed: Seed of those samples.
        command_timeout: Seconds without a command after which the thrust is zeroed.
        settings: Simulator options (the controller rate is the rate at which a new
            command is taken up, rounded to integration steps).
        epoch: Runtime-clock time (s) of simulated time 0: messages are stamped
            ``epoch + t``.
    """

    def __init__(
        self,
        scenario: World,
        seed: int | None = None,
        faults: tuple[FaultSettings, ...] = (),
        coverage_spacing: float | None = 0.25,
        coverage_seed: int = 0,
        command_timeout: float = 1.0,
        settings: SimulatorSettings | None = None,
        epoch: float = 0.0,
    ) -> None:
        self.scenario = scenario
        self.faults = tuple(faults)
        self.sim = Simulator(scenario, seed=seed, settings=settings)
        self.sim.setup()
        assert self.sim.current is not None  # setup() made it
        self.sim.current = _SurgedCurrent(self.sim.current, self.faults)  # type: ignore[assignment]
        model = self.sim.model
        self.allocator = ThrusterAllocator(model.thruster_matrix, model.thrust_min, model.thrust_max)
        self.epoch = float(epoch)
        self.command_timeout = float(command_timeout)
        self.clock = SimClock(self)
        self.armed = False
        self.mode = "SIM"
        self.closed = False
        self.commands = 0
        self.ignored_commands = 0
        self.saturated_steps = 0
        self._pending: deque[SensorMessage] = deque()
        self._last_command_t = -math.inf
        self._wrench = np.zeros(6)
        self._path = 0.0
        self._last_position = self.sim.state.eta[:3].copy()
        self.coverage: Any = None
        if coverage_spacing is not None and self.sim.scene is not None:
            from merrow.sim.coverage import CoverageTracker

            samples = self.sim.scene.surface_samples(coverage_spacing, scenario.bounds, seed=coverage_seed)
            if len(samples):
                self.coverage = CoverageTracker.for_camera(samples, self.sim.scene, scenario.sensors.depth_camera)

    @property
    def t(self) -> float:
        """Runtime-clock time (s) of the simulation."""
        return self.epoch + self.sim.t

    def _faulted(self, kind: str) -> list[FaultSettings]:
        return active_faults(self.faults, kind, self.sim.t)

    def step(self) -> StepResult:
        """One integration step; its sensor messages are queued for :meth:`poll`."""
        sim = self.sim
        if self.sim.t - self._last_command_t > self.command_timeout and np.any(self._wrench):
            self._apply(np.zeros(6))  # no commands: stop, as an autopilot does
        if not self.armed and np.any(self._wrench):
            self._apply(np.zeros(6))
        result = sim.step()
        dropped = {f.sensor for f in self._faulted("sensor_dropout")}
        corrupt = self._faulted("vo_corrupt")
        for message in result.messages:
            if isinstance(message, DepthFrame) and self.coverage is not None:
                self.coverage.observe(message.t, message.camera_pose)
            if any(isinstance(message, _SENSOR_TYPES[name]) for name in dropped if name is not None):
                continue
            if isinstance(message, DvlSample):  # not (yet) a message of the vehicle interface
                continue
            if isinstance(message, VisualOdometrySample) and corrupt:
                offset = sum(f.magnitude for f in corrupt)
                delta = Pose(message.delta.position + np.array([offset, -offset, 0.0]), message.delta.rpy)
                message = VisualOdometrySample(message.t, message.t_previous, delta, message.covariance, message.valid)
            self._pending.append(_restamp(message, self.epoch))
        position = result.eta[:3]
        self._path += float(np.linalg.norm(position - self._last_position))
        self._last_position = position.copy()
        return result

    def advance_to(self, t: float) -> None:
        """Step until the runtime-clock time ``t`` (s) is reached."""
        while self.t < t - 1e-9:
            self.step()

    def _apply(self, wrench: FloatArray) -> None:
        result = self.allocator.allocate(wrench)
        if result.any_saturated:
            self.saturated_steps += 1
        self.sim.set_thrust(result.thrust)
        self._wrench = np.asarray(wrench, dtype=float).copy()

    # ---- VehicleInterface -------------------------------------------------------
    def poll(self, now: float) -> list[SensorMessage]:
        """The queued messages stamped up to ``now``, oldest first."""
        out: list[SensorMessage] = []
        while self._pending and self._pending[0].t <= now + 1e-9:
            out.append(self._pending.popleft())
        return out

    def send(self, command: VehicleCommand) -> None:
        """Take a wrench or a camera pitch (a setpoint is refused: the simulator has no position controller)."""
        if self._faulted("heartbeat_loss") or self.closed:
            self.ignored_commands += 1
            return
        if isinstance(command, CameraPitchCommand):
            if self.sim.depth_camera is not None:
                self.sim.depth_camera.command_pitch(command.pitch)
            return
        if isinstance(command, SetpointCommand):
            raise TypeError("SimVehicle.send: the simulator takes WrenchCommand, not SetpointCommand")
        assert isinstance(command, WrenchCommand)
        self.commands += 1
        self._last_command_t = self.sim.t
        if self.armed:
            self._apply(command.wrench)

    def arm(self, armed: bool) -> bool:
        """Enable or disable the thrusters (refused while the link is down)."""
        if self._faulted("heartbeat_loss") or self.closed:
            return False
        self.armed = bool(armed)
        if not self.armed:
            self._apply(np.zeros(6))
        return True

    def set_mode(self, mode: str) -> bool:
        """Any mode name is accepted and reported back (the simulator flies every one alike)."""
        if self._faulted("heartbeat_loss") or self.closed:
            return False
        self.mode = mode
        return True

    def status(self, now: float) -> VehicleStatus:
        """Link, arming, mode and the injected vehicle faults."""
        if self.closed:
            return VehicleStatus(now, "closed", False, self.mode)
        failsafe = "vehicle failsafe" if self._faulted("vehicle_failsafe") else None
        low = self._faulted("low_battery")
        voltage = min(f.magnitude for f in low) if low else NOMINAL_BATTERY_VOLTAGE
        link: LinkState = "lost" if self._faulted("heartbeat_loss") else "connected"
        leak = bool(self._faulted("leak"))
        return VehicleStatus(now, link, self.armed, self.mode, failsafe, voltage, leak)

    def close(self) -> None:
        """Stop taking commands (the thrust is zeroed)."""
        self._apply(np.zeros(6))
        self.closed = True

    # ---- ground truth -----------------------------------------------------------
    def truth(self) -> dict[str, Any]:
        """What only the simulator knows (JSON-ready): coverage, collisions, clearance, path."""
        sim = self.sim
        history = [] if self.coverage is None else [list(h) for h in self.coverage.history]
        return {
            "coverage_final": None if self.coverage is None else float(self.coverage.fraction),
            "coverage_history": history,
            "collisions": len(sim.log.collisions),
            "min_clearance_m": sim.min_clearance,
            "path_length_m": self._path,
            "sim_time_s": float(sim.t),
            "commands_taken": self.commands,
            "commands_ignored": self.ignored_commands,
            "final_eta": sim.state.eta.tolist(),
        }

    def true_reference_error(self, reference: ReferenceSample) -> float:
        """Distance (m) from the true position to a reference's position."""
        return float(np.linalg.norm(self.sim.state.eta[:3] - reference.position[:3]))


def _restamp(message: SensorMessage, epoch: float) -> SensorMessage:
    """The message with its times moved onto the runtime clock (``epoch`` + simulated time)."""
    if epoch == 0.0:
        return message
    if isinstance(message, VisualOdometrySample):
        return replace(message, t=message.t + epoch, t_previous=message.t_previous + epoch)
    return replace(message, t=message.t + epoch)
