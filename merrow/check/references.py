"""Recorded trajectories as references: a CSV file of poses over time, or a previous run's ``states.npz``.

CSV: a header row naming the columns ``t,x,y,z,yaw`` (yaw in radians) or
``t,x,y,z,yaw_deg`` (degrees), then one row per sample: time (s), NED position (m) and
heading. Times must increase strictly; they are taken relative to the first row, so the
reference starts at simulated time 0. Lines starting with ``#`` are comments.

``states.npz`` (written by ``merrow sim``): its ``t`` and true pose ``eta`` columns;
or a check run's ``series.npz``: its ``t``, ``position`` and ``yaw``; kept about every 0.1 s.

The reference interpolates the poses linearly (the heading unwrapped first); its
velocity is the slope of each piece and its acceleration zero, so a controller's
feed-forward follows the recorded motion.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from merrow.frames import FloatArray, wrap_angle
from merrow.types import ReferenceSample

__all__ = ["SampledTrajectory", "read_trajectory"]

_NPZ_STEP = 0.1
MAX_ROWS = 1_000_000
"""Most samples read from a trajectory file."""


class SampledTrajectory:
    """A piecewise-linear reference through time-stamped poses; implements :class:`merrow.types.Trajectory`.

    Args:
        times: (N,) strictly increasing times (s), N >= 2.
        poses: (N, 4) ``[x, y, z, yaw]`` (NED m, rad).
        start_time: Time (s) the first pose is reached at.
    """

    def __init__(self, times: FloatArray, poses: FloatArray, start_time: float = 0.0) -> None:
        t = np.asarray(times, dtype=float).ravel()
        p = np.asarray(poses, dtype=float).reshape(-1, 4).copy()
        if len(t) < 2 or len(t) != len(p):
            raise ValueError(f"expected at least 2 samples with one pose each, got {len(t)} times and {len(p)} poses")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
            raise ValueError("expected finite times and poses")
        if np.any(np.diff(t) <= 0):
            row = int(np.argmax(np.diff(t) <= 0)) + 1
            raise ValueError(f"expected strictly increasing times, sample {row} is at {t[row]} s after {t[row - 1]} s")
        p[:, 3] = np.unwrap(p[:, 3])
        self._t = t - t[0] + float(start_time)
        self._p = p
        self._v = np.diff(p, axis=0) / np.diff(t)[:, None]

    @property
    def start_time(self) -> float:
        """Time (s) of the first sample."""
        return float(self._t[0])

    @property
    def duration(self) -> float:
        """Time (s) from the first to the last sample."""
        return float(self._t[-1] - self._t[0])

    @property
    def poses(self) -> FloatArray:
        """The poses ``[x, y, z, yaw]`` (yaw unwrapped), shape (N, 4)."""
        return self._p.copy()

    @property
    def times(self) -> FloatArray:
        """The sample times (s), shape (N,)."""
        return self._t.copy()

    def sample(self, t: float) -> ReferenceSample:
        """The interpolated pose at ``t`` (s); before the start and after the end the end poses, at rest."""
        t = float(t)
        if t <= self._t[0] or t >= self._t[-1]:
            position = self._p[0] if t <= self._t[0] else self._p[-1]
            velocity = np.zeros(4)
        else:
            k = int(np.searchsorted(self._t, t, side="right")) - 1
            velocity = self._v[k].copy()
            position = self._p[k] + velocity * (t - self._t[k])
        position = position.copy()
        position[3] = float(wrap_angle(position[3]))
        return ReferenceSample(t=t, position=position, velocity=velocity, acceleration=np.zeros(4))


def _read_csv(path: Path) -> SampledTrajectory:
    with path.open(newline="") as handle:
        rows = [row for row in csv.reader(handle) if row and not row[0].lstrip().startswith("#")]
    if not rows:
        raise ValueError("expected a header row t,x,y,z,yaw (or yaw_deg), the file is empty")
    header = [name.strip() for name in rows[0]]
    if header not in (["t", "x", "y", "z", "yaw"], ["t", "x", "y", "z", "yaw_deg"]):
        raise ValueError(f"expected the header t,x,y,z,yaw (rad) or t,x,y,z,yaw_deg, got {','.join(header)}")
    if len(rows) - 1 > MAX_ROWS:
        raise ValueError(f"expected at most {MAX_ROWS} rows, got {len(rows) - 1}")
    values = np.empty((len(rows) - 1, 5))
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != 5:
            raise ValueError(f"line {i}: expected 5 values, got {len(row)}")
        try:
            values[i - 2] = [float(v) for v in row]
        except ValueError:
            raise ValueError(f"line {i}: expected numbers, got {','.join(row)}") from None
        if not all(math.isfinite(v) for v in values[i - 2]):
            raise ValueError(f"line {i}: expected finite numbers, got {','.join(row)}")
    if header[-1] == "yaw_deg":
        values[:, 4] = np.radians(values[:, 4])
    return SampledTrajectory(values[:, 0], values[:, 1:])


def _read_states(path: Path) -> SampledTrajectory:
    with np.load(path) as data:
        if "t" in data and "eta" in data:
            t = np.asarray(data["t"], dtype=float).ravel()
            poses = np.asarray(data["eta"], dtype=float).reshape(len(t), 6)[:, [0, 1, 2, 5]]
        elif "t" in data and "position" in data and "yaw" in data:
            t = np.asarray(data["t"], dtype=float).ravel()
            poses = np.column_stack(
                [np.asarray(data["position"], dtype=float).reshape(len(t), 3), np.asarray(data["yaw"], dtype=float)]
            )
        else:
            raise ValueError(
                "expected the arrays t and eta of a run's states.npz (or t, position, yaw of a series.npz)"
            )
    if len(t) < 2:
        raise ValueError(f"expected at least 2 states, got {len(t)}")
    keep = np.unique(np.searchsorted(t, np.arange(t[0], t[-1], _NPZ_STEP)))
    keep = np.union1d(keep, [len(t) - 1])
    return SampledTrajectory(t[keep], poses[keep])


def read_trajectory(path: str | Path) -> SampledTrajectory:
    """Read a trajectory file (``.csv`` or a run's ``.npz``).

    Raises:
        ValueError: naming the line or array that is wrong.
        OSError: when the file cannot be read.
    """
    path = Path(path)
    if path.suffix.lower() == ".npz":
        return _read_states(path)
    if path.suffix.lower() == ".csv":
        return _read_csv(path)
    raise ValueError(f"expected a .csv file or a run's states.npz, got {path.name}")
