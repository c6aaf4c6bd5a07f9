"""What the autonomy engine records: its log, one figure set per suggestion cycle, and its state."""

from __future__ import annotations

from dataclasses import dataclass, field

from merrow.frames import FloatArray
from merrow.planner.suggestions import Suggestion

__all__ = ["CycleRecord", "EngineEvent", "EngineState"]


@dataclass(frozen=True)
class EngineEvent:
    """One entry of the engine's log.

    Attributes:
        t: Mission time (s).
        what: ``cycle``, ``goal``, ``arrived``, ``refused``, ``replan``, ``hold``, ``finish``, ...
        detail: Human-readable details.
    """

    t: float
    what: str
    detail: str


@dataclass(frozen=True)
class CycleRecord:
    """Figures of one suggestion cycle.

    Attributes:
        t: Mission time (s).
        candidates: Viewpoints evaluated (after validity filtering).
        compute_ms: Wall time from the map snapshot to ranked suggestions (ms).
        best_information: Frontier voxels (unknown voxels for greedy NBV) the best
            suggestion sees.
        suggestions: Suggestions produced.
    """

    t: float
    candidates: int
    compute_ms: float
    best_information: int
    suggestions: int


@dataclass
class EngineState:
    """What the engine has done so far (read it; the engine writes it).

    Attributes:
        suggestions: The latest suggestions, best first.
        active_goal: The goal being flown, ``[x, y, z, yaw]``, or None.
        active_origin: Who chose it (``operator_select``, ``operator_inject``, ``autonomous``).
        visited: Positions the vehicle has been at, about one per metre (NED, m).
        finished: True once the mission ended.
        finish_reason: Why it ended.
        cycles: One record per suggestion cycle.
        events: The log.
        last_rejection: Why the last operator goal was refused, or None.
        mode_switches: Number of changes between shared and autonomous mode.
        goals: Every goal flown: (time, ``[x, y, z, yaw]``, origin).
        monitor_stops: Stops the runtime monitor made.
        safety_events: Stops on a trajectory that enters the margin (no candidate
            stayed out of it).
        estimated_clearance_violations: Times the estimated vehicle box entered the
            margin (counted when it enters).
        tracking_violations: Monitor stops for a tracking error above the bound.
        goals_dropped: Goals not reached within the tolerances after their retries.
    """

    suggestions: list[Suggestion] = field(default_factory=list)
    active_goal: FloatArray | None = None
    active_origin: str | None = None
    visited: list[FloatArray] = field(default_factory=list)
    finished: bool = False
    finish_reason: str = ""
    cycles: list[CycleRecord] = field(default_factory=list)
    events: list[EngineEvent] = field(default_factory=list)
    last_rejection: str | None = None
    mode_switches: int = 0
    goals: list[tuple[float, FloatArray, str]] = field(default_factory=list)
    monitor_stops: int = 0
    safety_events: int = 0
    estimated_clearance_violations: int = 0
    tracking_violations: int = 0
    goals_dropped: int = 0
