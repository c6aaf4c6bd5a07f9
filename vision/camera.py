"""Geometry of a rectified stereo camera: intrinsics, baseline, mount, and frame changes.

Conventions (see :mod:`merrow.frames`):

* The camera's *optical* frame has z along the viewing direction, x right and y down
  in the image. Its *mount* frame (the pose the rest of merrow uses, e.g.
  :attr:`merrow.types.DepthFrame.camera_pose`) has x along the viewing direction,
  y to the right (starboard for a forward camera) and z down:
  ``v_mount = OPTICAL_TO_MOUNT @ v_optical``.
* The pair is rectified: both images share the intrinsics and the orientation; the
  right camera sits ``baseline`` metres along the left camera's optical x axis (to
  the right), so a point at optical depth ``z`` has the disparity
  ``d = u_left - u_right = fx * baseline / z`` pixels, on the same image row.
* The left camera is the reference: depth images and visual odometry are given for
  the left camera; its mount pose in the body frame (FRD) is ``mount``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from merrow import checks
from merrow.frames import OPTICAL_TO_MOUNT, FloatArray, Pose
from merrow.types import CameraIntrinsics, PoseSettings


@dataclass(frozen=True, kw_only=True)
class StereoCameraSettings:
    """A rectified stereo camera.

    Attributes:
        width: Image width (px), at least 16.
        height: Image height (px), at least 16.
        horizontal_fov_deg: Horizontal field of view (degrees), in (0, 170); square
            pixels, principal point at the image centre.
        baseline: Distance between the two optical centres (m), > 0; the right camera
            is to the right of the left one.
        mount: Left camera pose in the body frame, FRD (its x axis is the viewing direction).
        focal_px: Focal length of the rectified images (px, square pixels) when known
            from a calibration; None derives it from ``horizontal_fov_deg``.
        principal_point: ``(cx, cy)`` of the rectified images (px) from a calibration;
            None puts it at the image centre.
    """

    width: int = 320
    height: int = 240
    horizontal_fov_deg: float = 70.0
    baseline: float = 0.15
    mount: PoseSettings = field(default_factory=lambda: PoseSettings(position=(0.2, 0.0, 0.0)))
    focal_px: float | None = None
    principal_point: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.in_range(self, "width", 16)
        checks.in_range(self, "height", 16)
        checks.in_range(self, "horizontal_fov_deg", 0.0, 170.0, low_open=True, high_open=True)
        checks.positive(self, "baseline", "focal_px")
        checks.length(self, "principal_point", 2)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Pinhole intrinsics shared by both rectified images."""
        k = CameraIntrinsics.from_fov(self.width, self.height, math.radians(self.horizontal_fov_deg))
        fx = k.fx if self.focal_px is None else float(self.focal_px)
        cx, cy = (k.cx, k.cy) if self.principal_point is None else self.principal_point
        return CameraIntrinsics(self.width, self.height, fx, fx, float(cx), float(cy))

    @property
    def mount_pose(self) -> Pose:
        """Left camera mount pose in the body frame (FRD)."""
        return self.mount.pose

    @property
    def focal_baseline(self) -> float:
        """``fx * baseline`` (px m): disparity (px) times depth (m)."""
        return self.intrinsics.fx * self.baseline


def camera_matrix(intrinsics: CameraIntrinsics) -> FloatArray:
    """The 3x3 pinhole matrix ``K`` of the intrinsics."""
    k = intrinsics
    return np.array([[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]])


def optical_in_body(mount: Pose) -> FloatArray:
    """4x4 transform of the left camera's optical frame into the body frame."""
    out = mount.matrix()
    out[:3, :3] = out[:3, :3] @ OPTICAL_TO_MOUNT
    return out


def right_camera_pose(left_mount_pose_world: Pose, baseline: float) -> Pose:
    """World pose of the right camera's mount for the left camera's mount pose (world, NED).

    The right camera is ``baseline`` along the optical x axis, which is the mount's y axis.
    """
    offset = left_mount_pose_world.rotation @ np.array([0.0, baseline, 0.0])
    return Pose(left_mount_pose_world.position + offset, left_mount_pose_world.rpy)
