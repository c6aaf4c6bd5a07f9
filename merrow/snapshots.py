"""Outputs of a mission written while it runs, so a killed run (SIGKILL, power loss) leaves them.

:class:`MissionJournal` follows one :class:`merrow.mission.MissionRunner` into its output
folder: every autonomy event is appended to ``events.jsonl`` as it happens (one JSON
object per line, flushed), and ``metrics.json`` (marked ``"complete": false``),
``map.bt`` and ``states.npz`` are rewritten atomically every few simulated seconds
(:class:`merrow.sim.recording.SnapshotSettings`). :func:`merrow.mission.write_outputs`
writes the final versions (``"complete": true``). :class:`FleetJournal` does the same
for every vehicle of a fleet and for ``fleet_metrics.json``. ``merrow recover`` rebuilds
``metrics.json`` from what a killed run left (:mod:`merrow.recover`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from merrow.mission import MissionRunner, mission_metrics, save_map
from merrow.sim.recording import Periodic, SnapshotSettings, atomic_write_text, save_states

if TYPE_CHECKING:
    from merrow.fleet import FleetRunner

__all__ = ["EVENTS_NAME", "FleetJournal", "MissionJournal"]

EVENTS_NAME = "events.jsonl"
"""The event journal of a mission: one JSON object (``t``, ``what``, ``detail``) per line."""


class MissionJournal:
    """Writes a running mission's events as they happen and snapshots of its outputs.

    Args:
        runner: A runner that was set up.
        folder: Its output folder (created).
        settings: Snapshot periods.

    Call :meth:`after_tick` after every :meth:`MissionRunner.step` and :meth:`close` at
    the end (before the final :func:`merrow.mission.write_outputs`).

    """

    def __init__(self, runner: MissionRunner, folder: str | Path, settings: SnapshotSettings | None = None) -> None:
        self.runner = runner
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.settings = settings or SnapshotSettings()
        t0 = runner.t
        self._metrics_due = Periodic(self.settings.metrics_period, t0)
        self._map_due = Periodic(self.settings.map_period, t0)
        self._states_due = Periodic(self.settings.states_period, t0)
        self._events_written = 0
        path = self.folder / EVENTS_NAME
        self._events: IO[str] | None = open(path, "w", encoding="utf-8")  # open for the whole run
        self.snapshots_written = 0

    def after_tick(self) -> None:
        """Append the new events; write the snapshots that are due at the runner's time."""
        self.write_events()
        t = self.runner.t
        if self._metrics_due.due(t):
            self.write_metrics()
        if self._map_due.due(t):
            save_map(self.runner, self.folder / "map.bt")
        if self._states_due.due(t):
            save_states(
                self.folder / "states.npz",
                self.runner.simulator.log,
                [th.name for th in self.runner.config.scenario.vehicle.thrusters],
            )

    def write_events(self) -> None:
        """Append the events since the last call to ``events.jsonl`` (flushed)."""
        events = self.runner.engine.state.events
        if self._events is None or self._events_written >= len(events):
            return
        for event in events[self._events_written :]:
            self._events.write(
                json.dumps({"t": event.t, "what": event.what, "detail": event.detail}, default=str) + "\n"
            )
        self._events_written = len(events)
        self._events.flush()

    def write_metrics(self) -> None:
        """Write a snapshot of ``metrics.json`` (``"complete": false``) atomically."""
        if self._events is not None:
            os.fsync(self._events.fileno())
        metrics = mission_metrics(self.runner, None, complete=False)
        atomic_write_text(self.folder / "metrics.json", json.dumps(metrics, indent=2, default=float) + "\n")
        self.snapshots_written += 1

    def close(self) -> None:
        """Append the last events and close ``events.jsonl``; safe to call twice."""
        if self._events is not None:
            self.write_events()
            os.fsync(self._events.fileno())
            self._events.close()
            self._events = None


class FleetJournal:
    """A :class:`MissionJournal` per vehicle of a fleet, and snapshots of ``fleet_metrics.json``.

    Args:
        fleet: A fleet that was set up.
        out: The mission's output folder (each vehicle in its own sub-folder when there
            are several, as :func:`merrow.mission.write_outputs` does).
        settings: Snapshot periods.

    """

    def __init__(self, fleet: FleetRunner, out: str | Path, settings: SnapshotSettings | None = None) -> None:
        self.fleet = fleet
        self.out = Path(out)
        self.settings = settings or SnapshotSettings()
        several = len(fleet.runners) > 1
        self.vehicles = {
            name: MissionJournal(runner, self.out / name if several else self.out, self.settings)
            for name, runner in fleet.runners.items()
        }
        self._metrics_due = Periodic(self.settings.metrics_period, fleet.t)

    def after_tick(self, t: float | None = None, coverage: float | None = None) -> None:
        """Journal every vehicle and snapshot the fleet metrics when due (a ``progress`` callback)."""
        for journal in self.vehicles.values():
            journal.after_tick()
        if self._metrics_due.due(self.fleet.t):
            metrics: dict[str, Any] = self.fleet.metrics()
            metrics["complete"] = False
            metrics["interrupted"] = False
            atomic_write_text(self.out / "fleet_metrics.json", json.dumps(metrics, indent=2, default=str) + "\n")

    def close(self) -> None:
        """Close every vehicle's journal."""
        for journal in self.vehicles.values():
            journal.close()
