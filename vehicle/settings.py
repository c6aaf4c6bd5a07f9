"""Settings of the vehicle runtime: loop rates, failsafes and injected faults.

The app's launch-config kind ``runtime`` composes these dataclasses, so each field is
declared once, here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from merrow import checks

__all__ = ["FAULT_KINDS", "FailsafeSettings", "FaultSettings", "LoopSettings"]


@dataclass(frozen=True)
class LoopSettings:
    """Rates and deadlines of the runtime's loops.

    Attributes:
        control_rate: Control loop rate (Hz), 1-200; each tick polls the vehicle, feeds
            the estimator, runs the controller and sends one command.
        poll_rate: Rate (Hz) the vehicle is polled and every sensor message fed to the
            estimator in time order between two control ticks; at least the IMU rate.
        autonomy_rate: Autonomy (behaviour tree, map insertion, planning) rate (Hz), 0.1-10.
        control_deadline: Budget of one control tick (s) from its wake-up to the
            command sent; a tick that takes longer counts as an overrun. None: one
            control period.
        reference_horizon: Length (s) of the reference window the autonomy sends with
            each tick; the control loop holds the window's last pose past its end, so
            a stalled autonomy stops the vehicle.
        processes: Run the autonomy in its own process (the control loop keeps its
            period while map insertion and planning run); False runs it inline,
            between control ticks (for runs on a simulated clock).
        controller: ``mpc`` or ``pd``; None uses the mission's ``control.controller``.
        realtime_priority: ``SCHED_FIFO`` priority (1-99) of the control loop's process
            in real-time runs, so it preempts the autonomy and everything else on the
            machine when its timer fires; None keeps the ordinary scheduling. Needs
            ``CAP_SYS_NICE``; without it the run goes on with ordinary scheduling (logged).
        autonomy_priority: ``SCHED_FIFO`` priority of the autonomy's process (below
            ``realtime_priority``) on a computer whose other work must not starve the
            planning; None (default) keeps it ordinary, so it yields to everything else.
    """

    control_rate: float = 20.0
    poll_rate: float = 200.0
    autonomy_rate: float = 2.0
    control_deadline: float | None = None
    reference_horizon: float = 4.0
    processes: bool = True
    controller: Literal["mpc", "pd"] | None = None
    realtime_priority: int | None = 20
    autonomy_priority: int | None = None

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.in_range(self, "control_rate", 1.0, 200.0)
        if self.realtime_priority is not None:
            checks.in_range(self, "realtime_priority", 1, 99)
        if self.autonomy_priority is not None:
            checks.in_range(self, "autonomy_priority", 1, 99)
        checks.in_range(self, "poll_rate", 1.0, 2000.0)
        checks.require(self.poll_rate >= self.control_rate, "poll_rate", "expected at least control_rate")
        checks.in_range(self, "autonomy_rate", 0.1, 10.0)
        if self.control_deadline is not None:
            checks.positive(self, "control_deadline")
        checks.positive(self, "reference_horizon")
        if self.controller is not None:
            checks.one_of(self, "controller", ("mpc", "pd"))

    @property
    def deadline(self) -> float:
        """The control tick's budget (s)."""
        return self.control_deadline if self.control_deadline is not None else 1.0 / self.control_rate


