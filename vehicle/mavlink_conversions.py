"""Units, frames and message layouts between merrow and MAVLink (ArduSub).

Pure functions, no link: each either turns a received pymavlink message into a merrow
value or builds the pymavlink message object for a merrow value, so every conversion is
tested against pymavlink's own definitions (pack, parse) without an autopilot.

MAVLink's conventions, as the message definitions state them and ArduSub sends them:

* body frame FRD and local frame NED, like :mod:`merrow.frames`;
* ``SCALED_IMU*`` and ArduPilot's ``RAW_IMU``: acceleration in milli-g (mG), angular
  rate in mrad/s. The accelerometer reads specific force (level at rest: z = -1000 mG),
  the same sign convention as :class:`merrow.types.ImuSample`;
* ``SCALED_PRESSURE*``: absolute pressure in hPa; depth = (p - p_surface) / (rho g);
* ``ATTITUDE``: roll, pitch, yaw (rad), ZYX Euler angles of the body in NED;
* covariances in ``VISION_POSITION_ESTIMATE`` and ``ODOMETRY`` are the upper-right
  triangle of the symmetric matrix, row by row (21 values for 6 x 6); the 3 x 3 of
  ``VISION_SPEED_ESTIMATE`` is the full matrix row-major (9 values); a first value NaN
  means "unknown";
* ``ODOMETRY``: position in ``frame_id`` (here ``MAV_FRAME_LOCAL_FRD``, whose axes are
  NED for a local frame), quaternion ``[w, x, y, z]`` of the body in it, velocity in
  ``child_frame_id`` (``MAV_FRAME_BODY_FRD``), i.e. ``nu[:3]``;
* ``MANUAL_CONTROL``: x, y, r in [-1000, 1000], z in [0, 1000] with 500 neutral and
  larger values meaning *up* (ArduSub's throttle).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pymavlink.dialects.v20 import ardupilotmega as mav

from merrow import checks
from merrow.frames import FloatArray, Pose
from merrow.types import AttitudeSample, ImuSample, PressureDepthSample, ReferenceSample, VehicleState

__all__ = [
    "GRAVITY",
    "TYPE_MASK_POSITION",
    "TYPE_MASK_POSITION_VELOCITY",
    "TYPE_MASK_POSITION_VELOCITY_ACCELERATION",
    "ClockSync",
    "WrenchLimits",
    "attitude_from_message",
    "covariance_from_upper",
    "covariance_to_upper",
    "depth_from_pressure",
    "imu_from_message",
    "manual_control_message",
    "ned_from_geodetic",
    "odometry_message",
    "position_target_message",
    "pressure_from_depth",
    "vision_position_message",
    "vision_speed_message",
]

GRAVITY = 9.80665
"""Standard gravity (m/s^2): ArduPilot's ``GRAVITY_MSS``, the g of its mG units."""

_EARTH_RADIUS = 6378137.0

_IGNORE_VEL = mav.POSITION_TARGET_TYPEMASK_VX_IGNORE | mav.POSITION_TARGET_TYPEMASK_VY_IGNORE
_IGNORE_VEL |= mav.POSITION_TARGET_TYPEMASK_VZ_IGNORE
_IGNORE_ACC = mav.POSITION_TARGET_TYPEMASK_AX_IGNORE | mav.POSITION_TARGET_TYPEMASK_AY_IGNORE
_IGNORE_ACC |= mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE

TYPE_MASK_POSITION = _IGNORE_VEL | _IGNORE_ACC | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
"""Position and yaw only (0x09F8; 0x0DF8 also ignores yaw)."""
TYPE_MASK_POSITION_VELOCITY = _IGNORE_ACC
"""Position, velocity, yaw and yaw rate (0x01C0): what ArduSub's GUIDED accepts with a velocity."""
TYPE_MASK_POSITION_VELOCITY_ACCELERATION = 0
"""Everything used. ArduSub (4.7) drops a target whose acceleration is not ignored."""


