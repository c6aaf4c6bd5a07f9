"""Depth camera: images of known planes against the analytic depth, noise model, ranges."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merrow.frames import OPTICAL_TO_MOUNT, Pose
from merrow.sim.depth_camera import DepthCamera
from merrow.sim.scene import Scene
from merrow.sim.sensor_settings import CameraTiltSettings, DepthCameraSettings
from merrow.sim.structures import HarbourWall, seabed_mesh, structure_mesh
from merrow.types import Bounds, PoseSettings

SEABED_DEPTH = 60.0


def _wall_scene() -> Scene:
    """A 400 m x 55 m plane x = 0 whose water side faces south (-x), over a seabed."""
    wall = HarbourWall(position=(0.0, 0.0, SEABED_DEPTH), yaw_deg=180.0, length=400.0, height=55.0, thickness=2.0)
    bounds = Bounds(min=(-50.0, -50.0, 0.0), max=(0.0, 50.0, SEABED_DEPTH))
    return Scene({"wall": structure_mesh(wall)}, SEABED_DEPTH, seabed_mesh(SEABED_DEPTH, bounds))


def _analytic_plane_depth(camera: DepthCamera, body: Pose, normal: np.ndarray, offset: float) -> np.ndarray:
    """Depth along the optical axis of the plane ``normal . p = offset`` for every pixel."""
    k = camera.intrinsics
    u, v = np.meshgrid(np.arange(k.width), np.arange(k.height))
    optical = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones(u.shape)], axis=-1)  # z = 1
    world = body.compose(camera.mount)
    rays = optical @ OPTICAL_TO_MOUNT.T @ world.rotation.T  # unnormalised, optical depth 1 per unit
    scale = (offset - normal @ world.position) / (rays @ normal)
    return np.where(scale > 0, scale, np.nan)  # depth = scale, since optical z = 1


@pytest.fixture(scope="module")
def scene() -> Scene:
    return _wall_scene()


def test_plane_facing_the_camera_has_constant_depth(scene: Scene) -> None:
    config = DepthCameraSettings(depth_noise_coeff=0.0, mount=PoseSettings(position=(0.2, 0.0, 0.0)))
    camera = DepthCamera(config, scene, seed=0)
    frame = camera.capture(1.5, Pose([-5.0, 3.0, 20.0], [0.0, 0.0, 0.0]))
    assert frame.depth.shape == (config.height, config.width)
    assert frame.t == 1.5
    # Optical axis perpendicular to the plane: every pixel, centre and corners, is 4.8 m.
    np.testing.assert_allclose(frame.depth, 4.8, atol=1e-4)
    np.testing.assert_allclose(frame.camera_pose.position, [-4.8, 3.0, 20.0])
    points = frame.points_world()
    assert len(points) == config.width * config.height
    np.testing.assert_allclose(points[:, 0], 0.0, atol=1e-4)


def test_tilted_plane_matches_the_analytic_depth_on_and_off_axis(scene: Scene) -> None:
    config = DepthCameraSettings(
        depth_noise_coeff=0.0, max_range=20.0, mount=PoseSettings(position=(0.2, 0.1, -0.05), rpy_deg=(5.0, -10.0, 3.0))
    )
    camera = DepthCamera(config, scene, seed=0)
    body = Pose([-6.0, 2.0, 25.0], np.radians([4.0, 8.0, 25.0]))
    depth = camera.capture(0.0, body).depth
    expected = _analytic_plane_depth(camera, body, np.array([1.0, 0.0, 0.0]), 0.0)
    h, w = depth.shape
    for row, col in [(h // 2, w // 2), (0, 0), (0, w - 1), (h - 1, 0), (h - 1, w - 1), (h // 3, 2 * w // 3)]:
        assert depth[row, col] == pytest.approx(expected[row, col], abs=2e-4), (row, col)
    valid = np.isfinite(depth)
    assert valid.all()
    np.testing.assert_allclose(depth, expected, atol=2e-4)
    # The depth really varies across the image (the plane is seen at an angle).
    assert np.ptp(depth) > 2.0


def test_noise_std_grows_with_the_square_of_depth(scene: Scene) -> None:
    coeff = 0.01
    config = DepthCameraSettings(depth_noise_coeff=coeff, max_range=20.0)
    camera = DepthCamera(config, scene, seed=7)
    body = Pose([-6.0, 0.0, 25.0], np.radians([0.0, 0.0, 30.0]))
    truth = camera.true_depth(body)
    residuals, sigmas = [], []
    for k in range(3):
        depth = camera.capture(0.2 * k, body).depth
        assert np.array_equal(np.isfinite(depth), np.isfinite(truth))
        residuals.append((depth - truth).ravel())
        sigmas.append((coeff * truth**2).ravel())
    normalised = np.concatenate(residuals) / np.concatenate(sigmas)
    n = normalised.size  # 57 600 pixels: the std of the sample std is 1/sqrt(2n) ~ 0.003
    assert abs(normalised.mean()) < 4.0 / math.sqrt(n)
    assert normalised.std() == pytest.approx(1.0, abs=0.015)
    # Far pixels are noisier than near ones in absolute terms, as z^2 says.
    flat_truth, flat_res = truth.ravel(), residuals[0]
    near, far = flat_truth < np.quantile(flat_truth, 0.2), flat_truth > np.quantile(flat_truth, 0.8)
    ratio = flat_res[far].std() / flat_res[near].std()
    expected = np.sqrt(np.mean(flat_truth[far] ** 4) / np.mean(flat_truth[near] ** 4))
    assert ratio == pytest.approx(expected, rel=0.1)


def test_noise_is_seeded(scene: Scene) -> None:
    config = DepthCameraSettings(depth_noise_coeff=0.01)
    body = Pose([-5.0, 0.0, 20.0], [0.0, 0.0, 0.0])
    a = DepthCamera(config, scene, seed=3).capture(0.0, body).depth
    b = DepthCamera(config, scene, seed=3).capture(0.0, body).depth
    c = DepthCamera(config, scene, seed=4).capture(0.0, body).depth
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_no_return_is_inf_and_too_close_is_nan(scene: Scene) -> None:
    config = DepthCameraSettings(depth_noise_coeff=0.0, min_range=0.5, max_range=10.0)
    camera = DepthCamera(config, scene, seed=0)
    far = camera.capture(0.0, Pose([-12.2, 0.0, 20.0])).depth  # the wall 12 m away: nothing within range
    assert np.isposinf(far).all()
    assert np.isnan(camera.capture(0.0, Pose([-0.6, 0.0, 20.0])).depth).all()  # 0.4 m away: no measurement
    # Seen at 60 deg, the plane spans depths on both sides of max_range.
    body = Pose([-6.0, 0.0, 20.0], np.radians([0.0, 0.0, 60.0]))
    depth = camera.capture(0.0, body).depth
    expected = _analytic_plane_depth(camera, body, np.array([1.0, 0.0, 0.0]), 0.0)
    inside = (expected >= 0.5) & (expected <= 10.0)
    assert 0.1 < inside.mean() < 0.9
    margin = np.abs(expected - 10.0) > 1e-3  # pixels right at the limit may go either way
    assert np.array_equal(np.isfinite(depth)[margin], inside[margin])
    # Beyond max_range, or facing away from the wall: no return (inf), never nan.
    assert np.isposinf(depth[margin & ~inside]).all()
    assert not np.isnan(depth).any()


def test_visibility_limits_what_is_seen_and_the_frame_range(scene: Scene) -> None:
    config = DepthCameraSettings(depth_noise_coeff=0.0, min_range=0.3, max_range=10.0)
    body = Pose([-6.2, 0.0, 20.0])  # the wall 6 m ahead of the camera
    clear = DepthCamera(config, scene, seed=0).capture(0.0, body)
    murky = DepthCamera(config, scene, seed=0, visibility=4.0)
    turbid = murky.capture(0.0, body)
    assert clear.max_range == 10.0 and turbid.max_range == 4.0
    assert np.isfinite(clear.depth).all() and np.isposinf(turbid.depth).all()
    near = murky.capture(0.0, Pose([-3.2, 0.0, 20.0]))  # 3 m: seen where the ray is shorter than 4 m
    k = murky.intrinsics
    u, v = np.meshgrid(np.arange(k.width), np.arange(k.height))
    ray_length = 3.0 * np.sqrt(1.0 + ((u - k.cx) / k.fx) ** 2 + ((v - k.cy) / k.fy) ** 2)
    sure = np.abs(ray_length - 4.0) > 1e-3
    assert np.array_equal(np.isfinite(near.depth)[sure], (ray_length <= 4.0)[sure])
    assert 0.05 < np.isposinf(near.depth).mean() < 0.95
    with pytest.raises(ValueError, match="visibility"):
        DepthCamera(config, scene, seed=0, visibility=0.0)


def test_mount_pitched_down_sees_the_seabed(scene: Scene) -> None:
    config = DepthCameraSettings(
        depth_noise_coeff=0.0,
        max_range=15.0,
        mount=PoseSettings(position=(0.0, 0.0, 0.1), rpy_deg=(0.0, -90.0, 0.0)),
        tilt=None,
    )
    camera = DepthCamera(config, scene, seed=0)
    depth = camera.capture(0.0, Pose([-30.0, 0.0, 50.0], [0.0, 0.0, 0.0])).depth
    np.testing.assert_allclose(depth, SEABED_DEPTH - 50.1, atol=1e-4)


def test_hit_ids_name_the_surface(scene: Scene) -> None:
    origins = np.array([[-5.0, 0.0, 20.0], [-5.0, 0.0, 20.0], [-5.0, 0.0, 20.0]])
    directions = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
    distance, ids = scene.raycast_ids(origins, directions, 100.0)
    np.testing.assert_allclose(distance[:2], [5.0, 40.0], atol=1e-4)
    assert np.isnan(distance[2])
    assert [scene.names[i] for i in ids[:2]] == ["wall", "seabed"] and ids[2] == -1
    np.testing.assert_allclose(scene.raycast(origins, directions, [4.0, 50.0, 10.0]), [np.nan, 40.0, np.nan], atol=1e-4)
    with pytest.raises(ValueError, match="shape"):
        scene.raycast(origins[:, :2], directions[:, :2], 10.0)


def test_frame_camera_pose_is_the_body_pose_composed_with_the_mount(scene: Scene) -> None:
    rng = np.random.default_rng(5)
    for pitch_deg in (0.0, -90.0, 90.0, 37.0):
        config = DepthCameraSettings(
            mount=PoseSettings(position=(0.2, -0.1, 0.05), rpy_deg=(3.0, pitch_deg, -20.0)), tilt=None
        )
        camera = DepthCamera(config, scene, seed=0)
        body = Pose(rng.uniform(-5.0, -2.0, 3) + [0.0, 0.0, 25.0], rng.uniform(-0.5, 0.5, 3))
        expected = body.matrix() @ camera.mount.matrix()
        frame = camera.capture(0.0, body)
        np.testing.assert_allclose(frame.camera_pose.matrix(), expected, atol=1e-9)
        np.testing.assert_allclose(camera.camera_pose(body).matrix(), expected, atol=1e-9)


def test_the_tilt_servo_slews_at_its_rate_within_its_limits_and_each_frame_reports_its_mount(scene: Scene) -> None:
    tilt = CameraTiltSettings(pitch_min_deg=-40.0, pitch_max_deg=30.0, rate_deg_s=20.0)
    config = DepthCameraSettings(
        depth_noise_coeff=0.0, mount=PoseSettings(position=(0.2, 0.0, 0.05), rpy_deg=(0.0, -25.0, 0.0)), tilt=tilt
    )
    camera = DepthCamera(config, scene, seed=0)
    body = Pose([-6.0, 0.0, 30.0])
    camera.capture(0.0, body)
    camera.command_pitch(math.radians(80.0))  # beyond the servo: it stops at 30 degrees
    pitches = [math.degrees(camera.capture(t, body).mount.rpy[1]) for t in (0.5, 1.0, 2.0, 3.0, 4.0)]  # type: ignore[union-attr]
    assert pitches == pytest.approx([-15.0, -5.0, 15.0, 30.0, 30.0])
    frame = camera.capture(4.2, body)
    assert frame.mount is not None and frame.mount.rpy[1] == pytest.approx(math.radians(30.0))
    np.testing.assert_allclose(frame.camera_pose.matrix(), body.matrix() @ frame.mount.matrix(), atol=1e-12)
    # the image is the one a camera fixed at that pitch takes: the wall's analytic depth
    expected = _analytic_plane_depth(camera, body, np.array([1.0, 0.0, 0.0]), 0.0)
    np.testing.assert_allclose(frame.depth, np.where(expected <= config.max_range, expected, np.inf), atol=1e-3)


def test_a_mount_outside_its_tilt_limits_is_refused_naming_both() -> None:
    with pytest.raises(ValueError, match=r"tilt: expected the mount's pitch \(-60.0 degrees\) within .*45.0\]"):
        DepthCameraSettings(mount=PoseSettings(position=(0.2, 0.0, 0.0), rpy_deg=(0.0, -60.0, 0.0)))
    with pytest.raises(ValueError, match="pitch_min_deg <= pitch_max_deg"):
        CameraTiltSettings(pitch_min_deg=10.0, pitch_max_deg=-10.0)
