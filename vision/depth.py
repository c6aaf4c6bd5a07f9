"""Stereo depth by OpenCV's semi-global block matching (StereoSGBM) on a rectified pair.

The disparity ``d`` (px) of a left pixel becomes the depth ``z = fx * baseline / d``
along the optical axis; its standard deviation follows from a disparity error of
``disparity_std`` pixels: ``sigma_z = z^2 / (fx * baseline) * disparity_std``. Pixels
without a match, without texture (``min_texture``), outside ``[min_depth, max_depth]``
or in the left band the matcher cannot search (the first ``min_disparity +
num_disparities`` columns) are ``nan``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from merrow import checks
from merrow.frames import FloatArray, Pose
from merrow.types import DepthFrame
from merrow.vision.camera import StereoCameraSettings

_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
}


@dataclass(frozen=True, kw_only=True)
class SgbmSettings:
    """Semi-global block matching and its depth uncertainty.

    Attributes:
        min_disparity: Smallest disparity searched (px).
        num_disparities: Disparity search range (px), a positive multiple of 16; with
            ``min_disparity = 0`` the closest depth seen is ``fx * baseline / num_disparities``.
        block_size: Matched block side (px), odd, in [1, 11].
        p1_per_pixel: Smoothness penalty for a disparity change of 1 px, per block
            pixel (OpenCV's ``P1 = p1_per_pixel * block_size^2``).
        p2_per_pixel: Penalty for larger disparity changes, per block pixel, above ``p1_per_pixel``.
        uniqueness_ratio: Margin (%) by which the best match must beat the second best.
        speckle_window: Largest connected disparity blob (px) treated as noise and
            removed; 0 disables the filter.
        speckle_range: Disparity variation (px) within one connected blob.
        disp12_max_diff: Largest left-right consistency difference (px); negative disables it.
        pre_filter_cap: Clip of the x-derivative prefilter, in [1, 63].
        mode: ``"sgbm"`` (5 directions), ``"sgbm_3way"`` (faster), ``"hh"`` (8 directions,
            slowest) or ``"hh4"``.
        refine_iterations: Gauss-Newton steps of the sub-pixel refinement (0 keeps
            SGBM's parabola fit, which locks disparities towards whole pixels).
        refine_window: Side of the window (px, odd) over which a refinement step
            least-squares matches the left image to the warped right one.
        min_texture: Smallest standard deviation of the left image in the block around
            a pixel (grey levels) for its disparity to count; blank water and sensor
            noise alone (a few grey levels) otherwise give SGBM random matches.
        texture_window: Side of the block of ``min_texture`` (px), odd, >= 3.
        disparity_std: Standard deviation of a matched disparity (px), > 0.
        min_depth: Closest depth reported (m).
        max_depth: Farthest depth reported (m), above ``min_depth``.
    """

    min_disparity: int = 0
    num_disparities: int = 64
    block_size: int = 7
    p1_per_pixel: int = 16
    p2_per_pixel: int = 128
    uniqueness_ratio: int = 10
    speckle_window: int = 100
    speckle_range: int = 2
    disp12_max_diff: int = 1
    pre_filter_cap: int = 31
    mode: Literal["sgbm", "sgbm_3way", "hh", "hh4"] = "sgbm_3way"
    refine_iterations: int = 1
    refine_window: int = 11
    min_texture: float = 3.0
    texture_window: int = 11
    disparity_std: float = 0.3
    min_depth: float = 0.3
    max_depth: float = 15.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.non_negative(self, "min_disparity", "uniqueness_ratio", "speckle_window", "speckle_range")
        checks.require(
            self.num_disparities > 0 and self.num_disparities % 16 == 0,
            "num_disparities",
            f"expected a positive multiple of 16, got {self.num_disparities}",
        )
        checks.require(
            self.block_size % 2 == 1 and 1 <= self.block_size <= 11,
            "block_size",
            f"expected an odd number in [1, 11], got {self.block_size}",
        )
        checks.positive(self, "p1_per_pixel", "disparity_std", "max_depth")
        checks.require(
            self.p2_per_pixel > self.p1_per_pixel,
            "p2_per_pixel",
            f"expected p2_per_pixel > p1_per_pixel, got {self.p2_per_pixel} and {self.p1_per_pixel}",
        )
        checks.in_range(self, "pre_filter_cap", 1, 63)
        checks.in_range(self, "refine_iterations", 0, 10)
        checks.require(
            self.texture_window % 2 == 1 and self.texture_window >= 3,
            "texture_window",
            f"expected an odd number >= 3, got {self.texture_window}",
        )
        checks.require(
            self.refine_window % 2 == 1 and self.refine_window >= 3,
            "refine_window",
            f"expected an odd number >= 3, got {self.refine_window}",
        )
        checks.one_of(self, "mode", list(_MODES))
        checks.non_negative(self, "min_depth", "min_texture")
        checks.require(
            self.min_depth < self.max_depth,
            "min_depth",
            f"expected min_depth < max_depth, got {self.min_depth} and {self.max_depth}",
        )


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
        _check_pair(left, right, self.camera)
        raw = self._matcher.compute(left, right)  # int16, 16 x disparity
        disparity = raw.astype(np.float64) / 16.0
        s = self.settings
        disparity[raw < (s.min_disparity * 16 + 1)] = np.nan
        disparity[:, : s.min_disparity + s.num_disparities] = np.nan  # not searched
        if s.min_texture > 0:
            disparity[_local_std(left, s.texture_window) < s.min_texture] = np.nan
        if s.refine_iterations:
            disparity = self._refine(left, right, disparity)
        return disparity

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
        disparity = self.disparity(left, right)
        depth, std = self.depth_from_disparity(disparity)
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
