"""Rendered stereo pairs: disparity of a known plane, view-consistent texture, water, noise."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from merrow.frames import Pose
from merrow.sim.scene import Scene
from merrow.sim.sensor_settings import StereoRenderSettings
from merrow.sim.stereo_render import StereoRenderer, surface_albedo
from merrow.sim.structures import HarbourWall, seabed_mesh, structure_mesh
from merrow.types import Bounds
from merrow.vision.camera import StereoCameraSettings, right_camera_pose

DEPTH = 60.0


@pytest.fixture(scope="module")
def scene() -> Scene:
    # The plane x = 0 facing -x, 400 m x 55 m, far above a seabed at 60 m.
    wall = HarbourWall(position=(0.0, 0.0, DEPTH), yaw_deg=180.0, length=400.0, height=55.0, thickness=2.0)
    bounds = Bounds(min=(-50.0, -50.0, 0.0), max=(0.0, 50.0, DEPTH))
    return Scene({"wall": structure_mesh(wall)}, DEPTH, seabed_mesh(DEPTH, bounds))


def _best_shift(left: np.ndarray, right: np.ndarray, guess: float) -> tuple[float, float]:
    """The disparity d (px, to 0.01) minimising mean (left(x) - right(x - d))^2, and that minimum."""
    h, w = left.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    right32 = right.astype(np.float32)

    def search(candidates: np.ndarray) -> tuple[float, float]:
        cost = []
        for d in candidates:
            warped = cv2.remap(right32, xs - np.float32(d), ys, cv2.INTER_CUBIC)
            cost.append(np.mean((left[:, 40:-5] - warped[:, 40:-5]) ** 2))
        best = int(np.argmin(cost))
        return float(candidates[best]), float(cost[best])

    coarse, _ = search(np.arange(guess - 1.5, guess + 1.5, 0.1))
    return search(np.arange(coarse - 0.1, coarse + 0.1, 0.01))


@pytest.mark.slow
def test_plane_at_known_depth_has_the_stereo_disparity(scene: Scene) -> None:
    camera = StereoCameraSettings()
    renderer = StereoRenderer(scene, StereoRenderSettings(visibility=1000.0), camera)
    for depth in (2.0, 3.0, 5.0):
        pose = Pose([-depth, 1.3, 20.0], [0.0, 0.0, 0.0])
        left = renderer.radiance(pose)
        right = renderer.radiance(right_camera_pose(pose, camera.baseline))
        # A point at depth z appears fx * b / z pixels further left in the right image,
        # on the same row; the search starts a pixel off the answer.
        shift, cost = _best_shift(left, right, round(camera.focal_baseline / depth) + 0.7)
        assert shift == pytest.approx(camera.focal_baseline / depth, abs=0.05)
        # Nothing is left over (no vertical offset): the residual is far below the texture's variance.
        assert cost < 0.01 * np.var(left)


def test_rendered_pair_is_the_noisy_quantised_radiance(scene: Scene) -> None:
    settings = StereoRenderSettings(read_noise=0.01, shot_noise=0.0)
    renderer = StereoRenderer(scene, settings, seed=4)
    pose = Pose([-3.0, 0.0, 20.0], [0.0, 0.0, 0.0])
    left, right = renderer.render(pose)
    assert left.dtype == np.uint8 and left.shape == (240, 320) and right.shape == (240, 320)
    residual = left / 255.0 - renderer.radiance(pose)
    assert abs(residual.mean()) < 0.002
    assert residual.std() == pytest.approx(math.sqrt(0.01**2 + 1 / 12 / 255**2), rel=0.1)
    again = StereoRenderer(scene, settings, seed=4).render(pose)
    other = StereoRenderer(scene, settings, seed=5).render(pose)
    assert np.array_equal(again[0], left) and np.array_equal(again[1], right)
    assert not np.array_equal(other[0], left)


def test_texture_is_fixed_to_the_world(scene: Scene) -> None:
    # Moving the camera sideways by the size of 12 pixels at 3 m shifts the image by 12 px.
    camera = StereoCameraSettings()
    renderer = StereoRenderer(scene, StereoRenderSettings(visibility=1000.0), camera)
    step = 12 * 3.0 / camera.intrinsics.fx
    a = renderer.radiance(Pose([-3.0, 0.0, 20.0], [0.0, 0.0, 0.0]))
    b = renderer.radiance(Pose([-3.0, step, 20.0], [0.0, 0.0, 0.0]))
    assert np.max(np.abs(a[:, 12:] - b[:, :-12])) < 0.02
    assert np.std(a) > 0.05  # there is texture to see
    # The albedo depends on the point only, not on where it is seen from.
    points = np.random.default_rng(0).uniform(-5, 5, (100, 3))
    albedo = surface_albedo(points, np.full(100, 1e-3), renderer.settings)
    assert np.array_equal(albedo, surface_albedo(points, np.full(100, 1e-3), renderer.settings))
    assert np.all((albedo >= 0.05) & (albedo <= 0.95))


def test_water_fades_the_texture_towards_the_backscatter(scene: Scene) -> None:
    pose = Pose([-3.0, 0.0, 20.0], [0.0, 0.0, 0.0])
    contrast = []
    for visibility in (30.0, 8.0, 2.0):
        settings = StereoRenderSettings(visibility=visibility, backscatter=0.4)
        image = StereoRenderer(scene, settings).radiance(pose)
        transmission = math.exp(-settings.attenuation * 3.0)
        contrast.append(image.std())
        # I = albedo T + B (1 - T): the mean moves towards B as T falls.
        albedo_mean = (image.mean() - 0.4 * (1 - transmission)) / transmission
        assert 0.2 < albedo_mean < 0.8
    assert contrast[0] > contrast[1] > contrast[2]
    assert contrast[2] < 0.2 * contrast[0]
    # Open water: nothing within range, every pixel is the veiling light.
    open_water = StereoRenderer(scene, StereoRenderSettings(backscatter=0.3)).radiance(
        Pose([-40.0, 0.0, 20.0], [0.0, 0.0, math.pi])
    )
    assert np.all(open_water == 0.3)


def test_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="^visibility"):
        StereoRenderSettings(visibility=0.0)
    with pytest.raises(ValueError, match="^albedo_min"):
        StereoRenderSettings(albedo_min=0.9, albedo_max=0.5)
    with pytest.raises(ValueError, match="^baseline"):
        StereoCameraSettings(baseline=-0.1)
