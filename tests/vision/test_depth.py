"""SGBM depth on rendered pairs: a plane at 3 m against the truth, invalid pixels, uncertainty."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merrow.frames import Pose
from merrow.sim.scene import Scene
from merrow.sim.sensor_settings import StereoRenderSettings
from merrow.sim.stereo_render import StereoRenderer
from merrow.vision.camera import StereoCameraSettings
from merrow.vision.depth import StereoDepth
from merrow.vision.settings import SgbmSettings

CAMERA = StereoCameraSettings()

# Measured: RMSE 0.069-0.08 m over 3-5 pairs of the 3 m plane (disparity RMS ~0.28 px);
# the bound leaves 50 % headroom. The predicted std at 3 m is 9 / 34.3 * 0.3 = 0.079 m.
RMSE_BOUND_AT_3M = 0.12


@pytest.mark.slow
def test_sgbm_depth_of_a_plane_at_3m_is_within_the_stated_error(scene: Scene) -> None:
    renderer = StereoRenderer(scene, StereoRenderSettings(), CAMERA, seed=2)
    depth = StereoDepth(CAMERA)
    errors = []
    for k in range(3):
        # Looking north at the wall's face (x = 0) from x = -3 m.
        left, right = renderer.render(Pose([-3.0, -4.0 + 2.3 * k, 5.0 + 0.7 * k], [0.0, 0.0, 0.0]))
        frame, std, disparity = depth.compute(1.0, left, right)
        assert frame.depth.shape == (240, 320) and frame.t == 1.0
        valid = np.isfinite(frame.depth)
        # Everything but the band SGBM cannot search (64 of 320 columns) and the blankest
        # patches (min_texture) has a depth: measured 0.71-0.72.
        assert valid.mean() > 0.6
        assert not valid[:, :64].any()
        errors.append(frame.depth[valid] - 3.0)
        assert np.nanmedian(std) == pytest.approx(9.0 / CAMERA.focal_baseline * 0.3, rel=0.05)
        assert np.array_equal(np.isfinite(disparity), valid)
    e = np.concatenate(errors)
    rmse = math.sqrt(float(np.mean(e**2)))
    assert rmse < RMSE_BOUND_AT_3M
    assert abs(float(np.median(e))) < 0.03  # no bias worth a map cell


def test_sub_pixel_refinement_removes_the_pixel_locking_bias(scene: Scene) -> None:
    renderer = StereoRenderer(scene, StereoRenderSettings(), CAMERA, seed=3)
    left, right = renderer.render(Pose([-3.0, 1.0, 6.0], [0.0, 0.0, 0.0]))
    truth = CAMERA.focal_baseline / 3.0  # 11.43 px: far from a whole or half pixel
    plain = StereoDepth(CAMERA, SgbmSettings(refine_iterations=0)).disparity(left, right)
    refined = StereoDepth(CAMERA).disparity(left, right)
    bias_plain = abs(np.nanmedian(plain) - truth)
    bias_refined = abs(np.nanmedian(refined) - truth)
    assert bias_refined < 0.05
    assert bias_refined < bias_plain


def test_open_water_has_no_depth(scene: Scene) -> None:
    renderer = StereoRenderer(scene, StereoRenderSettings(), CAMERA, seed=2)
    left, right = renderer.render(Pose([-25.0, 0.0, 5.0], [0.0, 0.6, math.pi]))  # away from the wall, up
    frame, _, _ = StereoDepth(CAMERA).compute(0.0, left, right)
    # Pure sensor noise: at most a few speckles survive the uniqueness and speckle filters.
    assert np.isfinite(frame.depth).mean() < 0.01


def test_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="^num_disparities"):
        SgbmSettings(num_disparities=40)
    with pytest.raises(ValueError, match="^block_size"):
        SgbmSettings(block_size=4)
    with pytest.raises(ValueError, match="^mode"):
        SgbmSettings(mode="bm")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^left"):
        StereoDepth(CAMERA).disparity(np.zeros((10, 10), np.uint8), np.zeros((240, 320), np.uint8))
