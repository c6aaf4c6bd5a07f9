"""Small typed messages shared by the parts of merrow.

Every part speaks these dataclasses at its public face: the simulator (or a real
vehicle interface) produces the sensor messages, estimation turns them into a
:class:`VehicleState`, the motion layer produces a :class:`Trajectory` that the
controller samples into :class:`ReferenceSample` values. Frames and units follow
:mod:`merrow.frames` (NED world, FRD body, SI units, radians); every message
carries the time ``t`` in seconds of the clock that produced it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from merrow import checks
from merrow.frames import OPTICAL_TO_MOUNT, FloatArray, Pose


def _zeros(n: int) -> FloatArray:
    return np.zeros(n)


@dataclass(frozen=True)
class Bounds:
    """An axis-aligned box in NED (m).

    Attributes:
        min: Lowest corner ``[x, y, z]``.
        max: Highest corner ``[x, y, z]``; every component must exceed ``min``.
    """

    min: tuple[float, float, float]
    max: tuple[float, float, float]

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.length(self, "min", 3)
        checks.length(self, "max", 3)
        if any(lo >= hi for lo, hi in zip(self.min, self.max, strict=True)):
            raise ValueError(
                f"min, max: expected min < max on every axis, got min={list(self.min)} max={list(self.max)}"
            )

    def contains(self, point: Any, margin: float = 0.0) -> bool:
        """True when ``point`` lies inside the box shrunk by ``margin``."""
        p = np.asarray(point, dtype=float)
        return bool(np.all(p >= np.asarray(self.min) + margin) and np.all(p <= np.asarray(self.max) - margin))


@dataclass(frozen=True)
class PoseSettings:
    """A pose as written in a settings file: position in NED and ZYX Euler angles in degrees.

    Attributes:
        position: ``[x, y, z]`` (m).
        rpy_deg: ``[roll, pitch, yaw]`` (degrees, ZYX order).
    """

    position: tuple[float, float, float]
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.length(self, "position", 3)
        checks.length(self, "rpy_deg", 3)

    @property
    def pose(self) -> Pose:
        """The same pose with its angles in radians."""
        return Pose(np.asarray(self.position, dtype=float), np.radians(self.rpy_deg))


@dataclass
class VehicleState:
    """Full rigid-body state.

    Attributes:
        t: Time (s).
        eta: Pose ``[x, y, z, roll, pitch, yaw]`` in NED (m, rad).
        nu: Body velocity ``[u, v, w, p, q, r]`` in FRD (m/s, rad/s).
        current_ned: Water current at the vehicle, NED (m/s): the truth in the
            simulator, the estimate when the state comes from an estimator.
        position_covariance: Covariance (3 x 3, m^2, NED) of ``eta[:3]`` when the
            state is an estimate that has one; None for the truth or an estimate without.
    """

    t: float = 0.0
    eta: FloatArray = field(default_factory=lambda: _zeros(6))
    nu: FloatArray = field(default_factory=lambda: _zeros(6))
    current_ned: FloatArray = field(default_factory=lambda: _zeros(3))
    position_covariance: FloatArray | None = None

    @property
    def position_std(self) -> float:
        """Standard deviation (m) of the position along its worst axis: 0 without a covariance."""
        if self.position_covariance is None:
            return 0.0
        return float(np.sqrt(max(0.0, float(np.linalg.eigvalsh(self.position_covariance)[-1]))))

    @property
    def pose(self) -> Pose:
        """The pose part as a :class:`Pose`."""
        return Pose.from_eta(self.eta)


@dataclass(frozen=True)
class ReferenceSample:
    """The reference of a trajectory at one time, in 4 DOF (x, y, z, yaw).

    Attributes:
        t: Time (s) on the trajectory's clock.
        position: ``[x, y, z]`` NED (m) and ``yaw`` (rad) stacked: shape (4,).
        velocity: Time derivative of ``position`` in the world frame, shape (4,).
        acceleration: Second derivative, shape (4,).
    """

    t: float
    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray


@runtime_checkable
class Trajectory(Protocol):
    """A time-parameterised reference the controller can follow."""

    @property
    def start_time(self) -> float:
        """Time (s) at which the trajectory starts."""
        ...

    @property
    def duration(self) -> float:
        """Length of the trajectory (s); after it the last sample holds."""
        ...

    def sample(self, t: float) -> ReferenceSample:
        """Reference at time ``t`` (clamped to the trajectory's span)."""
        ...


@runtime_checkable
class Controller(Protocol):
    """Turns a state estimate and a reference into thruster forces.

    Implementations (the PD law for tests, the MPC) are built from config in
    ``__init__`` and stepped at their own rate by the simulator or the vehicle loop.
    """

    def step(self, t: float, state: VehicleState, reference: ReferenceSample) -> FloatArray:
        """Thruster forces (N), one per thruster and within its limits, for time ``t``."""
        ...


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a depth camera (pixels).

    Attributes:
        width: Image width (px).
        height: Image height (px).
        fx: Focal length along x (px).
        fy: Focal length along y (px).
        cx: Principal point x (px).
        cy: Principal point y (px).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def horizontal_fov(self) -> float:
        """Horizontal field of view (rad) of the image's full width."""
        return float(2.0 * np.arctan(0.5 * self.width / self.fx))

    @property
    def vertical_fov(self) -> float:
        """Vertical field of view (rad) of the image's full height."""
        return float(2.0 * np.arctan(0.5 * self.height / self.fy))

    @classmethod
    def from_fov(cls, width: int, height: int, horizontal_fov: float) -> CameraIntrinsics:
        """Square-pixel intrinsics from the horizontal field of view (rad)."""
        fx = 0.5 * width / np.tan(0.5 * horizontal_fov)
        return cls(width, height, fx, fx, 0.5 * (width - 1), 0.5 * (height - 1))

    def ray_directions(self) -> FloatArray:
        """Unit ray directions (H*W, 3) in the optical frame, row-major pixel order."""
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        d = np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u, dtype=float)], axis=-1)
        d = d.reshape(-1, 3)
        return d / np.linalg.norm(d, axis=1, keepdims=True)


