"""Operators: who may pick a suggestion, inject a goal, hold, resume or finish.

An operator is polled by the mission at every tick with the simulated (or vehicle)
time and returns the commands issued since the last poll. Three are provided:

* :class:`NoOperator` never says anything: the robot goes autonomous after each
  timeout (pure autonomy).
* :class:`ScriptedOperator` replays a timeline of commands (YAML or JSON), for tests
  and offline studies.
* :class:`QueueOperator` takes commands pushed from another thread (the web console);
  it is thread-safe and stamps each command with the mission time at which it is
  polled, so the mission stays deterministic in its own clock.

The mission shows its suggestions and status to the operator through
:meth:`Operator.present`.
"""

from __future__ import annotations

import json
import logging
import queue
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Protocol, Sequence, runtime_checkable

import numpy as np
import yaml

from merrow.frames import FloatArray

logger = logging.getLogger(__name__)


class Action(str, Enum):
    """What an operator can ask for."""

    SELECT = "select"
    """Go to one of the presented suggestions (by id or by rank)."""
    INJECT = "inject"
    """Go to an own goal pose ``[x, y, z, yaw]`` (validated by the motion layer)."""
    HOLD = "hold"
    """Stop and hold station until told otherwise."""
    RESUME = "resume"
    """Leave hold: back to suggestions (shared mode) and the autonomy timeout."""
    FINISH = "finish"
    """End the mission."""


@dataclass(frozen=True)
class OperatorCommand:
    """One command of an operator.

    Attributes:
        t: Mission time at which the command was issued (s).
        action: What is asked for.
        suggestion_id: For ``SELECT``: the id of a presented suggestion.
        rank: For ``SELECT`` without an id: 0 is the best presented suggestion.
        goal: For ``INJECT``: ``[x, y, z, yaw]`` in NED (m, rad).
        operator: Who issued it (for the log).
    """

    t: float
    action: Action
    suggestion_id: str | None = None
    rank: int | None = None
    goal: FloatArray | None = None
    operator: str = "operator"

    def __post_init__(self) -> None:
        if (
            isinstance(self.t, bool)
            or not isinstance(self.t, (int, float, np.integer, np.floating))
            or not np.isfinite(self.t)
            or self.t < 0
        ):
            raise ValueError(f"t: expected a time >= 0 in seconds, got {self.t!r}")
        if self.rank is not None and (
            isinstance(self.rank, bool) or not isinstance(self.rank, (int, np.integer)) or self.rank < 0
        ):
            raise ValueError(f"rank: expected an integer >= 0 (0 is the best suggestion), got {self.rank!r}")
        if self.suggestion_id is not None and not isinstance(self.suggestion_id, str):
            raise ValueError(f"suggestion_id: expected a string, got {self.suggestion_id!r}")
        if self.action is Action.SELECT and self.suggestion_id is None and self.rank is None:
            raise ValueError("a select command needs a suggestion_id or a rank")
        if self.action is Action.INJECT:
            try:
                goal = None if self.goal is None else np.asarray(self.goal, dtype=float)
            except (TypeError, ValueError):
                goal = None
            if goal is None or goal.shape != (4,) or not np.all(np.isfinite(goal)):
                raise ValueError(f"goal: an inject command needs a finite goal [x, y, z, yaw], got {self.goal!r}")
            object.__setattr__(self, "goal", goal)
        elif self.goal is not None:
            raise ValueError(f"goal: only an inject command takes a goal, got {self.goal!r} for {self.action.value}")


@dataclass(frozen=True)
class PresentedSuggestion:
    """What the operator is shown of one suggestion.

    Attributes:
        id: Stable id of the suggestion.
        rank: 0 for the best over all sets.
        source: Generator that produced it (``local``, ``global``, ``frontier``).
        goal: ``[x, y, z, yaw]`` NED (m, rad).
        utility: Total utility in [0, 1].
    """

    id: str
    rank: int
    source: str
    goal: FloatArray
    utility: float


@dataclass(frozen=True)
class MissionStatus:
    """What the operator is shown of the mission.

    Attributes:
        t: Mission time (s).
        mode: ``shared``, ``autonomous``, ``hold`` or ``finished``.
        seconds_to_autonomy: Time left before the robot picks on its own, or None.
        active_goal: The goal being flown to, or None.
    """

    t: float
    mode: str
    seconds_to_autonomy: float | None
    active_goal: FloatArray | None


@runtime_checkable
class Operator(Protocol):
    """Anything that can command the mission."""

    def poll(self, t: float) -> list[OperatorCommand]:
        """Commands issued up to time ``t`` and not yet returned."""
        ...

    def present(self, status: MissionStatus, suggestions: Sequence[PresentedSuggestion]) -> None:
        """Show the current status and suggestions."""
        ...


class NoOperator:
    """Nobody at the console: the robot goes autonomous after every timeout."""

    def poll(self, t: float) -> list[OperatorCommand]:
        """Always nothing."""
        return []

    def present(self, status: MissionStatus, suggestions: Sequence[PresentedSuggestion]) -> None:
        """Nobody looks."""


