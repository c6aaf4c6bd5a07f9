"""Failsafe supervision: conditions checked every control tick, the action they call for.

Each failsafe is a condition (sensor silent, operator link silent, vehicle link lost,
estimator diverged, thrust saturated, control deadlines overrun, leak, low battery, a
failsafe the vehicle reports) with an action. The strongest active action wins:
``surface`` > ``stop`` (stop commanding: the vehicle's own failsafes take over) >
``depth_heading`` (hold the pressure depth and the heading, refuse new goals) >
``hold`` (hold station, refuse new goals) > ``none``. A condition that clears is
released after ``recover_time`` of staying clear; a leak and a low battery never are.
Every trigger, action change and recovery is an :class:`FailsafeEvent`.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass, field

from merrow.planner.mission_loop import FailsafeInForce
from merrow.vehicle.settings import FailsafeSettings

logger = logging.getLogger(__name__)

__all__ = ["ACTIONS", "FAILSAFE_ACTIONS", "FailsafeEvent", "Observation", "Supervisor"]

ACTIONS = ("none", "hold", "depth_heading", "stop", "surface")
"""Actions, weakest first."""

FAILSAFE_ACTIONS = {
    "imu_timeout": "hold",
    "pressure_timeout": "hold",
    "vo_timeout": "hold",
    "operator_lost": "hold",
    "operator_surface": "surface",
    "vehicle_link_lost": "stop",
    "estimator_diverged": "depth_heading",
    "thrust_saturated": "hold",
    "control_overruns": "none",
    "leak": "surface",
    "low_battery": "surface",
    "vehicle_failsafe": "surface",
}
"""Each failsafe's action (``control_overruns`` switches the controller instead)."""

_STICKY = ("leak", "low_battery", "control_overruns")


@dataclass(frozen=True)
class FailsafeEvent:
    """One entry of the supervision's log.

    Attributes:
        t: Mission time (s).
        what: ``trigger``, ``recover`` or ``action``.
        name: The failsafe (or the new action for ``action``).
        detail: Human-readable details.
    """

    t: float
    what: str
    name: str
    detail: str


@dataclass
class Observation:
    """What the supervision sees at one control tick.

    Attributes:
        t: Mission time (s).
        sensor_age: Seconds since the last message per sensor (``imu``, ``pressure``,
            ``vo``); infinite when none arrived yet.
        operator_age: Seconds since the operator's last heartbeat; None without a link.
        link: The vehicle's link state.
        vehicle_failsafe: A failsafe the vehicle reports, or None.
        leak: A leak detector fired.
        battery_voltage: Battery voltage (V) or None.
        position_std: Estimated horizontal position standard deviation (m).
        gated_total: Sensor updates the estimator's gate rejected so far.
        saturated: A thruster is at a limit this tick.
        overran: The previous control tick overran its deadline.
    """

    t: float
    sensor_age: dict[str, float]
    operator_age: float | None
    link: str
    vehicle_failsafe: str | None = None
    leak: bool = False
    battery_voltage: float | None = None
    position_std: float = 0.0
    gated_total: int = 0
    saturated: bool = False
    overran: bool = False