@dataclass(frozen=True)
class StereoPair:
    """One rectified stereo pair.

    Attributes:
        t: Capture time (s).
        left: Left grey image (H, W) uint8.
        right: Right grey image (H, W) uint8.
    """

    t: float
    left: NDArray[np.uint8]
    right: NDArray[np.uint8]


@dataclass(frozen=True)
class DepthFrame:
    """A stereo depth image.

    Attributes:
        t: Capture time (s).
        camera_pose: Pose of the camera mount in the world (x axis = viewing direction).
        intrinsics: Pinhole model of the image.
        depth: (H, W) depth along the optical axis (m). ``+inf`` where the ray returned
            nothing within range: no structure along it up to ``max_range`` (a mapper may
            clear that ray); ``nan`` where the pixel is invalid (too close, no stereo
            match: nothing is known along it, it never clears).
        max_range: Range (m) up to which a pixel without a return (``+inf``) is known to
            be free of structure: the sensor's range, limited by the water's visibility.
        mount: The camera's pose in the body frame at capture, as a tilt mount reports
            it; None for a fixed camera (its consumer knows the mount).
    """

    t: float
    camera_pose: Pose
    intrinsics: CameraIntrinsics
    depth: FloatArray
    max_range: float
    mount: Pose | None = None

    def mount_or(self, fixed: Pose) -> Pose:
        """The camera's pose in the body frame at capture: the reported ``mount``, else ``fixed``."""
        return fixed if self.mount is None else self.mount

    def points_world(self) -> FloatArray:
        """Pixels with a return (finite depth) back-projected to world points (N, 3), NED."""
        k = self.intrinsics
        u, v = np.meshgrid(np.arange(k.width), np.arange(k.height))
        z = self.depth
        valid = np.isfinite(z)
        optical = np.stack([(u[valid] - k.cx) / k.fx * z[valid], (v[valid] - k.cy) / k.fy * z[valid], z[valid]], axis=1)
        return self.camera_pose.transform_points(optical @ OPTICAL_TO_MOUNT.T)


@dataclass(frozen=True)
class ImuSample:
    """An IMU reading in the body frame (FRD).

    Attributes:
        t: Time (s).
        angular_velocity: Gyro rates ``[p, q, r]`` (rad/s).
        specific_force: Accelerometer ``a - g`` in body axes (m/s^2); at rest, level,
            it reads ``[0, 0, -9.81]`` (the reaction to gravity points up, -z in FRD).
    """

    t: float
    angular_velocity: FloatArray
    specific_force: FloatArray


@dataclass(frozen=True)
class VisualOdometrySample:
    """Relative motion between two stereo keyframes.

    Attributes:
        t: Time of the current keyframe (s).
        t_previous: Time of the previous keyframe (s).
        delta: Pose of the current body frame expressed in the previous body frame.
        covariance: 6x6 covariance of ``[dx, dy, dz, droll, dpitch, dyaw]``.
        valid: False when tracking failed (too close, empty view); ``delta`` is then
            meaningless.
    """

    t: float
    t_previous: float
    delta: Pose
    covariance: FloatArray
    valid: bool = True


@dataclass(frozen=True)
class PressureDepthSample:
    """A pressure-sensor depth reading.

    Attributes:
        t: Time (s).
        depth: Depth of the sensor (m, positive down).
        variance: Measurement variance (m^2).
    """

    t: float
    depth: float
    variance: float


@dataclass(frozen=True)
class AttitudeSample:
    """An attitude and heading reference (AHRS) reading.

    Attributes:
        t: Time (s).
        rpy: ZYX Euler angles ``[roll, pitch, yaw]`` of the body (FRD) in NED (rad);
            roll and pitch from gravity, yaw from the compass.
        covariance: 3x3 covariance of the per-sample (white) error (rad^2); a heading
            bias that stays constant is not part of it.
    """

    t: float
    rpy: FloatArray
    covariance: FloatArray


@dataclass(frozen=True)
class CollisionEvent:
    """Contact between the vehicle and the scene reported by the simulator.

    Attributes:
        t: Time of the first contact (s).
        position: Vehicle position at contact, NED (m).
        penetration: Depth of penetration (m), > 0.
        what: Name of the structure (or ``"seabed"``) that was hit.
    """

    t: float
    position: FloatArray
    penetration: float
    what: str


@runtime_checkable
class Estimator(Protocol):
    """Turns sensor messages (and the commanded wrench) into a state estimate.

    The simulator (or the vehicle loop) calls :meth:`process` for every sensor
    message in time order, :meth:`control_input` whenever the commanded wrench
    changes, and :meth:`estimate` when the controller needs a state.
    """

    def process(
        self, message: ImuSample | VisualOdometrySample | PressureDepthSample | AttitudeSample | DepthFrame
    ) -> None:
        """Take one sensor message into account (its own ``t`` says when it was taken)."""
        ...

    def control_input(self, t: float, wrench: FloatArray) -> None:
        """The body wrench ``[X, Y, Z, K, M, N]`` (N, N m) commanded from time ``t`` (s) on."""
        ...

    def estimate(self, t: float) -> VehicleState:
        """The state estimate at time ``t`` (s), NED / FRD as :class:`VehicleState`."""
        ...
