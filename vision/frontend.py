"""The stereo front end: one rectified pair in, a depth frame and a visual-odometry sample out.

It is the same on a vehicle and in the simulator: the pairs come from the renderer
(:class:`merrow.sim.stereo_render.StereoRenderer`) or from
:mod:`merrow.vision.sources` (a folder of recorded pairs, an MCAP, a camera).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from merrow import checks
from merrow.frames import FloatArray, Pose
from merrow.types import DepthFrame, VisualOdometrySample
from merrow.vision.camera import StereoCameraSettings
from merrow.vision.depth import StereoDepth
from merrow.vision.odometry import StereoVisualOdometry, StereoVoSettings, VoStatus
from merrow.vision.settings import SgbmSettings


@dataclass(frozen=True, kw_only=True)
class StereoFrontEndSettings:
    """The stereo front end.

    Attributes:
        camera: Stereo camera geometry and mount.
        sgbm: Stereo matcher (depth).
        odometry: Visual odometry.
        depth_every: Compute (and return) a depth frame every this many pairs, >= 1;
            the odometry runs on every pair and uses the SGBM disparity when it is there.
    """

    camera: StereoCameraSettings = field(default_factory=StereoCameraSettings)
    sgbm: SgbmSettings = field(default_factory=SgbmSettings)
    odometry: StereoVoSettings = field(default_factory=StereoVoSettings)
    depth_every: int = 1

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.in_range(self, "depth_every", 1)


class StereoFrontEnd:
    """Depth and visual odometry from rectified grey stereo pairs.

    Attributes:
        settings: The front end's settings.
        depth: The SGBM depth stage.
        odometry: The visual-odometry stage.
        last_depth_std: Per-pixel depth standard deviation (m) of the last depth frame, or None.
    """

    def __init__(self, settings: StereoFrontEndSettings | None = None) -> None:
        """Build both stages.

        Args:
            settings: Camera, matcher and odometry settings; defaults when None.
        """
        self.settings = settings if settings is not None else StereoFrontEndSettings()
        self.depth = StereoDepth(self.settings.camera, self.settings.sgbm)
        self.odometry = StereoVisualOdometry(self.settings.camera, self.settings.odometry)
        self.last_depth_std: FloatArray | None = None
        self._count = 0

    @property
    def status(self) -> VoStatus | None:
        """What the last pair gave the odometry (reason of a failure), None before the first."""
        return self.odometry.status

    def process(
        self,
        t: float,
        left: NDArray[np.uint8],
        right: NDArray[np.uint8],
        camera_pose: Pose | None = None,
        mount: Pose | None = None,
    ) -> tuple[DepthFrame | None, VisualOdometrySample | None]:
        """Take one rectified pair.

        Args:
            t: Capture time (s), increasing.
            left: Left grey image (H, W) uint8 (a colour image is converted).
            right: Right grey image (H, W) uint8.
            camera_pose: World pose of the left camera mount (NED) to stamp on the depth
                frame (the estimate, on a vehicle); the identity when None.
            mount: The left camera's mount in the body (FRD) now, for a camera on a tilt
                servo; None is the settings' fixed mount.

        Returns:
            ``(depth frame or None, odometry sample or None)``: no depth frame between
            ``depth_every`` pairs, no odometry sample for the first pair.
        """
        left, right = grey(left), grey(right)
        frame: DepthFrame | None = None
        disparity: FloatArray | None = None
        if self._count % self.settings.depth_every == 0:
            frame, self.last_depth_std, disparity = self.depth.compute(t, left, right, camera_pose)
        self._count += 1
        return frame, self.odometry.process(t, left, right, disparity, mount)


def grey(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """A uint8 grey image of an (H, W) grey or (H, W, 3) BGR image."""
    if image.ndim == 3 and image.shape[2] == 3:
        import cv2

        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
    if image.ndim == 3 and image.shape[2] == 1:
        return np.ascontiguousarray(image[:, :, 0])
    return image
