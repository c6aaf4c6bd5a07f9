"""Simulated stereo depth camera: a pinhole image ray cast against the scene.

Each pixel's ray is cast from the camera centre with Embree; the depth is the hit
distance projected on the optical axis (what a stereo camera reports), with Gaussian
noise of standard deviation ``depth_noise_coeff * z^2`` (stereo disparity error grows
with the square of depth).

Pixels follow the :class:`~merrow.types.DepthFrame` convention: ``+inf`` where the ray
returned nothing it could see (no structure within ``max_range`` along the optical axis,
nor within the water's visibility along the ray), ``nan`` where there is no measurement
(a surface closer than ``min_range``). The frame's ``max_range`` is the camera's range
limited by the visibility, so a ``+inf`` pixel says "nothing along this ray up to
``frame.max_range``".
"""

from __future__ import annotations

import math

import numpy as np

from merrow.frames import OPTICAL_TO_MOUNT, FloatArray, Pose
from merrow.sim.scene import Scene
from merrow.sim.sensor_settings import DepthCameraSettings
from merrow.types import CameraIntrinsics, DepthFrame


class DepthCamera:
    """A depth camera on the vehicle, on a tilt servo when its settings give one.

    :meth:`command_pitch` sets the pitch the servo turns to, at its slew rate; each
    frame carries the mount at capture (as a real mount reports its angle), so the map
    is built from where the camera looked.

    Attributes:
        config: The camera settings.
        intrinsics: Pinhole model (square pixels, principal point at the image centre).
        mount: Camera pose in the body frame (FRD) now; its x axis is the viewing direction.
        rest: The mount at rest (``config.mount``).
        pitch_limits: Lowest and highest camera pitch in the body frame (rad).
        scene: The scene the rays are cast against.
    """

    def __init__(
        self, config: DepthCameraSettings, scene: Scene, seed: int, *, visibility: float | None = None
    ) -> None:
        """Set up the camera.

        Args:
            config: Resolution, field of view, ranges, noise and mount.
            scene: The scene to image.
            seed: Seed of the depth noise.
            visibility: Distance along a ray (m) beyond which nothing is seen in the water
                (``Water.visibility``); None for clear water.
        """
        if visibility is not None and not (math.isfinite(visibility) and visibility > 0.0):
            raise ValueError(f"visibility: expected None or a distance > 0 (m), got {visibility!r}")
        self.config = config
        self.visibility = visibility
        self.max_range = config.max_range if visibility is None else min(config.max_range, float(visibility))
        """What a frame's ``max_range`` says: no return means nothing up to this range (m)."""
        self.scene = scene
        self.intrinsics = CameraIntrinsics.from_fov(
            config.width, config.height, math.radians(config.horizontal_fov_deg)
        )
        self.rest = config.mount.pose
        self.mount = self.rest
        tilt = config.tilt
        pitch = float(self.rest.rpy[1])
        self.pitch_limits = tilt.pitch_limits if tilt else (pitch, pitch)
        self._slew_rate = math.radians(tilt.rate_deg_s) if tilt else 0.0
        self._pitch_target = pitch
        self._slewed_at: float | None = None
        self._rng = np.random.default_rng(seed)
        optical = self.intrinsics.ray_directions()  # (H*W, 3) unit, optical frame
        self._cos_axis: FloatArray = optical[:, 2].copy()  # depth = range * cos(angle to axis)
        self._rays_mount: FloatArray = optical @ OPTICAL_TO_MOUNT.T
        # The same rays as columns: R @ (3, N) is several times faster than (N, 3) @ R^T.
        self._rays_mount_columns: FloatArray = np.ascontiguousarray(self._rays_mount.T)
        # Longest ray that can still have a depth within max_range (image corners).
        self._ray_limit: FloatArray = config.max_range / self._cos_axis
        if visibility is not None:
            self._ray_limit = np.minimum(self._ray_limit, float(visibility))
        self._mount_matrix = self.mount.matrix()

    @property
    def pitch(self) -> float:
        """The camera's pitch in the body frame now (rad, positive looks up)."""
        return float(self.mount.rpy[1])

    def command_pitch(self, pitch: float) -> None:
        """Turn the tilt servo towards camera pitch ``pitch`` (rad, body frame; clipped to the limits)."""
        low, high = self.pitch_limits
        self._pitch_target = min(max(float(pitch), low), high)

    def slew(self, t: float) -> None:
        """Move the servo from its last update to time ``t`` (s) at its slew rate."""
        elapsed = 0.0 if self._slewed_at is None else max(0.0, t - self._slewed_at)
        self._slewed_at = t
        now = self.pitch
        step = min(abs(self._pitch_target - now), self._slew_rate * elapsed)
        if step <= 0.0:
            return
        rpy = self.mount.rpy.copy()
        rpy[1] = now + math.copysign(step, self._pitch_target - now)
        self.mount = Pose(self.mount.position, rpy)
        self._mount_matrix = self.mount.matrix()

    def camera_pose(self, body_pose: Pose) -> Pose:
        """World pose of the camera mount for a vehicle pose (NED)."""
        return _pose(body_pose.matrix() @ self._mount_matrix)

    def true_depth(self, body_pose: Pose) -> FloatArray:
        """Noise-free depth image (H, W) along the optical axis (m): ``inf`` no return, ``nan`` too close."""
        world = body_pose.matrix() @ self._mount_matrix
        return self._depth(world)

    def _depth(self, world: FloatArray) -> FloatArray:
        rotation, centre = world[:3, :3], world[:3, 3]
        # (N, 3) view of the (3, N) product; the scene casts rays from any memory layout.
        directions = (rotation @ self._rays_mount_columns).astype(np.float32).T
        depth = self.scene.raycast_from(centre, directions, self._ray_limit)  # nan: no hit within the limit
        depth *= self._cos_axis
        too_close = depth < self.config.min_range  # a surface there, but no measurement: never clears
        depth[np.isnan(depth) | (depth > self.config.max_range)] = np.inf
        depth[too_close] = np.nan
        return depth.reshape(self.intrinsics.height, self.intrinsics.width)

    def capture(self, t: float, body_pose: Pose) -> DepthFrame:
        """Take one depth image.

        Args:
            t: Capture time (s).
            body_pose: Vehicle pose (body FRD in NED).

        Returns:
            The frame: depth (H, W) along the optical axis (m) with noise
            ``N(0, (depth_noise_coeff * z^2)^2)``; ``+inf`` where nothing was seen within
            range (beyond ``max_range`` or the visibility), ``nan`` where the true depth is
            below ``min_range``; the camera pose in NED; ``max_range`` the range limited by
            the visibility; the mount at capture.
        """
        self.slew(t)
        world = body_pose.matrix() @ self._mount_matrix
        depth = self._depth(world)
        valid = np.isfinite(depth)
        z = depth[valid]
        depth[valid] = z + self._rng.standard_normal(z.shape) * (self.config.depth_noise_coeff * z * z)
        return DepthFrame(
            t=float(t),
            camera_pose=_pose(world),
            intrinsics=self.intrinsics,
            depth=depth,
            max_range=self.max_range,
            mount=self.mount,
        )


def _pose(matrix: FloatArray) -> Pose:
    """Pose of a 4x4 transform, with the ZYX angles computed in closed form.

    Same angles as :func:`merrow.frames.rpy_from_matrix`, without its per-call scipy
    overhead (a sizeable part of a frame's cost at 5 Hz and 160x120).
    """
    r = matrix[:3, :3]
    sin_pitch = -r[2, 0]
    if abs(sin_pitch) < 1.0 - 1e-9:
        rpy = (math.atan2(r[2, 1], r[2, 2]), math.asin(sin_pitch), math.atan2(r[1, 0], r[0, 0]))
    else:  # looking straight down or up: roll and yaw share one axis, put it all in yaw
        rpy = (0.0, math.copysign(0.5 * math.pi, sin_pitch), math.atan2(-r[0, 1], r[1, 1]))
    return Pose(matrix[:3, 3].copy(), np.array(rpy))
