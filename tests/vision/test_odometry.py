"""Stereo VO on rendered sequences: known motion, failure without texture, consistent covariance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from merrow.frames import Pose
from merrow.sim.scene import Scene
from merrow.sim.sensor_settings import StereoRenderSettings
from merrow.sim.stereo_render import StereoRenderer
from merrow.types import PoseSettings
from merrow.vision.camera import StereoCameraSettings
from merrow.vision.frontend import StereoFrontEnd, StereoFrontEndSettings
from merrow.vision.settings import StereoVoSettings


def orbit(n: int, radius: float, rate: float = 5.0) -> tuple[list[float], list[Pose]]:
    """Vehicle poses circling the vertical axis x = y = 0, facing it, weaving in depth."""
    times, poses = [], []
    for k in range(n):
        t = k / rate
        angle = -0.1 * t - 0.3  # 0.1 rad/s around: 0.12-0.14 m per pair
        position = [radius * math.cos(angle), radius * math.sin(angle), 7.0 + 0.4 * math.sin(0.8 * t)]
        yaw = angle + math.pi + 0.05 * math.sin(1.3 * t)
        times.append(t)
        poses.append(Pose(position, [0.02 * math.sin(t), 0.03 * math.sin(0.6 * t), yaw]))
    return times, poses


def relative(previous: Pose, current: Pose) -> Pose:
    """The body delta the odometry reports: ``current`` in the frame of ``previous``."""
    return previous.inverse().compose(current)


def delta_error(measured: Pose, truth: Pose) -> np.ndarray:
    error = np.concatenate([measured.position - truth.position, measured.rpy - truth.rpy])
    error[3:] = (error[3:] + math.pi) % (2 * math.pi) - math.pi
    return error


def _run(scene: Scene, settings: StereoRenderSettings, times, poses, camera: StereoCameraSettings, seed=0):
    renderer = StereoRenderer(scene, settings, camera, seed=seed)
    front = StereoFrontEnd(StereoFrontEndSettings(camera=camera))
    out = []
    for k, (t, pose) in enumerate(zip(times, poses, strict=True)):
        left, right = renderer.render_body(pose)
        frame, sample = front.process(t, left, right)
        assert frame is not None
        out.append((sample, front.status, relative(poses[k - 1], pose) if k else None))
    return out


@pytest.mark.slow
def test_known_motion_past_a_wall_is_recovered(scene: Scene, tilted_camera: StereoCameraSettings) -> None:
    # Along the wall at 3 m, 0.1 m sideways and 0.03 rad of yaw per pair, with a forward
    # creep: the mount is tilted and offset, so a wrong frame change would show.
    times = [0.2 * k for k in range(8)]
    poses = [Pose([-3.2 + 0.02 * k, 0.1 * k, 8.0 - 0.03 * k], [0.0, 0.01 * k, 0.03 * k]) for k in range(8)]
    results = _run(scene, StereoRenderSettings(), times, poses, tilted_camera)
    assert results[0][0] is None and results[0][1].reason == "first_frame"
    composed = np.eye(4)
    for sample, status, truth in results[1:]:
        assert sample.valid, status
        assert status.inliers > 50
        assert sample.t_previous == pytest.approx(sample.t - 0.2)
        error = delta_error(sample.delta, truth)
        assert np.linalg.norm(error[:3]) < 0.01  # m per pair (measured ~1-3 mm)
        assert np.max(np.abs(error[3:])) < math.radians(0.2)
        composed = composed @ sample.delta.matrix()
    end = relative(poses[0], poses[-1])
    travelled = sum(np.linalg.norm(b.position - a.position) for a, b in zip(poses[:-1], poses[1:], strict=True))
    assert np.linalg.norm(composed[:3, 3] - end.position) < 0.02 * travelled


@pytest.mark.slow
def test_open_water_and_blank_walls_are_reported_as_failures(scene: Scene) -> None:
    times = [0.0, 0.2, 0.4]
    away = [Pose([-20.0, 0.1 * k, 5.0], [0.0, 0.6, math.pi]) for k in range(3)]  # open water ahead
    for sample, status, _ in _run(scene, StereoRenderSettings(), times, away, camera=StereoCameraSettings())[1:]:
        assert not sample.valid
        assert status.reason == "few_stereo_points"
    facing = [Pose([-3.0, 0.1 * k, 8.0], [0.0, 0.0, 0.0]) for k in range(3)]
    blank = StereoRenderSettings(albedo_min=0.5, albedo_max=0.505)  # a wall without texture
    for sample, status, _ in _run(scene, blank, times, facing, camera=StereoCameraSettings())[1:]:
        assert not sample.valid
        assert status.reason in {"few_stereo_points", "few_tracked", "few_inliers"}
    murky = StereoRenderSettings(visibility=1.5)  # the wall at 3 m is lost in the backscatter
    for sample, status, _ in _run(scene, murky, times, facing, camera=StereoCameraSettings())[1:]:
        assert not sample.valid, status


@pytest.mark.slow
def test_covariance_is_consistent_over_an_orbit_of_a_gravity_base(
    cone_scene: Scene, tilted_camera: StereoCameraSettings
) -> None:
    # The noise model (pixel_std, disparity_std) was set from wall and monopile sequences;
    # this structure (a cone seen at a slant), its path and the noise seed are new to it.
    times, poses = orbit(25, radius=7.0)
    results = _run(cone_scene, StereoRenderSettings(), times, poses, tilted_camera, seed=7)
    nees = []
    for sample, status, truth in results[1:]:
        assert sample.valid, status
        error = delta_error(sample.delta, truth)
        nees.append(float(error @ np.linalg.solve(sample.covariance, error)))
    n = len(nees)
    # The sum of n NEES values of a consistent 6-DOF estimate is chi-square with 6n DOF:
    # its two-sided 99 % interval, per sample (about [3.9, 8.4] for n = 24).
    low, high = chi2.ppf(0.005, 6 * n) / n, chi2.ppf(0.995, 6 * n) / n
    assert low < np.mean(nees) < high, (np.mean(nees), low, high)


def test_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="^klt_window"):
        StereoVoSettings(klt_window=4)
    with pytest.raises(ValueError, match="^min_depth"):
        StereoVoSettings(min_depth=5.0, max_depth=4.0)
    with pytest.raises(ValueError, match="^depth_every"):
        StereoFrontEndSettings(depth_every=0)


def test_a_camera_tilting_between_pairs_gives_the_body_motion(scene: Scene) -> None:
    # The body creeps 0.1 m along the wall while the tilt servo turns the camera from
    # 15 to 10 degrees down: given each pair's mount, the odometry reports the body's
    # motion; with the fixed mount it would report the servo's 5 degrees as body pitch.
    camera = StereoCameraSettings(mount=PoseSettings(position=(0.2, 0.0, 0.05), rpy_deg=(0.0, -15.0, 0.0)))
    renderer = StereoRenderer(scene, StereoRenderSettings(), camera, seed=4)
    bodies = [Pose([-3.0, 0.0, 8.0], [0.0, 0.0, 0.0]), Pose([-3.0, 0.1, 8.0], [0.0, 0.0, 0.0])]
    mounts = [Pose([0.2, 0.0, 0.05], [0.0, math.radians(pitch), 0.0]) for pitch in (-15.0, -10.0)]
    pairs = [renderer.render(body.compose(mount)) for body, mount in zip(bodies, mounts, strict=True)]
    truth = relative(*bodies)
    errors = {}
    for label, given in (("tilt given", mounts), ("fixed mount", [None, None])):
        front = StereoFrontEnd(StereoFrontEndSettings(camera=camera))
        front.process(0.0, *pairs[0], mount=given[0])
        _, sample = front.process(0.2, *pairs[1], mount=given[1])
        assert sample is not None and sample.valid, front.status
        errors[label] = delta_error(sample.delta, truth)
    assert np.linalg.norm(errors["tilt given"][:3]) < 0.005
    assert np.max(np.abs(errors["tilt given"][3:])) < math.radians(0.2)
    assert abs(errors["fixed mount"][4]) > math.radians(4.0)
