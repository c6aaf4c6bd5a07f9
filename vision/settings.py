"""Settings of the stereo front end (matcher and visual odometry), apart from OpenCV.

They are read with a scenario or a vehicle's configuration, where OpenCV (the
``vision`` extra) need not be installed; :mod:`merrow.vision.depth` and
:mod:`merrow.vision.odometry` use them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from merrow import checks

SGBM_MODES = ("sgbm", "hh", "sgbm_3way", "hh4")
"""OpenCV's StereoSGBM modes by name."""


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
        open_water_px: A pixel without texture that lies at least this far (px) from
            every matched pixel is open water: its depth is ``+inf`` (no return: nothing
            seen along its ray, which the map clears up to its ``clearing_range``)
            rather than ``nan`` (no information). Blank patches of a surface lie between
            matched pixels and stay ``nan``. 0 reports no open water.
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
    open_water_px: int = 16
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
        checks.one_of(self, "mode", list(SGBM_MODES))
        checks.non_negative(self, "min_depth", "min_texture", "open_water_px")
        checks.require(
            self.min_depth < self.max_depth,
            "min_depth",
            f"expected min_depth < max_depth, got {self.min_depth} and {self.max_depth}",
        )


@dataclass(frozen=True, kw_only=True)
class StereoVoSettings:
    """Stereo visual odometry.

    Attributes:
        max_features: Corners detected per left image, >= 8.
        quality_level: Shi-Tomasi quality relative to the best corner, in (0, 1).
        min_feature_distance: Smallest distance between corners (px), > 0.
        feature_block_size: Shi-Tomasi averaging block (px), >= 3.
        klt_window: Lucas-Kanade window side (px), odd, >= 5.
        klt_levels: Lucas-Kanade pyramid levels above the image, >= 0.
        forward_backward_px: Largest forward-backward tracking error kept (px), > 0.
        stereo_row_px: Largest row offset of a left-right match (px, the pair is rectified), > 0.
        sgbm_agreement_px: Largest difference between the KLT and the SGBM disparity (px), > 0.
        min_depth: Closest 3D point used (m).
        max_depth: Farthest 3D point used (m), above ``min_depth``; far points carry
            little translation information.
        ransac_threshold_px: RANSAC inlier reprojection threshold (px), > 0.
        ransac_iterations: RANSAC iterations, >= 10.
        ransac_confidence: RANSAC confidence, in (0, 1).
        min_stereo_points: Fewest corners with stereo depth for a usable pair, >= 6.
        min_inliers: Fewest PnP inliers for a valid sample, >= 6.
        pixel_std: Tracking noise of a corner position (px), > 0: the noise model of the
            weighted refinement and of the covariance.
        disparity_std: Noise of a stereo disparity (px), > 0.
        refine_iterations: Weighted Gauss-Newton steps after RANSAC, >= 1.
        max_translation: Largest translation between keyframes accepted (m), > 0.
        max_rotation_deg: Largest rotation between keyframes accepted (degrees), > 0.
    """

    max_features: int = 300
    quality_level: float = 0.01
    min_feature_distance: float = 8.0
    feature_block_size: int = 5
    klt_window: int = 15
    klt_levels: int = 2
    forward_backward_px: float = 0.5
    stereo_row_px: float = 0.7
    sgbm_agreement_px: float = 1.0
    min_depth: float = 0.5
    max_depth: float = 12.0
    ransac_threshold_px: float = 1.5
    ransac_iterations: int = 200
    ransac_confidence: float = 0.999
    min_stereo_points: int = 20
    min_inliers: int = 15
    pixel_std: float = 0.1
    disparity_std: float = 0.15
    refine_iterations: int = 3
    max_translation: float = 1.0
    max_rotation_deg: float = 20.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.in_range(self, "max_features", 8)
        checks.in_range(self, "quality_level", 0.0, 1.0, low_open=True, high_open=True)
        checks.positive(
            self,
            "min_feature_distance",
            "forward_backward_px",
            "stereo_row_px",
            "sgbm_agreement_px",
            "ransac_threshold_px",
            "pixel_std",
            "disparity_std",
            "max_translation",
            "max_rotation_deg",
        )
        checks.in_range(self, "feature_block_size", 3)
        checks.require(
            self.klt_window % 2 == 1 and self.klt_window >= 5,
            "klt_window",
            f"expected an odd number >= 5, got {self.klt_window}",
        )
        checks.in_range(self, "klt_levels", 0, 8)
        checks.non_negative(self, "min_depth")
        checks.require(
            self.min_depth < self.max_depth,
            "min_depth",
            f"expected min_depth < max_depth, got {self.min_depth} and {self.max_depth}",
        )
        checks.in_range(self, "ransac_iterations", 10)
        checks.in_range(self, "ransac_confidence", 0.0, 1.0, low_open=True, high_open=True)
        checks.in_range(self, "min_stereo_points", 6)
        checks.in_range(self, "min_inliers", 6)
        checks.in_range(self, "refine_iterations", 1, 20)
