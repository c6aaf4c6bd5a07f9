"""The vehicle runtime: estimation, control, supervision and autonomy against a vehicle.

:class:`VehicleRuntime` runs, on one :class:`merrow.vehicle.timing.Clock`:

- **estimation** at ``poll_rate`` (at least the IMU rate): every sensor message the
  vehicle delivered goes to the estimator in time order;
- **control** at ``control_rate``: poll, estimate, failsafe supervision, the reference
  (the autonomy's window, or a failsafe's hold / depth-heading hold / surfacing), the
  controller, one :class:`WrenchCommand` out; every tick's wake-up, work time and
  sensor-to-command latency are recorded and checked against its deadline;
- **autonomy** at ``autonomy_rate`` through an :class:`merrow.vehicle.autonomy.AutonomyLink`
  (a child process in real time), which answers with reference windows.

The control loop is single-threaded and never waits on the autonomy: a late window
means the old one goes on (and ends in a hold). Every failsafe trigger, action and
recovery is an event (``events.jsonl`` when a path is given, one JSON object a line,
flushed at once so a killed runtime leaves a readable log).
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from merrow.control.vehicle_model import VehicleModel
from merrow.frames import FloatArray
from merrow.types import (
    Controller,
    DepthFrame,
    Estimator,
    ImuSample,
    PressureDepthSample,
    ReferenceSample,
    VehicleState,
    VisualOdometrySample,
)
from merrow.vehicle.autonomy import AutonomyLink, TickRequest
from merrow.vehicle.failsafe import Observation, Supervisor
from merrow.vehicle.interface import CameraPitchCommand, VehicleInterface, VehicleStatus, WrenchCommand
from merrow.vehicle.reference import ReferenceWindow, depth_heading_hold, hold_at, surfacing
from merrow.vehicle.settings import FailsafeSettings, FaultSettings, LoopSettings, active_faults
from merrow.vehicle.timing import Clock, LoopStats

logger = logging.getLogger(__name__)

__all__ = ["ControlRecord", "VehicleRuntime"]

_PITCH_STEP = math.radians(0.5)  # rad: smaller changes of the asked camera pitch are not sent

_SENSORS = {ImuSample: "imu", PressureDepthSample: "pressure", VisualOdometrySample: "vo"}


@dataclass
class ControlRecord:
    """Per control tick (columns): mission time, estimate, reference, wrench, action.

    Attributes:
        t: Mission time (s).
        eta: Estimated pose (6).
        reference: Reference position ``[x, y, z, yaw]``.
        wrench: Commanded body wrench (6), zeros when nothing was sent.
        sent: Whether a command went out.
        action: The failsafe action in force.
        latency: Sensor-to-command latency (s).
    """

    t: list[float] = field(default_factory=list)
    eta: list[FloatArray] = field(default_factory=list)
    reference: list[FloatArray] = field(default_factory=list)
    wrench: list[FloatArray] = field(default_factory=list)
    sent: list[bool] = field(default_factory=list)
    action: list[str] = field(default_factory=list)
    latency: list[float] = field(default_factory=list)

    def save(self, path: Path) -> None:
        """Write the columns to an ``.npz`` file."""
        np.savez_compressed(
            path,
            t=np.asarray(self.t),
            eta=np.asarray(self.eta).reshape(-1, 6),
            reference=np.asarray(self.reference).reshape(-1, 4),
            wrench=np.asarray(self.wrench).reshape(-1, 6),
            sent=np.asarray(self.sent, dtype=bool),
            action=np.asarray(self.action, dtype=str),
            latency=np.asarray(self.latency),
        )


class VehicleRuntime:
    """Runs the stack against one vehicle.

    Args:
        vehicle: The vehicle (simulated or real).
        clock: The loops' time base (the vehicle's messages are stamped on it).
        estimator: Consumes every sensor message, gives the estimate.
        controller: The configured controller (thruster forces from estimate and reference).
        fallback: The controller control overruns fall back to (the PD controller).
        model: The vehicle model (thruster matrix and limits).
        autonomy: The link to the autonomy.
        loops: Loop rates and deadline.
        failsafes: Failsafe thresholds.
        faults: Injected faults the runtime itself obeys (``operator_link_loss``,
            ``control_delay``); the vehicle obeys the others.
        events: A text file events are appended to (one JSON object a line), or None.
        on_event: Called with every event (e.g. an MCAP recorder).
        epoch: Clock time (s) of mission time 0 (the estimator's start); None: now.
    """

    def __init__(
        self,
        vehicle: VehicleInterface,
        clock: Clock,
        estimator: Estimator,
        controller: Controller,
        fallback: Controller,
        model: VehicleModel,
        autonomy: AutonomyLink,
        loops: LoopSettings,
        failsafes: FailsafeSettings,
        faults: tuple[FaultSettings, ...] = (),
        events: IO[str] | None = None,
        on_event: Callable[[dict[str, Any]], None] | None = None,
        epoch: float | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.clock = clock
        self.estimator = estimator
        self.controller = controller
        self.fallback = fallback
        self.model = model
        self.autonomy = autonomy
        self.loops = loops
        self.failsafes = failsafes
        self.faults = tuple(faults)
        self.supervisor = Supervisor(failsafes)
        self.control_stats = LoopStats("control", 1.0 / loops.control_rate, loops.deadline)
        self.latencies: list[float] = []
        self.record = ControlRecord()
        self.events: list[dict[str, Any]] = []
        self._events_file = events
        self._on_event = on_event
        self.epoch = clock.now() if epoch is None else float(epoch)
        self.finished = False
        self.finish_reason = ""
        self.messages = 0
        self.commands_sent = 0
        self.autonomy_ticks_requested = 0
        self.autonomy_ticks_skipped = 0
        self.end: float | None = None
        self.windows_received = 0
        self._window: ReferenceWindow | None = None
        self._camera_pitch: float | None = None  # the last camera pitch sent (rad)
        self._window_after = -math.inf  # windows older than this are not followed (stale after a failsafe)
        self._last_seen = {name: self.epoch for name in _SENSORS.values()}
        self._newest_stamp = -math.inf
        self._pressure_depth: float | None = None
        self._failsafe_origin: FloatArray | None = None
        self._failsafe_since = 0.0
        self._action = "none"
        self._overran = False
        self._fallen_back = False
        self._estimate: VehicleState = estimator.estimate(self.epoch)
        self._start_pose = self._pose4(self._estimate)
        self._status: VehicleStatus | None = None
        self._thrust_min = np.asarray(model.thrust_min, dtype=float)
        self._thrust_max = np.asarray(model.thrust_max, dtype=float)
        self._supervisor_events = 0
        self._saturated = False
        self._resume_pending = False

    # ---- events -----------------------------------------------------------------
    def event(self, t: float | None, source: str, what: str, detail: str) -> None:
        """Log one event (kept, written to the events file, passed to ``on_event``)."""
        entry = {"t": t, "source": source, "what": what, "detail": detail}
        self.events.append(entry)
        if self._events_file is not None:
            self._events_file.write(json.dumps(entry) + "\n")
            self._events_file.flush()
        if self._on_event is not None:
            self._on_event(entry)

    def _drain_supervisor(self) -> None:
        for e in self.supervisor.events[self._supervisor_events :]:
            self.event(e.t, "failsafe", f"{e.what} {e.name}", e.detail)
        self._supervisor_events = len(self.supervisor.events)

    # ---- helpers ----------------------------------------------------------------
    @staticmethod
    def _pose4(state: VehicleState) -> FloatArray:
        return np.array([state.eta[0], state.eta[1], state.eta[2], state.eta[5]])

    def mission_time(self, now: float | None = None) -> float:
        """Seconds since the runtime started."""
        return (self.clock.now() if now is None else now) - self.epoch

    def _feed(self, now: float) -> None:
        """Poll the vehicle and feed every message, oldest first, to the estimator."""
        messages = sorted(self.vehicle.poll(now), key=lambda m: m.t)
        frames: list[DepthFrame] = []
        for message in messages:
            self.messages += 1
            if isinstance(message, DepthFrame):
                frames.append(message)
                continue
            self.estimator.process(message)
            name = _SENSORS.get(type(message))
            if name is not None:
                self._last_seen[name] = max(self._last_seen[name], message.t)
                self._newest_stamp = max(self._newest_stamp, message.t)
            if isinstance(message, PressureDepthSample):
                self._pressure_depth = float(message.depth)
        for frame in frames:
            eta = self.estimator.estimate(frame.t).eta
            self.autonomy.send_frame(frame, eta)

    def _operator_age(self, t: float) -> float | None:
        if self.failsafes.operator_timeout is None:
            return None
        lost = active_faults(self.faults, "operator_link_loss", t)
        return t - min(f.at for f in lost) if lost else 0.0

    def _gated_total(self) -> int:
        status = getattr(self.estimator, "status", None)
        gated = getattr(status, "gated", None)
        return int(sum(gated.values())) if isinstance(gated, dict) else 0

    def _reference(self, t: float, estimate: VehicleState, action: str) -> ReferenceSample | None:
        """The reference for this tick; None means send nothing."""
        if action != self._action:
            self._failsafe_origin = self._pose4(estimate)
            if self._pressure_depth is not None:
                self._failsafe_origin[2] = self._pressure_depth
            self._failsafe_since = t
            if action == "none":
                self._window_after = t  # follow only windows planned after the recovery
                self._resume_pending = True
            self._action = action
        origin = self._failsafe_origin
        if action == "stop":
            return None
        if action == "surface":
            assert origin is not None
            return surfacing(t, origin, self._failsafe_since, self.failsafes.surface_speed)
        if action == "depth_heading":
            assert origin is not None
            return depth_heading_hold(t, estimate, origin[2], origin[3])
        if action == "hold":
            assert origin is not None
            return hold_at(t, origin)
        if self._window is not None and self._window.times[0] >= self._window_after - 1e-9:
            return self._window.at(t)
        pose = origin if origin is not None else self._start_pose
        return hold_at(t, pose)

    def _aim_camera(self, now: float, pitch: float | None) -> None:
        """Send the camera pitch the autonomy asks for when it moved (by more than half a degree)."""
        if pitch is None or (self._camera_pitch is not None and abs(pitch - self._camera_pitch) < _PITCH_STEP):
            return
        self._camera_pitch = pitch
        self.vehicle.send(CameraPitchCommand(now, pitch))

    # ---- the control tick ---------------------------------------------------------
    def control_tick(self, scheduled: float, woke: float) -> None:
        """One control tick (woken at ``woke`` for the deadline ``scheduled``)."""
        self._feed(woke)
        t = self.mission_time(woke)
        window, finished, events = self.autonomy.poll()
        if window is not None:
            self._window = window
            self.windows_received += 1
            self._aim_camera(woke, window.camera_pitch)
        for entry in events:
            self.event(entry["t"], entry["source"], entry["what"], entry["detail"])
        if finished and not self.finished:
            self.finished = True
            self.finish_reason = "mission finished"
        estimate = self.estimator.estimate(woke)
        self._estimate = estimate
        status = self.vehicle.status(woke)
        self._status = status
        cov = estimate.position_covariance
        std = float(math.sqrt(max(cov[0, 0] + cov[1, 1], 0.0))) if cov is not None else 0.0
        obs = Observation(
            t=t,
            sensor_age={name: woke - seen for name, seen in self._last_seen.items()},
            operator_age=self._operator_age(t),
            link=status.link,
            vehicle_failsafe=status.failsafe,
            leak=status.leak,
            battery_voltage=status.battery_voltage,
            position_std=std,
            gated_total=self._gated_total(),
            saturated=self._saturated,
            overran=self._overran,
        )
        action = self.supervisor.update(obs)
        self._drain_supervisor()
        if self.supervisor.fallback and not self._fallen_back:
            self._fallen_back = True
            self.controller = self.fallback
        reference = self._reference(t, estimate, action)
        delay = sum(f.magnitude for f in active_faults(self.faults, "control_delay", t))
        wrench = np.zeros(6)
        sent = False
        if reference is not None:
            # the controllers work in mission time: their references are sampled on it
            state = VehicleState(t, estimate.eta, estimate.nu, estimate.current_ned, estimate.position_covariance)
            thrust = np.clip(
                np.asarray(self.controller.step(t, state, reference), dtype=float), self._thrust_min, self._thrust_max
            )
            tol = 0.01 * (self._thrust_max - self._thrust_min)  # solvers stop a little inside their bounds
            self._saturated = bool(np.any((thrust >= self._thrust_max - tol) | (thrust <= self._thrust_min + tol)))
            wrench = self.model.thruster_matrix @ thrust
            if delay > 0:
                self.clock.sleep_until(self.clock.now() + delay)
            if status.link == "connected":
                self.vehicle.send(WrenchCommand(woke, wrench))
                self.commands_sent += 1
                sent = True
                # stamped at the newest measurement, not the wall time: an input stamped
                # later would move the filter past the IMU samples still in flight
                stamp = self._newest_stamp if math.isfinite(self._newest_stamp) else woke
                self.estimator.control_input(stamp, wrench)
        else:
            self._saturated = False
        done = self.clock.now()
        self._overran = self.control_stats.record(scheduled, woke, done)
        latency = done - self._newest_stamp if math.isfinite(self._newest_stamp) else math.nan
        if sent and math.isfinite(latency):
            self.latencies.append(latency)
        rec = self.record
        rec.t.append(t)
        rec.eta.append(estimate.eta.copy())
        rec.reference.append(np.zeros(4) if reference is None else np.asarray(reference.position, dtype=float))
        rec.wrench.append(wrench)
        rec.sent.append(sent)
        rec.action.append(action)
        rec.latency.append(latency)

    def autonomy_tick(self, t: float) -> None:
        """Ask the autonomy for a tick with the latest estimate (skipped while it still works on one)."""
        if getattr(self.autonomy, "pending_ticks", 0) > 0:
            self.autonomy_ticks_skipped += 1
            return
        sup = self.supervisor
        abandon = sup.abandon_goal
        sup.abandon_goal = False
        # a recovery also drops the goal: the vehicle is no longer where the old trajectory is
        resume = self._resume_pending
        self._resume_pending = False
        request = TickRequest(t, self._estimate_in_mission_time(), failsafe=sup.in_force(), abandon=abandon or resume)
        self.autonomy.request_tick(request)
        self.autonomy_ticks_requested += 1

    def _estimate_in_mission_time(self) -> VehicleState:
        e = self._estimate
        return VehicleState(self.mission_time(e.t), e.eta, e.nu, e.current_ned, e.position_covariance)

    # ---- the loop ---------------------------------------------------------------
    def run(self, duration: float, checkpoint: Callable[[], None] | None = None) -> None:
        """Run the loops for ``duration`` seconds (or until the mission finishes).

        Args:
            duration: Seconds of the clock to run, > 0.
            checkpoint: Called between ticks; may raise to stop (e.g. on SIGTERM).
        """
        loops = self.loops
        control_period = 1.0 / loops.control_rate
        polls_per_control = max(1, int(round(loops.poll_rate / loops.control_rate)))
        poll_period = control_period / polls_per_control
        autonomy_every = max(1, int(round(loops.control_rate / loops.autonomy_rate)))
        end = self.epoch + duration
        try:
            self._loop(end, control_period, poll_period, polls_per_control, autonomy_every, checkpoint)
        finally:
            self.end = self.clock.now()

    def _loop(
        self,
        end: float,
        control_period: float,
        poll_period: float,
        polls_per_control: int,
        autonomy_every: int,
        checkpoint: Callable[[], None] | None,
    ) -> None:
        clock = self.clock
        k = 0  # control ticks
        j = 0  # polls within the current control period
        while True:
            scheduled = self.epoch + k * control_period + j * poll_period
            if scheduled > end + 1e-9 or self.finished:
                break
            clock.sleep_until(scheduled)
            woke = clock.now()
            if j == 0:
                self.control_tick(scheduled, woke)
                if k % autonomy_every == 0:
                    self.autonomy_tick(self.mission_time(woke))
            else:
                self._feed(woke)
            if checkpoint is not None:
                checkpoint()
            j += 1
            if j >= polls_per_control:
                j = 0
                k += 1
                behind = int((clock.now() - (self.epoch + k * control_period)) / control_period)
                if behind > 0:  # overran by whole periods: skip them rather than burst
                    self.control_stats.skipped += behind
                    k += behind

    def shutdown(self) -> None:
        """Leave the vehicle as configured: holding at the last estimate, or disarmed."""
        t = self.mission_time()
        if self.failsafes.shutdown == "disarm":
            ok = self.vehicle.arm(False)
            self.event(t, "runtime", "shutdown", f"disarmed ({'confirmed' if ok else 'not confirmed'})")
        else:
            pose = self._pose4(self._estimate)
            state = self._estimate
            ref = hold_at(t, pose)
            try:
                thrust = np.clip(
                    np.asarray(self.fallback.step(t, state, ref), dtype=float), self._thrust_min, self._thrust_max
                )
                self.vehicle.send(WrenchCommand(self.clock.now(), self.model.thruster_matrix @ thrust))
            except Exception:
                logger.exception("could not send the final hold command")
            self.event(t, "runtime", "shutdown", f"holding at {np.round(pose, 2).tolist()}")

    def summary(self, skip_ticks: int = 10) -> dict[str, Any]:
        """The runtime's figures (JSON-ready)."""
        lat = [x * 1e3 for x in self.latencies[skip_ticks:]]
        control = self.control_stats.summary(skip_ticks)
        return {
            "duration_s": self.mission_time(self.end),
            "finished": self.finished,
            "finish_reason": self.finish_reason or "duration",
            "control": control,
            "control_rate_hz": control["rate_hz_achieved"],
            "control_rate_hz_configured": self.loops.control_rate,
            "control_period_jitter_ms_p99": control["period_jitter_ms_p99"],
            "deadline_overruns": self.control_stats.overruns,
            "sensor_to_command_latency_ms_p50": float(np.percentile(lat, 50)) if lat else None,
            "sensor_to_command_latency_ms_p99": float(np.percentile(lat, 99)) if lat else None,
            "sensor_messages": self.messages,
            "commands_sent": self.commands_sent,
            "autonomy_ticks_requested": self.autonomy_ticks_requested,
            "autonomy_ticks_skipped_busy": self.autonomy_ticks_skipped,
            "reference_windows_received": self.windows_received,
            "controller_fallback": self._fallen_back,
            "failsafe_action": self.supervisor.action,
            "failsafes_active": sorted(self.supervisor.active),
            "failsafe_events": sum(1 for e in self.events if e["source"] == "failsafe"),
        }
