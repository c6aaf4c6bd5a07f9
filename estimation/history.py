"""The navigation EKF's message history, kept so that late messages are fused at their own time.

Every message is logged with the filter's state just before it (a :class:`Snapshot`).
A message older than the filter's time goes in at its place in the log: the filter
restores the snapshot found there and replays the later messages.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

from merrow.frames import FloatArray
from merrow.types import ImuSample


@dataclass
class Snapshot:
    """The filter's state before a message.

    Attributes:
        x: State vector.
        P: State covariance.
        t: Filter time (s).
        t_imu: Time of the last IMU sample (s), None before the first.
        gyro: Last gyro reading (rad/s).
        accel: Last specific-force reading (m/s^2).
        tau: Commanded body wrench (N, N m), None before the first.
        tau_lagged: The wrench the thrusters give by now (the command through the
            model's thruster lag), None before the first command.
        clone_t: Time of the cloned keyframe (s), None before the first VO sample.
        t_model: Time of the last model-aided update (s).
        t_vo: Time of the last fused VO update (s).
    """

    x: FloatArray
    P: FloatArray
    t: float
    t_imu: float | None
    gyro: FloatArray
    accel: FloatArray
    tau: FloatArray | None
    tau_lagged: FloatArray | None
    clone_t: float | None
    t_model: float
    t_vo: float


@dataclass
class Entry:
    """A logged message.

    Attributes:
        t: Time of the message (s).
        order: Arrival order (ties in time keep it).
        message: The message, or ``("tau", t, wrench)`` for a control input.
        before: The filter's state before the message.
    """

    t: float
    order: int
    message: object
    before: Snapshot


def insertion_index(log: list[Entry], t: float) -> int:
    """Where a late message at ``t`` (s) goes in ``log``: after the entries at or before ``t``.

    The state at ``t`` is the one predicted to ``t``, so the message goes in right
    after the IMU sample at ``t`` (ahead of other messages stamped ``t``).
    """
    i = bisect.bisect_right([e.t for e in log], t)
    while i > 0 and abs(log[i - 1].t - t) <= 1e-9 and not isinstance(log[i - 1].message, ImuSample):
        i -= 1
    return i


def trim(log: list[Entry], horizon: float) -> None:
    """Drop the entries of ``log`` no longer needed to replay from ``horizon`` (s) on (keeps the last one)."""
    drop = 0
    while drop < len(log) - 1 and log[drop + 1].t < horizon:
        drop += 1
    if drop:
        del log[:drop]
