"""The runtime file (``kind: runtime``): a mission flown by ``merrow vehicle`` against a vehicle.

The ``loops``, ``failsafes`` and ``faults`` sections are the vehicle runtime's own
settings (:mod:`merrow.vehicle.settings`); this module only composes them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from merrow import checks
from merrow.config.mission import MissionConfig
from merrow.vehicle.settings import FailsafeSettings, FaultSettings, LoopSettings

__all__ = ["RuntimeConfig", "RuntimeVehicleConfig"]


@dataclass(frozen=True)
class RuntimeVehicleConfig:
    """The vehicle the runtime flies.

    Attributes:
        type: ``sim`` (the mission's scenario simulated behind the vehicle interface).
        pacing: ``realtime`` (the simulator in its own process, paced by the monotonic
            clock) or ``free`` (the runtime on the simulator's clock, as fast as the
            machine allows: reproducible, for tests; needs ``loops.processes: false``).
        seed: Seed of the simulator's random sources; None uses the scenario's.
        command_timeout: The vehicle zeroes its thrust when no command came for this long (s).
        realtime_priority: ``SCHED_FIFO`` priority (1-99) of the paced simulator's
            process (it stands in for the vehicle's own hardware, which does not share
            the companion computer's CPU); below the control loop's. None: ordinary
            scheduling.
    """

    type: Literal["sim"] = "sim"
    pacing: Literal["realtime", "free"] = "realtime"
    seed: int | None = None
    command_timeout: float = 1.0
    realtime_priority: int | None = 10

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "type", ("sim",))
        checks.one_of(self, "pacing", ("realtime", "free"))
        checks.positive(self, "command_timeout")
        if self.realtime_priority is not None:
            checks.in_range(self, "realtime_priority", 1, 99)
        if self.seed is not None:
            checks.non_negative(self, "seed")


@dataclass(frozen=True, kw_only=True)
class RuntimeConfig:
    """A mission flown by the vehicle runtime.

    Attributes:
        kind: Always ``"runtime"``.
        name: Short name.
        mission: The mission (a path to a mission file, loaded on load): scenario,
            operator, autonomy, mapping, motion, controller and estimator.
        vehicle: The vehicle.
        loops: Loop rates, deadline, processes and controller.
        failsafes: Failsafe thresholds and the shutdown state.
        faults: Injected faults (the simulated vehicle and the runtime obey them).
        duration: Seconds to run; None runs to the mission's time limit.
        watchdog: Notify systemd (readiness, watchdog) when run under it.
    """

    kind: Literal["runtime"] = "runtime"
    name: str
    mission: MissionConfig
    vehicle: RuntimeVehicleConfig = field(default_factory=RuntimeVehicleConfig)
    loops: LoopSettings = LoopSettings()
    failsafes: FailsafeSettings = FailsafeSettings()
    faults: tuple[FaultSettings, ...] = ()
    duration: float | None = None
    watchdog: bool = True

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "kind", ("runtime",))
        if self.duration is not None:
            checks.positive(self, "duration")
        checks.require(
            not (self.vehicle.pacing == "free" and self.loops.processes),
            "loops",
            "processes: a free-running simulated vehicle (vehicle.pacing: free) runs on the simulator's clock, "
            "so the autonomy must run inline: set loops.processes: false",
        )
        checks.require(
            self.mission.control.estimator == "ekf",
            "mission",
            "control.estimator: the runtime estimates from the vehicle's sensors: expected 'ekf', "
            f"got {self.mission.control.estimator!r}",
        )
        checks.require(
            self.mission.operator.type != "console",
            "mission",
            "operator.type: 'console' is not supported by `merrow vehicle` yet: use none or scripted",
        )
        checks.require(self.mission.fleet is None, "mission", "fleet: the runtime flies one vehicle")

    @property
    def run_time(self) -> float:
        """Seconds to run."""
        return self.duration if self.duration is not None else self.mission.time_limit
