"""Files of a run written so a reader never sees half of one: atomic writes, snapshots, states, summary.

Every output is written into a temporary file in the same folder, synced and renamed
over the output (:func:`atomic_write`), with the permissions of any new file under the
process umask; :class:`SnapshotSettings` says how often a run rewrites its outputs while
it goes, so a killed run leaves them (``merrow recover`` makes them whole).
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Callable

import numpy as np

from merrow import checks
from merrow.frames import FloatArray
from merrow.sim.sim_log import SimulationLog


@dataclass(frozen=True)
class SnapshotSettings:
    """How often a run rewrites its outputs while it goes, so a killed run leaves them.

    Every snapshot is written atomically (a temporary file in the same folder, synced,
    then renamed over the output), so a reader sees the previous snapshot or the new one.

    Attributes:
        metrics_period: Simulated time between two snapshots of the metrics or summary (s).
        map_period: Simulated time between two snapshots of the map (s).
        states_period: Simulated time between two snapshots of the state log (s).
    """

    metrics_period: float = 10.0
    map_period: float = 30.0
    states_period: float = 30.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "metrics_period", "map_period", "states_period")


class Periodic:
    """True once every ``period`` of simulated time: ``due(t)`` after each step."""

    def __init__(self, period: float, start: float = 0.0) -> None:
        self.period = period
        self._next = start + period

    def due(self, t: float) -> bool:
        """True (once) when ``t`` reached the next multiple of the period."""
        if t + 1e-9 < self._next:
            return False
        while self._next <= t + 1e-9:
            self._next += self.period
        return True


def file_mode() -> int:
    """Permissions of a new output file under the process umask (0644 under umask 022)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def fix_mode(path: str | Path) -> None:
    """Give an output written through a ``tempfile`` (mode 0600) the mode of any new file."""
    os.chmod(path, file_mode())


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> None:
    """Write a file atomically.

    ``write`` fills a temporary file in the same folder, which is synced to disk and
    renamed over ``path`` (a reader never sees a partial file); what it returns is ignored.
    """
    target = Path(path)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fchmod(fh.fileno(), file_mode())
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    sync_folder(target.parent)


def sync_folder(folder: str | Path) -> None:
    """Sync a folder's entries (a rename in it survives a power loss)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems cannot sync a folder
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write a text file (UTF-8) atomically (see :func:`atomic_write`)."""
    atomic_write(path, lambda fh: fh.write(text.encode()))


def save_states(path: str | Path, log: SimulationLog, thruster_names: list[str] | None = None) -> None:
    """Write the log's columns into a compressed ``.npz`` file (see :meth:`SimulationLog.arrays`)."""
    # Any: numpy's stub types every keyword of savez_compressed as an array or its
    # allow_pickle flag; the column names never collide with that flag.
    arrays: dict[str, Any] = log.arrays()
    if thruster_names is not None:
        arrays["thruster_names"] = np.array(thruster_names, dtype=str)
    atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays))


def travelled_distance(eta: FloatArray) -> float:
    """Length of the path (m) through the positions of a pose array (N, 6)."""
    if len(eta) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(eta[:, :3], axis=0), axis=1).sum())


def write_summary(path: str | Path, summary: dict[str, Any]) -> None:
    """Write the summary dictionary as indented JSON (atomically)."""
    atomic_write_text(path, json.dumps(summary, indent=2, default=float) + "\n")
