"""Frames, rotations and the pose type.

Conventions (Fossen / SNAME, REP-105 names with frame suffixes):

* World frame ``map_ned``: x north, y east, z down (depth positive), metres.
* Body frame ``base_link_frd``: x forward, y starboard, z down.
* Pose ``eta = [x, y, z, roll, pitch, yaw]``: position of the body origin in the
  world frame and ZYX Euler angles (yaw about z, then pitch about the new y, then
  roll about the new x), radians.
* Body velocity ``nu = [u, v, w, p, q, r]`` in the body frame.
* ``rotation_matrix(rpy)`` maps body vectors to world vectors: ``v_w = R @ v_b``.
* Camera optical frame (``camera_optical``): z along the viewing direction,
  x right, y down in the image; the camera mount in the body frame is a
  :class:`Pose` whose x axis is the viewing direction.

Viewers (Foxglove, viser, matplotlib 3D) expect z up; convert only at that
boundary with :func:`ned_to_zup`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

FloatArray = NDArray[np.float64]

WORLD_FRAME = "map_ned"
ODOM_FRAME = "odom_ned"
BODY_FRAME = "base_link_frd"
CAMERA_FRAME = "camera_optical"

# Rotation from the camera optical frame (z forward, x right, y down) to a
# mount frame whose x axis looks forward, y starboard, z down.
OPTICAL_TO_MOUNT: FloatArray = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

# NED -> z-up (ENU-like) axis swap used by viewers: (x, y, z) -> (y, x, -z).
_NED_TO_ENU: FloatArray = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

# cos(pitch) below which roll and yaw are no longer separable (scipy's threshold, 1e-7 rad).
_GIMBAL_LOCK = 1e-7


def _angles(values: ArrayLike, name: str) -> list[float]:
    array = np.asarray(values, dtype=float)
    if array.size != 3:
        raise ValueError(f"{name}: expected 3 angles [roll, pitch, yaw] (rad), got shape {array.shape}")
    return array.reshape(3).tolist()


def rotation_matrix(rpy: ArrayLike) -> FloatArray:
    """Body-to-world rotation ``R`` for ZYX Euler angles ``[roll, pitch, yaw]`` (rad).

    ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``, written out in closed form (the same
    matrix as scipy's ``Rotation.from_euler("ZYX", [yaw, pitch, roll])`` to rounding,
    at a small fraction of its per-call cost: this runs inside simulation loops). The
    terms are in the order of the vehicle model's rotation, so both agree bit for bit.
    """
    roll, pitch, yaw = _angles(rpy, "rpy")
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, -sy * cr + cy * sp * sr, sy * sr + cy * cr * sp],
            [sy * cp, cy * cr + sr * sp * sy, -cy * sr + sp * sy * cr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rpy_from_matrix(matrix: ArrayLike) -> FloatArray:
    """ZYX Euler angles ``[roll, pitch, yaw]`` (rad) of a body-to-world rotation.

    Closed form: pitch in ``[-pi/2, pi/2]``, roll and yaw in ``(-pi, pi]``. At gimbal
    lock (pitch within about 1e-7 rad of +-pi/2) roll and yaw turn about the same axis;
    roll is then set to 0 and the whole turn put in yaw, as scipy does.
    """
    r = np.asarray(matrix, dtype=float)
    if r.shape != (3, 3):
        raise ValueError(f"matrix: expected a (3, 3) rotation, got shape {r.shape}")
    (r00, r01, _), (r10, r11, _), (r20, r21, r22) = r.tolist()
    cos_pitch = math.hypot(r00, r10)
    pitch = math.atan2(-r20, cos_pitch)
    if cos_pitch > _GIMBAL_LOCK:
        return np.array([math.atan2(r21, r22), pitch, math.atan2(r10, r00)])
    return np.array([0.0, pitch, math.atan2(-r01, r11)])


def euler_rate_matrix(rpy: ArrayLike) -> FloatArray:
    """``T(Theta)`` with ``d/dt [roll, pitch, yaw] = T @ [p, q, r]`` (singular at pitch +-pi/2)."""
    roll, pitch, _ = np.asarray(rpy, dtype=float)
    sr, cr = np.sin(roll), np.cos(roll)
    cp, tp = np.cos(pitch), np.tan(pitch)
    return np.array([[1.0, sr * tp, cr * tp], [0.0, cr, -sr], [0.0, sr / cp, cr / cp]])


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Wrap angles (rad) to ``[-pi, pi)``."""
    return (np.asarray(angle, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def skew(v: ArrayLike) -> FloatArray:
    """Skew-symmetric matrix ``S(v)`` with ``S(v) @ w == cross(v, w)``."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def ned_to_zup(points: ArrayLike) -> FloatArray:
    """Convert NED points (..., 3) to the z-up frame of viewers (x east, y north, z up)."""
    return np.asarray(points, dtype=float) @ _NED_TO_ENU.T


def ned_rotation_to_zup(matrix: ArrayLike) -> FloatArray:
    """Convert a body(FRD)-to-NED rotation into a body(FLU)-to-z-up rotation for viewers."""
    flip = np.diag([1.0, -1.0, -1.0])  # FRD -> FLU
    return _NED_TO_ENU @ np.asarray(matrix, dtype=float) @ flip


@dataclass(frozen=True)
class Pose:
    """A rigid pose in the NED world frame.

    Attributes:
        position: ``[x, y, z]`` in metres, NED (z is depth, positive down).
        rpy: ZYX Euler angles ``[roll, pitch, yaw]`` in radians.
    """

    position: FloatArray = field(default_factory=lambda: np.zeros(3))
    rpy: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        position = np.asarray(self.position, dtype=float).reshape(3)
        rpy = np.asarray(self.rpy, dtype=float).reshape(3)
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "rpy", rpy)

    @classmethod
    def from_eta(cls, eta: ArrayLike) -> Pose:
        """Pose from ``eta = [x, y, z, roll, pitch, yaw]``."""
        eta = np.asarray(eta, dtype=float)
        return cls(eta[:3], eta[3:6])

    @classmethod
    def from_matrix(cls, matrix: ArrayLike) -> Pose:
        """Pose from a 4x4 homogeneous transform (body to world)."""
        matrix = np.asarray(matrix, dtype=float)
        return cls(matrix[:3, 3], rpy_from_matrix(matrix[:3, :3]))

    @property
    def eta(self) -> FloatArray:
        """``[x, y, z, roll, pitch, yaw]``."""
        return np.concatenate([self.position, self.rpy])

    @property
    def yaw(self) -> float:
        """Heading in radians (0 = north, positive turning to starboard/east)."""
        return float(self.rpy[2])

    @property
    def rotation(self) -> FloatArray:
        """Body-to-world rotation matrix."""
        return rotation_matrix(self.rpy)

    def matrix(self) -> FloatArray:
        """4x4 homogeneous transform (body to world)."""
        out = np.eye(4)
        out[:3, :3] = self.rotation
        out[:3, 3] = self.position
        return out

    def compose(self, other: Pose) -> Pose:
        """``self * other``: ``other`` expressed in this pose's frame, returned in the world."""
        return Pose.from_matrix(self.matrix() @ other.matrix())

    def inverse(self) -> Pose:
        """The inverse transform (world to body)."""
        rot_t = self.rotation.T
        out = np.eye(4)
        out[:3, :3] = rot_t
        out[:3, 3] = -rot_t @ self.position
        return Pose.from_matrix(out)

    def transform_points(self, points: ArrayLike) -> FloatArray:
        """Map points (N, 3) from this pose's frame into the world frame."""
        return np.asarray(points, dtype=float) @ self.rotation.T + self.position

    def quaternion_xyzw(self) -> FloatArray:
        """Orientation as a unit quaternion ``[x, y, z, w]`` (body FRD to NED)."""
        return Rotation.from_matrix(self.rotation).as_quat()
