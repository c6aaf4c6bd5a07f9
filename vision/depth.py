"""Stereo depth by OpenCV's semi-global block matching (StereoSGBM) on a rectified pair.

The disparity ``d`` (px) of a left pixel becomes the depth ``z = fx * baseline / d``
along the optical axis; its standard deviation follows from a disparity error of
``disparity_std`` pixels: ``sigma_z = z^2 / (fx * baseline) * disparity_std``. Pixels
without a match, without texture (``min_texture``), outside ``[min_depth, max_depth]``
or in the left band the matcher cannot search (the first ``min_disparity +
num_disparities`` columns) are ``nan``, except open water: a textureless pixel far
from every match (``open_water_px``) has no return, ``+inf``.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from merrow.frames import FloatArray, Pose
from merrow.types import DepthFrame
from merrow.vision.camera import StereoCameraSettings
from merrow.vision.settings import SgbmSettings

_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
}


class StereoDepth:
    """Depth images from rectified grey pairs with OpenCV's StereoSGBM.

    Attributes:
        camera: The stereo camera geometry.
        settings: Matcher and uncertainty settings.
    """

    def __init__(self, camera: StereoCameraSettings, settings: SgbmSettings | None = None) -> None:
        """Build the matcher.

        Args:
            camera: The stereo camera geometry (intrinsics and baseline).
            settings: Matcher settings; defaults when None.
        """
        self.camera = camera
        self.settings = settings if settings is not None else SgbmSettings()
        s = self.settings
        area = s.block_size * s.block_size
        self._matcher = cv2.StereoSGBM.create(
            minDisparity=s.min_disparity,
            numDisparities=s.num_disparities,
            blockSize=s.block_size,
            P1=s.p1_per_pixel * area,
            P2=s.p2_per_pixel * area,
            disp12MaxDiff=s.disp12_max_diff,
            preFilterCap=s.pre_filter_cap,
            uniquenessRatio=s.uniqueness_ratio,
            speckleWindowSize=s.speckle_window,
            speckleRange=s.speckle_range,
            mode=_MODES[s.mode],
        )
        self.intrinsics = camera.intrinsics
        self._focal_baseline = camera.focal_baseline

    def disparity(self, left: NDArray[np.uint8], right: NDArray[np.uint8]) -> FloatArray:
        """Disparity image (H, W) in pixels of the left image; ``nan`` where there is no match."""
        return self._disparity(left, right)[0]

    def _disparity(self, left: NDArray[np.uint8], right: NDArray[np.uint8]) -> tuple[FloatArray, NDArray[np.bool_]]:
        """The disparity and the mask of pixels without texture (``min_texture``)."""
        _check_pair(left, right, self.camera)
        raw = self._matcher.compute(left, right)  # int16, 16 x disparity
        disparity = raw.astype(np.float64) / 16.0
        s = self.settings
        disparity[raw < (s.min_disparity * 16 + 1)] = np.nan
        disparity[:, : s.min_disparity + s.num_disparities] = np.nan  # not searched
        textureless = np.zeros(disparity.shape, dtype=bool)
        if s.min_texture > 0:
            textureless = _local_std(left, s.texture_window) < s.min_texture
            disparity[textureless] = np.nan
        if s.refine_iterations:
            disparity = self._refine(left, right, disparity)
        return disparity, textureless

    def _refine(self, left: NDArray[np.uint8], right: NDArray[np.uint8], disparity: FloatArray) -> FloatArray:
        """Sub-pixel refinement: Gauss-Newton on ``sum_w (L(x) - R(x - d))^2`` per pixel, d constant in the window.

        One step: warp the right image and its x-gradient by the disparity, then
        ``delta = -sum_w(g e) / sum_w(g^2)`` with ``e = L - R_warped``; steps are
        limited to half a pixel and skipped where the window has no x-gradient.
        """
        s = self.settings
        h, w = disparity.shape
        lf = left.astype(np.float32)
        rf = right.astype(np.float32)
        gx = np.asarray(cv2.Sobel(rf, cv2.CV_32F, 1, 0, ksize=3), np.float32) / np.float32(8.0)
        valid = np.isfinite(disparity)
        d = np.where(valid, disparity, 0.0).astype(np.float32)
        xs = np.tile(np.arange(w, dtype=np.float32), (h, 1))
        ys = np.tile(np.arange(h, dtype=np.float32)[:, None], (1, w))
        window = (s.refine_window, s.refine_window)
        for _ in range(s.refine_iterations):
            map_x = xs - d
            warped = cv2.remap(rf, map_x, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            grad = cv2.remap(gx, map_x, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            error = lf - warped
            num = cv2.boxFilter(grad * error, -1, window, normalize=False)
            den = cv2.boxFilter(grad * grad, -1, window, normalize=False)
            # Warped right ~ R(x - d) - g * delta: the step that cancels the residual.
            step = np.where(den > 1.0, -num / np.maximum(den, 1.0), 0.0)
            d = d + np.clip(step, -0.5, 0.5).astype(np.float32)
        out = d.astype(np.float64)
        out[~valid] = np.nan
        return out

    def depth_from_disparity(self, disparity: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(depth, std)`` images (m) of a disparity image; ``nan`` outside the depth range."""
        s = self.settings
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = self._focal_baseline / disparity
        depth[~((depth >= s.min_depth) & (depth <= s.max_depth))] = np.nan
        std = depth * depth / self._focal_baseline * s.disparity_std
        return depth, std

    def compute(
        self, t: float, left: NDArray[np.uint8], right: NDArray[np.uint8], camera_pose: Pose | None = None
    ) -> tuple[DepthFrame, FloatArray, FloatArray]:
        """Depth of a rectified pair.

        Args:
            t: Capture time (s).
            left: Left grey image (H, W) uint8.
            right: Right grey image (H, W) uint8.
            camera_pose: World pose of the left camera mount (NED) for the frame; the
                identity when None (a vehicle without a pose yet).

        Returns:
            ``(frame, std, disparity)``: the depth frame (``max_range`` is ``max_depth``),
            the per-pixel depth standard deviation (m) and the disparity (px), (H, W) each.
        """
        disparity, textureless = self._disparity(left, right)
        depth, std = self.depth_from_disparity(disparity)
        s = self.settings
        if s.open_water_px > 0 and textureless.any():
            unmatched = np.where(np.isfinite(disparity), 0, 255).astype(np.uint8)
            gap = cv2.distanceTransform(unmatched, cv2.DIST_L2, 3)  # px to the nearest matched pixel
            water = textureless & (gap >= s.open_water_px)
            water[:, : s.min_disparity + s.num_disparities] = False  # not searched: unknown
            edge = s.texture_window // 2 + 1  # the texture measure runs off the image there
            water[:edge], water[-edge:], water[:, -edge:] = False, False, False
            depth[water] = np.inf
        frame = DepthFrame(
            t=float(t),
            camera_pose=camera_pose if camera_pose is not None else Pose(),
            intrinsics=self.intrinsics,
            depth=depth,
            max_range=self.settings.max_depth,
        )
        return frame, std, disparity


def _local_std(image: NDArray[np.uint8], size: int) -> FloatArray:
    """Standard deviation of the image in the ``size`` x ``size`` block around each pixel."""
    f = image.astype(np.float32)
    mean = cv2.boxFilter(f, -1, (size, size))
    mean_sq = cv2.boxFilter(f * f, -1, (size, size))
    return np.sqrt(np.maximum(mean_sq - mean * mean, 0.0)).astype(np.float64)


def _check_pair(left: NDArray[np.uint8], right: NDArray[np.uint8], camera: StereoCameraSettings) -> None:
    shape = (camera.height, camera.width)
    for name, image in (("left", left), ("right", right)):
        if image.shape != shape or image.dtype != np.uint8:
            raise ValueError(f"{name}: expected a grey uint8 image of shape {shape}, got {image.dtype} {image.shape}")