@dataclass
class Supervisor:
    """Turns observations into the active failsafes and the action.

    Attributes:
        settings: Thresholds and times.
        active: Active failsafes -> mission time they triggered.
        events: The log.
        action: The current action.
        abandon_goal: Set when thrust saturation triggered (the runtime clears it once done).
        fallback: True once control overruns switched to the PD controller (for good).
    """

    settings: FailsafeSettings
    active: dict[str, float] = field(default_factory=dict)
    events: list[FailsafeEvent] = field(default_factory=list)
    action: str = "none"
    abandon_goal: bool = False
    fallback: bool = False
    _clear_since: dict[str, float] = field(default_factory=dict)
    _gated: deque[tuple[float, int]] = field(default_factory=deque)
    _overruns: deque[float] = field(default_factory=deque)
    _saturated_since: float | None = None

    def _log(self, t: float, what: str, name: str, detail: str) -> None:
        self.events.append(FailsafeEvent(t, what, name, detail))
        log = logger.warning if what != "recover" else logger.info
        log("t=%.2f failsafe %s %s: %s", t, what, name, detail)

    def conditions(self, obs: Observation) -> dict[str, str | None]:
        """Each failsafe's condition now: a reason when it holds, else None."""
        s = self.settings
        out: dict[str, str | None] = {}
        timeouts = {"imu": s.imu_timeout, "pressure": s.pressure_timeout, "vo": s.vo_timeout}
        for sensor, limit in timeouts.items():
            age = obs.sensor_age.get(sensor, float("inf"))
            out[f"{sensor}_timeout"] = f"no {sensor} for {age:.2f} s" if limit is not None and age > limit else None
        lost = obs.operator_age is not None and s.operator_timeout is not None and obs.operator_age > s.operator_timeout
        out["operator_lost"] = f"no operator heartbeat for {obs.operator_age:.1f} s" if lost else None
        surface = lost and obs.operator_age is not None and s.operator_timeout is not None
        surface = surface and obs.operator_age > s.operator_timeout + s.operator_surface_after  # type: ignore[operator]
        out["operator_surface"] = f"operator silent for {obs.operator_age:.1f} s" if surface else None
        if s.operator_continue:
            out["operator_surface"] = None  # operator_lost stays, as an event without action
        out["vehicle_link_lost"] = f"vehicle link {obs.link}" if obs.link != "connected" else None
        self._gated.append((obs.t, obs.gated_total))
        while self._gated and self._gated[0][0] < obs.t - s.gated_window:
            self._gated.popleft()
        gated = obs.gated_total - self._gated[0][1]
        diverged = []
        if obs.position_std > s.position_std_limit:
            diverged.append(f"position std {obs.position_std:.2f} m > {s.position_std_limit} m")
        if gated >= s.gated_limit:
            diverged.append(f"{gated} gated updates in {s.gated_window} s")
        out["estimator_diverged"] = "; ".join(diverged) or None
        if obs.saturated:
            self._saturated_since = obs.t if self._saturated_since is None else self._saturated_since
        else:
            self._saturated_since = None
        sat = self._saturated_since is not None and obs.t - self._saturated_since >= s.saturation_time
        out["thrust_saturated"] = f"saturated for {obs.t - self._saturated_since:.1f} s" if sat else None  # type: ignore[operator]
        if obs.overran:
            self._overruns.append(obs.t)
        while self._overruns and self._overruns[0] < obs.t - s.overrun_window:
            self._overruns.popleft()
        many = len(self._overruns) >= s.overrun_limit
        out["control_overruns"] = f"{len(self._overruns)} overruns in {s.overrun_window} s" if many else None
        out["leak"] = "leak detected" if obs.leak else None
        low = obs.battery_voltage is not None and s.battery_min_voltage is not None
        low = low and obs.battery_voltage < s.battery_min_voltage  # type: ignore[operator]
        out["low_battery"] = f"battery {obs.battery_voltage} V" if low else None
        out["vehicle_failsafe"] = f"vehicle reports {obs.vehicle_failsafe}" if obs.vehicle_failsafe else None
        return out

    def update(self, obs: Observation) -> str:
        """Take one observation; returns the action now."""
        t = obs.t
        for name, reason in self.conditions(obs).items():
            if reason is not None:
                self._clear_since.pop(name, None)
                if name not in self.active:
                    self.active[name] = t
                    self._log(t, "trigger", name, reason)
                    if name == "thrust_saturated":
                        self.abandon_goal = True
                    if name == "control_overruns" and not self.fallback:
                        self.fallback = True
                        self._log(t, "action", "fallback_controller", "switching to the PD controller")
            elif name in self.active and name not in _STICKY:
                since = self._clear_since.setdefault(name, t)
                if t - since >= self.settings.recover_time:
                    del self.active[name]
                    del self._clear_since[name]
                    self._log(t, "recover", name, f"clear for {t - since:.1f} s")
        action = max((self._action_of(n) for n in self.active), key=ACTIONS.index, default="none")
        if action != self.action:
            self._log(t, "action", action, f"was {self.action}; active: {sorted(self.active)}")
            self.action = action
        return action

    def _action_of(self, name: str) -> str:
        if name == "operator_lost" and self.settings.operator_continue:
            return "none"
        return FAILSAFE_ACTIONS[name]

    @property
    def refuse_goals(self) -> bool:
        """True while the autonomy must not start new goals."""
        return self.action != "none"

    def in_force(self) -> FailsafeInForce | None:
        """The action flown and the failsafes calling for it, for the mission tree's guard; None when none is."""
        if self.action == "none":
            return None
        triggers = tuple(sorted(n for n in self.active if self._action_of(n) != "none"))
        return FailsafeInForce(self.action, triggers, min(self.active[n] for n in triggers))
