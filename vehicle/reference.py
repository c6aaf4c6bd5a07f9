"""The reference the autonomy hands the control loop, and the failsafes' own references.

The autonomy runs at 1-2 Hz, the control loop at 20-50 Hz, possibly in another process:
each autonomy tick sends a :class:`ReferenceWindow`, its reference sampled over the next
seconds, which the control loop interpolates. Past the window's end the last pose is
held at rest, so a stalled autonomy stops the vehicle instead of leaving it flying.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from merrow.frames import FloatArray
from merrow.types import ReferenceSample, VehicleState

__all__ = ["ReferenceWindow", "depth_heading_hold", "hold_at", "surfacing"]


@dataclass(frozen=True)
class ReferenceWindow:
    """A reference sampled at regular times (plain arrays: cheap to send between processes).

    Attributes:
        times: Sample times (s, mission time), increasing, shape ``(n,)``.
        samples: ``(n, 12)``: position, velocity and acceleration ``[x, y, z, yaw]``.
        camera_pitch: The camera pitch (rad, body frame) the autonomy asks for, or None
            (a fixed camera).
    """

    times: FloatArray
    samples: FloatArray
    camera_pitch: float | None = None

    @classmethod
    def sample(
        cls, reference: Callable[[float], ReferenceSample], t0: float, horizon: float, step: float
    ) -> ReferenceWindow:
        """Sample ``reference(t)`` from ``t0`` over ``horizon`` (s) every ``step`` (s)."""
        n = max(2, int(round(horizon / step)) + 1)
        times = t0 + step * np.arange(n, dtype=float)
        rows = np.empty((n, 12))
        for i, t in enumerate(times):
            ref = reference(float(t))
            rows[i, 0:4] = ref.position
            rows[i, 4:8] = ref.velocity
            rows[i, 8:12] = ref.acceleration
        return cls(times, rows)

    @property
    def end(self) -> float:
        """Time of the last sample (s)."""
        return float(self.times[-1])

    def at(self, t: float) -> ReferenceSample:
        """The reference at ``t``: interpolated inside, the first/last pose at rest outside."""
        times = self.times
        if t >= times[-1]:
            return ReferenceSample(t, self.samples[-1, 0:4].copy(), np.zeros(4), np.zeros(4))
        if t <= times[0]:
            row = self.samples[0]
        else:
            i = int(np.searchsorted(times, t)) - 1
            w = (t - times[i]) / (times[i + 1] - times[i])
            a, b = self.samples[i], self.samples[i + 1]
            row = a + w * (b - a)
            # yaw interpolated on the short way round
            d = np.angle(np.exp(1j * (b[3] - a[3])))
            row[3] = a[3] + w * d
        return ReferenceSample(t, row[0:4].copy(), row[4:8].copy(), row[8:12].copy())


def _pose4(state: VehicleState) -> FloatArray:
    return np.array([state.eta[0], state.eta[1], state.eta[2], state.eta[5]])


def hold_at(t: float, pose: FloatArray) -> ReferenceSample:
    """Hold ``pose`` ``[x, y, z, yaw]`` at rest."""
    return ReferenceSample(t, np.asarray(pose, dtype=float).copy(), np.zeros(4), np.zeros(4))


def depth_heading_hold(t: float, estimate: VehicleState, depth: float, heading: float) -> ReferenceSample:
    """Hold ``depth`` (from the pressure sensor) and ``heading``; horizontally only brake.

    The horizontal position follows the (untrusted) estimate, so the controller sees no
    horizontal error and only damps the horizontal velocity.
    """
    return ReferenceSample(t, np.array([estimate.eta[0], estimate.eta[1], depth, heading]), np.zeros(4), np.zeros(4))


def surfacing(t: float, start: FloatArray, t_start: float, speed: float) -> ReferenceSample:
    """Rise from ``start`` ``[x, y, z, yaw]`` (at ``t_start``) to the surface at ``speed`` (m/s)."""
    pose = np.asarray(start, dtype=float).copy()
    depth = max(0.0, float(start[2]) - speed * max(0.0, t - t_start))
    velocity = np.zeros(4)
    if depth > 0.0:
        velocity[2] = -speed
    pose[2] = depth
    return ReferenceSample(t, pose, velocity, np.zeros(4))