@dataclass
class ScriptedOperator:
    """Replays a timeline of commands, each released once its time has come.

    Attributes:
        commands: The timeline, in any order (sorted on construction).
        presented: The last status and suggestions shown (for inspection in tests).
    """

    commands: list[OperatorCommand]
    presented: tuple[MissionStatus, tuple[PresentedSuggestion, ...]] | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        self.commands = sorted(self.commands, key=lambda c: c.t)
        self._next = 0

    @classmethod
    def from_file(cls, path: str | Path) -> ScriptedOperator:
        """Load a timeline from YAML or JSON.

        The file holds a list of mappings with ``t``, ``action`` and the action's fields
        (``id`` or ``rank``; ``goal``).

        Raises:
            ValueError: naming the file, the entry and what was expected.
        """
        path = Path(path)
        try:
            if not path.is_file():
                raise OSError("not a regular file" if path.exists() else "no such file")
            with path.open("rb") as handle:
                raw = handle.read(MAX_TIMELINE_BYTES + 1)
            if len(raw) > MAX_TIMELINE_BYTES:
                raise ValueError(f"larger than {MAX_TIMELINE_BYTES // (1024 * 1024)} MiB")
            text = raw.decode("utf-8")
            data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
        except (OSError, ValueError, yaml.YAMLError) as exc:
            raise ValueError(f"{path}: cannot read operator timeline ({' '.join(str(exc).split())})") from None
        except RecursionError:
            raise ValueError(f"{path}: cannot read operator timeline (nested too deeply)") from None
        entries = data.get("commands") if isinstance(data, dict) else data
        if not isinstance(entries, list):
            raise ValueError(f"{path}: expected a list of commands (or a mapping with key 'commands')")
        return cls([command_from_mapping(entry, f"{path}: commands[{i}]") for i, entry in enumerate(entries)])

    def poll(self, t: float) -> list[OperatorCommand]:
        """Commands whose time is at or before ``t``, once each."""
        released = []
        while self._next < len(self.commands) and self.commands[self._next].t <= t:
            released.append(self.commands[self._next])
            self._next += 1
        return released

    def present(self, status: MissionStatus, suggestions: Sequence[PresentedSuggestion]) -> None:
        """Keep what was shown, for inspection."""
        self.presented = (status, tuple(suggestions))


_COMMAND_KEYS = {"t", "action", "id", "rank", "goal", "operator"}
MAX_TIMELINE_BYTES = 4 * 1024 * 1024
"""Largest operator timeline file read (a timeline is a few kB; this refuses devices and dumps)."""


def command_from_mapping(entry: Any, where: str = "command") -> OperatorCommand:
    """Build a command from a mapping such as ``{t: 30, action: select, rank: 0}``.

    Raises:
        ValueError: naming ``where``, the key and what was expected.
    """
    if not isinstance(entry, dict):
        raise ValueError(f"{where}: expected a mapping with keys t and action, got {entry!r}")
    unknown = set(entry) - _COMMAND_KEYS
    if unknown:
        raise ValueError(
            f"{where}: unknown key(s) {sorted(map(str, unknown))}; expected some of {sorted(_COMMAND_KEYS)}"
        )
    try:
        action = Action(entry.get("action"))
    except (TypeError, ValueError):
        raise ValueError(
            f"{where}: action: expected one of {[a.value for a in Action]}, got {entry.get('action')!r}"
        ) from None
    t = entry.get("t")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not np.isfinite(t) or t < 0:
        raise ValueError(f"{where}: t: expected a time >= 0 in seconds, got {t!r}")
    try:
        return OperatorCommand(
            t=float(t),
            action=action,
            suggestion_id=None if entry.get("id") is None else _identifier(entry["id"]),
            rank=entry.get("rank"),
            goal=entry.get("goal"),
            operator=_identifier(entry.get("operator", "script"), "operator"),
        )
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def _identifier(value: Any, key: str = "id") -> str:
    if isinstance(value, bool) or not isinstance(value, (str, int)):
        raise ValueError(f"{key}: expected a name or number, got {value!r}")
    return str(value)


class QueueOperator:
    """Commands pushed from another thread (a console), stamped when polled.

    Args:
        name: Who is at the console (for the log).
    """

    def __init__(self, name: str = "console") -> None:
        self.name = name
        self._queue: queue.SimpleQueue[dict[str, Any]] = queue.SimpleQueue()
        self._latest: tuple[MissionStatus, tuple[PresentedSuggestion, ...]] | None = None

    def push(
        self, action: Action | str, *, suggestion_id: str | None = None, rank: int | None = None, goal: Any = None
    ) -> None:
        """Queue a command (any thread). It takes effect at the next poll."""
        self._queue.put({"action": Action(action), "suggestion_id": suggestion_id, "rank": rank, "goal": goal})

    def poll(self, t: float) -> list[OperatorCommand]:
        """Queued commands, stamped with the mission time ``t``; malformed ones are dropped."""
        commands: list[OperatorCommand] = []
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return commands
            try:
                commands.append(OperatorCommand(t=t, operator=self.name, **item))
            except (TypeError, ValueError) as exc:
                logger.warning("%s: command refused at t=%.2f s: %s", self.name, t, exc)

    def present(self, status: MissionStatus, suggestions: Sequence[PresentedSuggestion]) -> None:
        """Keep the latest status for the console thread to read."""
        self._latest = (status, tuple(suggestions))

    @property
    def latest(self) -> tuple[MissionStatus, tuple[PresentedSuggestion, ...]] | None:
        """The last status and suggestions presented (read from any thread)."""
        return self._latest
