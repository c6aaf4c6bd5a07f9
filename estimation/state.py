"""The layout of the navigation EKF's state vector (31 values), named once.

:data:`STATE_LAYOUT` names the blocks; the module-level slices (:data:`POSITION`,
:data:`ATTITUDE`, ...) are the same blocks for indexing, shared by the filter
(:mod:`merrow.estimation.ekf`) and the measurement models (:mod:`merrow.estimation.sensors`).
"""

from __future__ import annotations

import numpy as np

STATE_LAYOUT: dict[str, slice] = {
    "position": slice(0, 3),
    "attitude": slice(3, 6),
    "velocity": slice(6, 9),
    "gyro_bias": slice(9, 12),
    "accel_bias": slice(12, 15),
    "current": slice(15, 18),
    "clone_position": slice(18, 21),
    "clone_attitude": slice(21, 24),
    "heading_bias": slice(24, 25),
    "damping_scale": slice(25, 28),
    "force_bias": slice(28, 31),
}
"""Slices of the EKF state vector: position (m, NED), attitude ``[roll, pitch, yaw]``
(rad), body velocity (m/s, FRD), gyro bias (rad/s), accelerometer bias (m/s^2), water
current (m/s, NED), the cloned keyframe pose, the constant heading bias of the
AHRS compass (rad), and two errors of the vehicle model the filter considers but never
estimates (:data:`CONSIDERED`): the relative error of the surge, sway and heave damping
(1) and a constant unmodelled force (N, NED), e.g. a ballast error or a tether's pull."""


def state_span(first: str, last: str) -> slice:
    """The contiguous slice of :data:`STATE_LAYOUT` from block ``first`` to block ``last`` (both included)."""
    return slice(STATE_LAYOUT[first].start, STATE_LAYOUT[last].stop)


def state_mask(blocks: tuple[str, ...]) -> np.ndarray:
    """A boolean mask over the state that is True on the named blocks of :data:`STATE_LAYOUT`."""
    mask = np.zeros(N_STATE, dtype=bool)
    for block in blocks:
        mask[STATE_LAYOUT[block]] = True
    return mask


POSITION = STATE_LAYOUT["position"]
ATTITUDE = STATE_LAYOUT["attitude"]
VELOCITY = STATE_LAYOUT["velocity"]
GYRO_BIAS = STATE_LAYOUT["gyro_bias"]
ACCEL_BIAS = STATE_LAYOUT["accel_bias"]
CURRENT = STATE_LAYOUT["current"]
CLONE_POSITION = STATE_LAYOUT["clone_position"]
CLONE_ATTITUDE = STATE_LAYOUT["clone_attitude"]
HEADING_BIAS = STATE_LAYOUT["heading_bias"]
DAMPING_SCALE = STATE_LAYOUT["damping_scale"]
FORCE_BIAS = STATE_LAYOUT["force_bias"]

POSE = state_span("position", "attitude")
"""The pose ``[x, y, z, roll, pitch, yaw]``."""

CLONE = state_span("clone_position", "clone_attitude")
"""The pose cloned at the last visual-odometry keyframe."""

N_CORE = CURRENT.stop
"""Size of the state without the keyframe clone and the heading bias (18)."""

N_STATE = FORCE_BIAS.stop
"""Size of the full state (31)."""

CONSIDERED = ("damping_scale", "force_bias")
"""Blocks no update changes (Schmidt-Kalman consider states): their values stay 0 and
their variance what the settings give, so the model's errors widen the covariance of
what they are confused with (the current) instead of hiding in its estimate."""

DEPTH = slice(POSITION.start + 2, POSITION.start + 3)
"""The NED z of the position (depth), as a one-element slice."""
