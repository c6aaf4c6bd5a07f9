"""Operator arbitration: shared mode, the timeout to autonomy, overrides, hold, finish.

The rules follow the paper (section II):

* In **shared** mode the robot presents suggestions and waits. The countdown to
  autonomy runs while the vehicle is idle (no goal being flown) and suggestions exist;
  an operator choice (select or inject) is flown and the countdown restarts after it.
* When the countdown expires the robot switches to **autonomous** mode and flies the
  best suggestion; in autonomous mode it keeps picking the best suggestion each time it
  is idle, while still presenting suggestions.
* An operator select or inject at any time overrides the current action and returns
  to shared mode. Hold stops the vehicle (**hold** mode) until resume (back to shared,
  countdown restarted). Finish ends the mission (**finished**).
* A select by id of a suggestion that a newer cycle replaced a moment ago (the operator
  clicked the list just as it changed) is still obeyed within
  ``ArbiterSettings.select_grace`` seconds, unless the mission says its goal is no
  longer valid; otherwise it is refused with the reason in the log.

The arbiter only decides; the mission flies the goal and tells the arbiter through
``busy`` whether a goal is being executed. Time is the mission clock, so a scripted
timeline gives the same decisions on every run.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Sequence

from merrow import checks
from merrow.frames import FloatArray
from merrow.planner.operators import Action, OperatorCommand, PresentedSuggestion

logger = logging.getLogger(__name__)


class Mode(str, Enum):
    """Who is in charge."""

    SHARED = "shared"
    AUTONOMOUS = "autonomous"
    HOLD = "hold"
    FINISHED = "finished"


class DecisionKind(str, Enum):
    """What the mission should do now."""

    NONE = "none"
    """Carry on (keep flying the current goal, or keep waiting)."""
    GO = "go"
    """Fly to ``Decision.goal`` (replacing any current goal)."""
    HOLD = "hold"
    """Stop and hold station."""
    FINISH = "finish"
    """End the mission."""


@dataclass(frozen=True)
class Decision:
    """The arbiter's answer for one tick.

    Attributes:
        kind: What to do.
        goal: For ``GO``: ``[x, y, z, yaw]`` NED (m, rad).
        suggestion_id: For ``GO`` to a suggestion: its id.
        origin: ``operator_select``, ``operator_inject`` or ``autonomous`` for ``GO``;
            ``operator`` for hold and finish.
    """

    kind: DecisionKind
    goal: FloatArray | None = None
    suggestion_id: str | None = None
    origin: str | None = None


NO_DECISION = Decision(DecisionKind.NONE)


@dataclass(frozen=True)
class ArbiterSettings:
    """Settings of the arbitration.

    Attributes:
        timeout: Seconds of idle shared mode before the robot goes autonomous.
        start_autonomous: Start in autonomous mode (no first countdown).
        select_grace: Seconds after a suggestion stopped being presented (a newer cycle
            replaced it) during which a select by its id is still obeyed (0: never).
    """

    timeout: float = 20.0
    start_autonomous: bool = False
    select_grace: float = 5.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.non_negative(self, "timeout", "select_grace")


@dataclass(frozen=True)
class ArbiterEvent:
    """One entry of the arbitration log.

    Attributes:
        t: Mission time (s).
        what: ``command``, ``refused``, ``mode`` or ``decision``.
        detail: Human-readable details.
    """

    t: float
    what: str
    detail: str


@dataclass
class Arbiter:
    """Decides, tick by tick, between operator commands and autonomy.

    Attributes:
        settings: Timeout and start mode.
        mode: The current mode.
        events: Everything that happened, in order.
    """

    settings: ArbiterSettings = field(default_factory=ArbiterSettings)
    mode: Mode = Mode.SHARED
    events: list[ArbiterEvent] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.settings.start_autonomous:
            self.mode = Mode.AUTONOMOUS
        self._idle_since: float | None = None
        self._presented: dict[str, PresentedSuggestion] = {}
        # Suggestions no longer presented: id -> (suggestion, time it was replaced).
        self._replaced: dict[str, tuple[PresentedSuggestion, float]] = {}

    def seconds_to_autonomy(self, t: float) -> float | None:
        """Countdown to autonomy at time ``t`` (s), or None when none is running."""
        if self.mode is not Mode.SHARED or self._idle_since is None:
            return None
        return max(0.0, self.settings.timeout - (t - self._idle_since))

    def step(
        self,
        t: float,
        commands: Sequence[OperatorCommand],
        suggestions: Sequence[PresentedSuggestion],
        busy: bool,
        goal_problem: Callable[[FloatArray], str | None] | None = None,
    ) -> Decision:
        """Decide what to do at time ``t``.

        Args:
            t: Mission time (s).
            commands: Operator commands issued since the last step, oldest first.
            suggestions: The suggestions currently presented, best first.
            busy: True while a goal is being flown.
            goal_problem: Asked before a select of a replaced suggestion (see
                ``ArbiterSettings.select_grace``) is obeyed: why its goal ``[x, y, z,
                yaw]`` is no longer valid, or None when it still is.

        Returns:
            The decision; the latest operator command wins over earlier ones and over
            the autonomy.
        """
        self._track(t, suggestions)
        decision = NO_DECISION
        for command in commands:
            decision = self._apply(command, suggestions, goal_problem) or decision
            if self.mode is Mode.FINISHED:
                return decision
        if decision.kind is not DecisionKind.NONE:
            self._idle_since = None
            return decision
        if self.mode in (Mode.HOLD, Mode.FINISHED):
            return NO_DECISION
        if busy:
            self._idle_since = None
            return NO_DECISION
        if not suggestions:
            return NO_DECISION
        if self._idle_since is None:
            self._idle_since = t
        if self.mode is Mode.SHARED and t - self._idle_since >= self.settings.timeout:
            self._set_mode(t, Mode.AUTONOMOUS, f"no operator choice within {self.settings.timeout:g} s")
        if self.mode is Mode.AUTONOMOUS:
            best = suggestions[0]
            self._idle_since = None
            self._log(t, "decision", f"autonomous: go to {best.id} (utility {best.utility:.3f})")
            return Decision(DecisionKind.GO, best.goal, best.id, "autonomous")
        return NO_DECISION

    def resumed(self, t: float) -> None:
        """The mission went on after a pause (a failsafe): in shared mode the countdown starts again.

        The operator could not choose while it was paused, so the time before does not count.
        """
        self._log(t, "resumed", "the mission goes on after a pause", logging.INFO)
        self._idle_since = None

    def goal_failed(self, t: float, reason: str) -> None:
        """The mission could not fly the last goal; in shared mode the countdown restarts."""
        self._log(t, "refused", reason, logging.INFO)  # routine for the autonomy; operator refusals warn
        self._idle_since = None

    def _track(self, t: float, suggestions: Sequence[PresentedSuggestion]) -> None:
        """Remember the suggestions that left the presented list, and when."""
        current = {s.id: s for s in suggestions}
        for sid, s in self._presented.items():
            if sid not in current:
                self._replaced[sid] = (s, t)
        for sid in current:
            self._replaced.pop(sid, None)
        grace = self.settings.select_grace
        self._replaced = {sid: (s, since) for sid, (s, since) in self._replaced.items() if t - since <= grace}
        self._presented = current

    def _apply(
        self,
        command: OperatorCommand,
        suggestions: Sequence[PresentedSuggestion],
        goal_problem: Callable[[FloatArray], str | None] | None = None,
    ) -> Decision | None:
        t = command.t
        self._log(t, "command", f"{command.operator}: {command.action.value}")
        if command.action is Action.FINISH:
            self._set_mode(t, Mode.FINISHED, "operator finished the mission")
            return Decision(DecisionKind.FINISH, origin="operator")
        if command.action is Action.HOLD:
            self._set_mode(t, Mode.HOLD, "operator hold")
            return Decision(DecisionKind.HOLD, origin="operator")
        if command.action is Action.RESUME:
            if self.mode is Mode.HOLD:
                self._set_mode(t, Mode.SHARED, "operator resume")
            self._idle_since = None
            return None
        if command.action is Action.INJECT:
            self._set_mode(t, Mode.SHARED, "operator goal")
            return Decision(DecisionKind.GO, command.goal, None, "operator_inject")
        chosen = self._find(command, suggestions)
        if chosen is None and command.suggestion_id in self._replaced:
            replaced, since = self._replaced[command.suggestion_id]
            age = max(0.0, t - since)
            problem = goal_problem(replaced.goal) if goal_problem is not None else None
            if age > self.settings.select_grace or problem is not None:
                why = problem if problem is not None else f"more than the {self.settings.select_grace:g} s grace"
                self._log(
                    t,
                    "refused",
                    f"select {replaced.id}: replaced by a newer suggestion cycle {age:.1f} s before, and {why}",
                )
                return None
            self._log(
                t,
                "decision",
                f"select {replaced.id}: replaced by a newer suggestion "
                f"cycle {age:.1f} s before; its goal is still valid",
            )
            chosen = replaced
        if chosen is None:
            wanted = command.suggestion_id if command.suggestion_id is not None else f"rank {command.rank}"
            self._log(
                t,
                "refused",
                f"select {wanted}: no such suggestion is presented (nor "
                f"replaced within the last {self.settings.select_grace:g} s)",
            )
            return None
        self._set_mode(t, Mode.SHARED, "operator selection")
        return Decision(DecisionKind.GO, chosen.goal, chosen.id, "operator_select")

    @staticmethod
    def _find(command: OperatorCommand, suggestions: Sequence[PresentedSuggestion]) -> PresentedSuggestion | None:
        if command.suggestion_id is not None:
            return next((s for s in suggestions if s.id == command.suggestion_id), None)
        rank = command.rank if command.rank is not None else -1
        return suggestions[rank] if 0 <= rank < len(suggestions) else None

    def _set_mode(self, t: float, mode: Mode, why: str) -> None:
        if mode is not self.mode:
            self._log(t, "mode", f"{self.mode.value} -> {mode.value}: {why}")
            self.mode = mode

    def _log(self, t: float, what: str, detail: str, level: int = logging.WARNING) -> None:
        self.events.append(ArbiterEvent(t, what, detail))
        if what == "refused":
            logger.log(level, "t=%.1f arbiter refused: %s", t, detail)