def imu_from_message(t: float, msg: mav.MAVLink_message) -> ImuSample:
    """An :class:`ImuSample` from ``SCALED_IMU``/``SCALED_IMU2``/``SCALED_IMU3``/``RAW_IMU`` (mG, mrad/s)."""
    gyro = np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float) * 1e-3
    accel = np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float) * (GRAVITY * 1e-3)
    return ImuSample(t=t, angular_velocity=gyro, specific_force=accel)


def attitude_from_message(t: float, msg: mav.MAVLink_attitude_message, variance: float) -> AttitudeSample:
    """An :class:`AttitudeSample` from ``ATTITUDE``; ``variance`` (rad^2) per angle."""
    rpy = np.array([msg.roll, msg.pitch, msg.yaw], dtype=float)
    return AttitudeSample(t=t, rpy=rpy, covariance=np.eye(3) * variance)


def depth_from_pressure(press_abs_hpa: float, surface_hpa: float, density: float) -> float:
    """Depth (m, positive down) of a sensor reading ``press_abs_hpa`` in water of ``density`` (kg/m^3)."""
    return (press_abs_hpa - surface_hpa) * 100.0 / (density * GRAVITY)


def pressure_from_depth(depth: float, surface_hpa: float, density: float) -> float:
    """Absolute pressure (hPa) at ``depth`` (m): the inverse of :func:`depth_from_pressure`."""
    return surface_hpa + depth * density * GRAVITY / 100.0


def pressure_depth_from_message(
    t: float, msg: mav.MAVLink_message, surface_hpa: float, density: float, variance: float
) -> PressureDepthSample:
    """A :class:`PressureDepthSample` from ``SCALED_PRESSURE*``."""
    return PressureDepthSample(t=t, depth=depth_from_pressure(msg.press_abs, surface_hpa, density), variance=variance)


def ned_from_geodetic(lat_deg: float, lon_deg: float, alt_m: float, origin: tuple[float, float, float]) -> FloatArray:
    """NED position (m) of a geodetic point relative to ``origin`` (lat, lon deg, alt m), flat earth.

    Good to millimetres over the few hundred metres of an inspection site.
    """
    lat0, lon0, alt0 = origin
    north = math.radians(lat_deg - lat0) * _EARTH_RADIUS
    east = math.radians(lon_deg - lon0) * _EARTH_RADIUS * math.cos(math.radians(lat0))
    return np.array([north, east, alt0 - alt_m])


def covariance_to_upper(matrix: ArrayLike | None, size: int) -> list[float]:
    """The upper-right triangle of a symmetric ``size`` x ``size`` matrix, row by row; NaN-led when None."""
    n = size * (size + 1) // 2
    if matrix is None:
        return [math.nan] + [0.0] * (n - 1)
    m = np.asarray(matrix, dtype=float)
    checks.require(m.shape == (size, size), "covariance", f"expected shape ({size}, {size}), got {m.shape}")
    return [float(m[i, j]) for i in range(size) for j in range(i, size)]