@dataclass(frozen=True)
class FailsafeSettings:
    """When the supervision acts, and how.

    Attributes:
        imu_timeout: No IMU sample for this long (s) -> hold station (IMU lost).
        pressure_timeout: No pressure depth for this long (s) -> hold station.
        vo_timeout: No visual odometry for this long (s) -> hold station; None: no check.
        operator_timeout: No heartbeat of the operator link for this long (s) -> hold
            station; None: no check (no operator link).
        operator_surface_after: Further time (s) without the operator before surfacing.
        operator_continue: Carry on autonomously when the operator link is lost (the
            mission allows it): no hold, no surfacing, only the events.
        position_std_limit: Estimated horizontal position standard deviation (m) over
            which the estimator counts as diverged.
        gated_limit: Updates rejected by the estimator's innovation gate within
            ``gated_window`` (s) over which it counts as diverged. Only rejected sensor
            updates count: the model-aided pseudo-measurement is never rejected (beyond
            the gate it is fused with its noise inflated), and its error is the model's,
            not the estimate's.
        gated_window: Window of ``gated_limit`` (s).
        saturation_time: Thrust saturated (a thruster at a limit) for this long (s)
            without a break -> abandon the goal and hold.
        overrun_limit: Control deadline overruns within ``overrun_window`` (s) after
            which the controller falls back to the PD controller.
        overrun_window: Window of ``overrun_limit`` (s).
        battery_min_voltage: Battery voltage (V) under which the vehicle surfaces;
            None: no check.
        surface_speed: Ascent speed (m/s) of the surfacing reference.
        recover_time: A condition that cleared stays clear this long (s) before its
            failsafe is released.
        shutdown: What the vehicle is left doing when the runtime stops: ``hold``
            (armed, holding the last pose) or ``disarm``.
    """

    imu_timeout: float = 0.5
    pressure_timeout: float = 2.0
    vo_timeout: float | None = 5.0
    operator_timeout: float | None = 10.0
    operator_surface_after: float = 60.0
    operator_continue: bool = False
    position_std_limit: float = 3.0
    gated_limit: int = 10
    gated_window: float = 10.0
    saturation_time: float = 8.0
    overrun_limit: int = 5
    overrun_window: float = 10.0
    battery_min_voltage: float | None = 13.5
    surface_speed: float = 0.25
    recover_time: float = 2.0
    shutdown: Literal["hold", "disarm"] = "hold"

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "imu_timeout", "pressure_timeout", "position_std_limit", "gated_window")
        checks.positive(self, "saturation_time", "overrun_window", "surface_speed")
        checks.non_negative(self, "operator_surface_after", "recover_time")
        for name in ("vo_timeout", "operator_timeout", "battery_min_voltage"):
            if getattr(self, name) is not None:
                checks.positive(self, name)
        checks.require(self.gated_limit >= 1, "gated_limit", f"expected an integer >= 1, got {self.gated_limit}")
        checks.require(self.overrun_limit >= 1, "overrun_limit", f"expected an integer >= 1, got {self.overrun_limit}")
        checks.one_of(self, "shutdown", ("hold", "disarm"))


FAULT_KINDS = (
    "sensor_dropout",
    "vo_corrupt",
    "heartbeat_loss",
    "operator_link_loss",
    "current_surge",
    "control_delay",
    "leak",
    "low_battery",
    "vehicle_failsafe",
)
"""Faults that can be injected (see :class:`FaultSettings`)."""


@dataclass(frozen=True, kw_only=True)
class FaultSettings:
    """One injected fault, active from ``at`` for ``duration`` seconds of mission time.

    Attributes:
        kind: ``sensor_dropout`` (the vehicle stops delivering ``sensor``),
            ``vo_corrupt`` (visual odometry deltas off by ``magnitude`` m),
            ``heartbeat_loss`` (the vehicle's link reports lost and it ignores commands),
            ``operator_link_loss`` (the operator's heartbeats stop), ``current_surge``
            (an extra current of ``magnitude`` m/s from the north), ``control_delay``
            (each control tick takes ``magnitude`` s longer), ``leak``,
            ``low_battery`` (the voltage drops to ``magnitude`` V) or
            ``vehicle_failsafe`` (the vehicle reports a failsafe of its own).
        at: Start (s of mission time), >= 0.
        duration: Length (s); None lasts to the end of the run.
        sensor: For ``sensor_dropout``: ``imu``, ``pressure``, ``vo``, ``ahrs`` or ``depth``.
        magnitude: Size of the fault in the kind's unit (see ``kind``).
    """

    kind: str
    at: float = 0.0
    duration: float | None = None
    sensor: Literal["imu", "pressure", "vo", "ahrs", "depth"] | None = None
    magnitude: float = 0.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "kind", FAULT_KINDS)
        checks.non_negative(self, "at")
        if self.duration is not None:
            checks.positive(self, "duration")
        checks.require(
            self.kind != "sensor_dropout" or self.sensor is not None,
            "sensor",
            "a sensor_dropout fault needs the sensor (imu, pressure, vo, ahrs or depth)",
        )
        if self.sensor is not None:
            checks.one_of(self, "sensor", ("imu", "pressure", "vo", "ahrs", "depth"))
        checks.non_negative(self, "magnitude")

    def active(self, t: float) -> bool:
        """Whether the fault is active at mission time ``t`` (s)."""
        return t >= self.at and (self.duration is None or t < self.at + self.duration)


def active_faults(faults: tuple[FaultSettings, ...], kind: str, t: float) -> list[FaultSettings]:
    """The faults of ``kind`` active at ``t``."""
    return [f for f in faults if f.kind == kind and f.active(t)]
