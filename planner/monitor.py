"""A runtime monitor on the estimated state, run at every control period.

The planner and the trajectory checks look at the plan: the reference. The vehicle is
where the estimate says it is, and a current, a controller at its limits or a jump of
the estimate can put it somewhere else. :class:`RuntimeMonitor` checks, every control
period, the estimated pose's vehicle box (with the margin in force) against the current
collision world, and the tracking error (estimated position against the reference)
against a bound. The engine acts on a violation
(:meth:`merrow.planner.engine.AutonomyEngine.monitor`): it stops on a checked stop
trajectory from the estimated state, then replans from the estimate.

It also keeps the way the vehicle came (estimated poses about ``history_spacing``
apart, newest first), from which the retreating stop candidates are drawn.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from merrow import checks
from merrow.frames import FloatArray, Pose, wrap_angle
from merrow.planner.path_types import PlanningWorld
from merrow.types import ReferenceSample, VehicleState

__all__ = ["MonitorSettings", "MonitorVerdict", "RuntimeMonitor", "estimate_start", "margin_in_force"]


@dataclass(frozen=True)
class MonitorSettings:
    """The runtime monitor.

    Attributes:
        enabled: Run the monitor (False only checks the plan, as before).
        tracking_error_bound: Largest distance (m) between the estimated position and
            the reference before the vehicle is stopped and the motion replanned.
        replan_from_estimate: A replan (new goal, map change) starts from the reference
            (velocity continuity) while the estimate is within this distance (m) of it,
            else from the estimated state.
        cooldown: Seconds after a stop ends during which the monitor does not stop again
            (the replan from the estimate gets its chance; the stop itself is checked).
        history_spacing: Spacing (m) of the kept estimated poses (the way the vehicle came).
        history_length: Length (m) of the way kept.
    """

    enabled: bool = True
    tracking_error_bound: float = 1.0
    replan_from_estimate: float = 0.3
    cooldown: float = 2.0
    history_spacing: float = 0.2
    history_length: float = 3.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "tracking_error_bound", "history_spacing", "history_length")
        checks.non_negative(self, "replan_from_estimate", "cooldown")


@dataclass(frozen=True)
class MonitorVerdict:
    """What the monitor found at one check.

    Attributes:
        t: Mission time (s).
        in_margin: The estimated vehicle box with the margin touches an obstacle of the world.
        tracking_error: Distance (m) from the estimated position to the reference (0 without one).
        tracking_exceeded: ``tracking_error`` is above the bound.
        entered_margin: ``in_margin`` now but not at the previous check (a new violation).
    """

    t: float
    in_margin: bool
    tracking_error: float
    tracking_exceeded: bool
    entered_margin: bool

    @property
    def violated(self) -> bool:
        """True when the vehicle must be stopped."""
        return self.in_margin or self.tracking_exceeded

    def describe(self) -> str:
        """The violation in words."""
        parts = []
        if self.in_margin:
            parts.append("estimated vehicle box inside the margin")
        if self.tracking_exceeded:
            parts.append(f"tracking error {self.tracking_error:.2f} m")
        return ", ".join(parts) or "no violation"


class RuntimeMonitor:
    """Checks the estimated state against the world and the reference.

    Args:
        settings: The monitor's settings.
    """

    def __init__(self, settings: MonitorSettings = MonitorSettings()) -> None:
        self.settings = settings
        self._history: deque[FloatArray] = deque(maxlen=max(2, int(settings.history_length / settings.history_spacing)))
        self._was_inside = False
        self.quiet_until = -np.inf
        """No stop before this mission time (s)."""

    @property
    def came_from(self) -> list[FloatArray]:
        """Estimated poses ``[x, y, z, yaw]`` the vehicle was at, newest first."""
        return list(reversed(self._history))

    def check(
        self, t: float, estimate: VehicleState, reference: ReferenceSample | None, world: PlanningWorld
    ) -> MonitorVerdict:
        """Check the estimate at mission time ``t``.

        Args:
            t: Mission time (s).
            estimate: The estimated state.
            reference: The reference at ``t`` (None while idle).
            world: The collision world with the margin in force.
        """
        position = np.asarray(estimate.eta[:3], dtype=float)
        yaw = float(estimate.eta[5])
        pose = np.array([*position, yaw])
        if not self._history or np.linalg.norm(self._history[-1][:3] - position) >= self.settings.history_spacing:
            self._history.append(pose)
        inside = bool(world.in_collision(position, yaw))
        error = 0.0 if reference is None else float(np.linalg.norm(position - np.asarray(reference.position[:3])))
        verdict = MonitorVerdict(
            float(t), inside, error, error > self.settings.tracking_error_bound, inside and not self._was_inside
        )
        self._was_inside = inside
        return verdict


class _MarginRule(Protocol):
    """The fields of :class:`merrow.planner.settings.MotionSettings` the margin rule reads."""

    @property
    def sigma_gain(self) -> float: ...
    @property
    def margin_step(self) -> float: ...
    @property
    def max_margin_growth(self) -> float: ...
    @property
    def collision(self) -> _HasMargin: ...


class _HasMargin(Protocol):
    @property
    def margin(self) -> float: ...


def margin_in_force(rule: _MarginRule, current: float, sigma: float) -> float:
    """The collision margin (m) for a position standard deviation ``sigma`` (m).

    ``margin + k * sigma`` with the ``k * sigma`` part rounded up to whole
    ``margin_step`` steps and at most ``max_margin_growth``; the ``current`` margin is
    kept while ``k * sigma`` lies within one step below its level (no flapping).
    """
    base = rule.collision.margin
    wanted = rule.sigma_gain * sigma
    level = current - base
    if level - rule.margin_step < wanted <= level:
        return current
    grow = min(rule.max_margin_growth, math.ceil(round(wanted / rule.margin_step, 6)) * rule.margin_step)
    return base + grow


def estimate_start(t: float, estimate: VehicleState, reference: ReferenceSample | None) -> ReferenceSample:
    """The estimated state as a trajectory start at ``t``: pose, world velocity, zero acceleration.

    The yaw is unwrapped near the reference's (trajectories keep yaw continuous).
    """
    yaw = float(estimate.eta[5])
    if reference is not None:
        yaw = float(reference.position[3]) + float(wrap_angle(yaw - float(reference.position[3])))
    velocity = Pose.from_eta(estimate.eta).rotation @ np.asarray(estimate.nu[:3], dtype=float)
    return ReferenceSample(
        t,
        np.array([estimate.eta[0], estimate.eta[1], estimate.eta[2], yaw]),
        np.array([*velocity, float(estimate.nu[5])]),
        np.zeros(4),
    )