def covariance_from_upper(values: ArrayLike, size: int) -> FloatArray | None:
    """The symmetric matrix of an upper-right triangle (see :func:`covariance_to_upper`); None when NaN-led."""
    v = np.asarray(values, dtype=float)
    checks.require(v.shape == (size * (size + 1) // 2,), "covariance", f"expected {size * (size + 1) // 2} values")
    if math.isnan(v[0]):
        return None
    m = np.zeros((size, size))
    m[np.triu_indices(size)] = v
    return m + np.triu(m, 1).T


def _pose_covariance(state: VehicleState, attitude_variance: float) -> FloatArray:
    cov = np.eye(6) * attitude_variance
    cov[:3, :3] = state.position_covariance if state.position_covariance is not None else np.zeros((3, 3))
    return cov


def vision_position_message(
    state: VehicleState, usec: int, attitude_variance: float, reset_counter: int = 0
) -> mav.MAVLink_vision_position_estimate_message:
    """``VISION_POSITION_ESTIMATE`` of an estimate (NED position, ZYX angles, 6 x 6 covariance)."""
    eta = np.asarray(state.eta, dtype=float)
    cov = covariance_to_upper(_pose_covariance(state, attitude_variance), 6)
    return mav.MAVLink_vision_position_estimate_message(
        usec, *(float(v) for v in eta), covariance=cov, reset_counter=reset_counter
    )


def world_velocity(state: VehicleState) -> FloatArray:
    """The estimate's linear velocity in NED (m/s): its body velocity rotated to the world."""
    return np.asarray(Pose.from_eta(state.eta).rotation @ np.asarray(state.nu[:3], dtype=float))


def vision_speed_message(
    state: VehicleState, usec: int, velocity_variance: float, reset_counter: int = 0
) -> mav.MAVLink_vision_speed_estimate_message:
    """``VISION_SPEED_ESTIMATE`` of an estimate (NED velocity, full 3 x 3 covariance row-major)."""
    v = world_velocity(state)
    cov = (np.eye(3) * velocity_variance).ravel().tolist()
    return mav.MAVLink_vision_speed_estimate_message(
        usec, float(v[0]), float(v[1]), float(v[2]), covariance=cov, reset_counter=reset_counter
    )


def odometry_message(
    state: VehicleState, usec: int, attitude_variance: float, velocity_variance: float, reset_counter: int = 0
) -> mav.MAVLink_odometry_message:
    """``ODOMETRY`` of an estimate: pose in ``LOCAL_FRD`` (NED axes), velocity in ``BODY_FRD``."""
    eta = np.asarray(state.eta, dtype=float)
    nu = np.asarray(state.nu, dtype=float)
    x, y, z, w = Pose.from_eta(eta).quaternion_xyzw()
    vel_cov = np.eye(6) * attitude_variance
    vel_cov[:3, :3] = np.eye(3) * velocity_variance
    return mav.MAVLink_odometry_message(
        usec,
        mav.MAV_FRAME_LOCAL_FRD,
        mav.MAV_FRAME_BODY_FRD,
        float(eta[0]),
        float(eta[1]),
        float(eta[2]),
        [float(w), float(x), float(y), float(z)],
        *(float(v) for v in nu),
        pose_covariance=covariance_to_upper(_pose_covariance(state, attitude_variance), 6),
        velocity_covariance=covariance_to_upper(vel_cov, 6),
        reset_counter=reset_counter,
        estimator_type=mav.MAV_ESTIMATOR_TYPE_VIO,
        quality=-1 if state.position_covariance is None else 100,
    )


def position_target_message(
    reference: ReferenceSample, time_boot_ms: int, target_system: int, target_component: int, type_mask: int
) -> mav.MAVLink_set_position_target_local_ned_message:
    """``SET_POSITION_TARGET_LOCAL_NED`` (frame ``LOCAL_NED``) of a reference sample.

    The fields always carry the reference's position, velocity, acceleration, yaw and yaw
    rate; ``type_mask`` says which of them the autopilot uses.
    """
    p, v, a = (np.asarray(x, dtype=float) for x in (reference.position, reference.velocity, reference.acceleration))
    return mav.MAVLink_set_position_target_local_ned_message(
        time_boot_ms & 0xFFFFFFFF,
        target_system,
        target_component,
        mav.MAV_FRAME_LOCAL_NED,
        type_mask,
        *(float(x) for x in p[:3]),
        *(float(x) for x in v[:3]),
        *(float(x) for x in a[:3]),
        float(math.remainder(p[3], 2 * math.pi)),
        float(v[3]),
    )


@dataclass(frozen=True)
class WrenchLimits:
    """The wrench that maps to full stick on each axis ArduSub takes from ``MANUAL_CONTROL``.

    Attributes:
        surge: Force X (N) of x = 1000 (forward).
        sway: Force Y (N) of y = 1000 (right).
        heave: Force Z (N) of z = 0 (down; z = 1000 is the same force up).
        yaw: Moment N (N m) of r = 1000 (clockwise seen from above).
    """

    surge: float = 40.0
    sway: float = 40.0
    heave: float = 40.0
    yaw: float = 10.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "surge", "sway", "heave", "yaw")


def manual_control_axes(wrench: ArrayLike, limits: WrenchLimits) -> tuple[int, int, int, int]:
    """The ``MANUAL_CONTROL`` x, y, z, r of a body wrench ``[X, Y, Z, K, M, N]`` (FRD).

    Each axis is the wrench over its limit, clipped to [-1, 1]; z is 500 minus that
    times 500 because z counts up and FRD's Z counts down. Roll and pitch moments are
    not sent: ArduSub keeps the vehicle level itself.
    """
    w = np.asarray(wrench, dtype=float)
    checks.require(w.shape == (6,), "wrench", f"expected 6 values, got shape {w.shape}")

    def norm(value: float, limit: float) -> float:
        return max(-1.0, min(1.0, value / limit))

    x = round(1000 * norm(w[0], limits.surge))
    y = round(1000 * norm(w[1], limits.sway))
    z = round(500 - 500 * norm(w[2], limits.heave))
    r = round(1000 * norm(w[5], limits.yaw))
    return x, y, z, r


def manual_control_message(
    wrench: ArrayLike, limits: WrenchLimits, target_system: int
) -> mav.MAVLink_manual_control_message:
    """``MANUAL_CONTROL`` of a body wrench (see :func:`manual_control_axes`), no buttons."""
    x, y, z, r = manual_control_axes(wrench, limits)
    return mav.MAVLink_manual_control_message(target_system, x, y, z, r, 0)


class ClockSync:
    """Maps the autopilot's boot clock onto the runtime's monotonic clock.

    Fed with ``TIMESYNC`` round trips: the runtime sends ``ts1`` = its own time, the
    autopilot answers with ``tc1`` = its boot time (ns) and the same ``ts1``; the
    autopilot's time is taken to belong to the middle of the round trip. A least-squares
    line ``remote = offset + rate * local`` over the recent round trips with the
    shortest delays gives both the offset and the rate (1 on a real autopilot; the
    speed-up factor of a faster-than-real-time SITL). Before the first round trip,
    :meth:`observe` falls back to "the message was measured when it arrived".
    A remote clock that jumps back (the autopilot rebooted) restarts the fit.

    Args:
        window: Number of round trips kept.
    """

    def __init__(self, window: int = 16) -> None:
        self._pairs: deque[tuple[float, float, float]] = deque(maxlen=window)
        self._offset: float | None = None
        self._rate = 1.0
        self._last_remote = -math.inf

    @property
    def synchronised(self) -> bool:
        """Whether at least one round trip was used."""
        return bool(self._pairs)

    @property
    def rate(self) -> float:
        """Remote seconds per local second."""
        return self._rate

    def reset(self) -> None:
        """Forget every round trip (after a reconnect)."""
        self._pairs.clear()
        self._offset = None
        self._rate = 1.0
        self._last_remote = -math.inf

    def _check_jump(self, remote: float) -> None:
        if remote + 1.0 < self._last_remote:
            self.reset()
        self._last_remote = max(self._last_remote, remote)

    def add_round_trip(self, local_sent: float, local_received: float, remote: float) -> None:
        """One answered ``TIMESYNC``: local send / receive times and the autopilot's time (s)."""
        self._check_jump(remote)
        self._pairs.append((0.5 * (local_sent + local_received), remote, local_received - local_sent))
        best = sorted(self._pairs, key=lambda p: p[2])[: max(2, len(self._pairs) // 2)]
        local = np.array([p[0] for p in best])
        rem = np.array([p[1] for p in best])
        if len(best) >= 3 and np.ptp(local) > 1.0:
            self._rate, intercept = np.polyfit(local, rem, 1)
            self._offset = float(intercept)
        else:
            self._rate = 1.0
            self._offset = float(np.mean(rem - local))

    def observe(self, local_arrival: float, remote: float) -> None:
        """A message stamped ``remote`` (s) arrived at ``local_arrival``: seeds the offset before any round trip."""
        self._check_jump(remote)
        if self._offset is None:
            self._offset = remote - local_arrival

    def to_local(self, remote: float) -> float:
        """The runtime time (s) of the autopilot time ``remote`` (s)."""
        if self._offset is None:
            raise RuntimeError("ClockSync: no time reference yet")
        return (remote - self._offset) / self._rate

    def to_remote(self, local: float) -> float:
        """The autopilot time (s) of the runtime time ``local`` (s)."""
        if self._offset is None:
            raise RuntimeError("ClockSync: no time reference yet")
        return self._offset + self._rate * local
