"""Viewpoint generators: valid poses that face what they should."""

import numpy as np

from merrow.frames import Pose
from merrow.planner.viewpoints import (
    CameraGeometry,
    frontier_viewpoints,
    global_viewpoints,
    keep_valid,
    local_viewpoints,
)


def _cylinder_voxels(radius: float = 3.0, resolution: float = 0.2) -> np.ndarray:
    angles = np.arange(0, 2 * np.pi, resolution / radius)
    depths = np.arange(20.0, 30.0, resolution)
    a, z = np.meshgrid(angles, depths)
    return np.column_stack([radius * np.cos(a).ravel(), radius * np.sin(a).ravel(), z.ravel()])


def test_local_viewpoints_fill_the_box_around_the_vehicle() -> None:
    rng = np.random.default_rng(1)
    center = np.array([5.0, -2.0, 30.0])
    views = local_viewpoints(rng, center, [4.0, 6.0, 2.0], 500)
    offset = views.poses[:, :3] - center
    assert len(views) == 500
    assert np.all(np.abs(offset) <= [2.0, 3.0, 1.0])
    assert np.all(np.abs(offset).max(axis=0) > [1.8, 2.7, 0.9])  # spread over the whole box
    assert np.all((views.poses[:, 3] >= -np.pi) & (views.poses[:, 3] < np.pi))


def test_global_viewpoints_sit_at_the_dilated_boundary_and_face_the_structure() -> None:
    rng = np.random.default_rng(2)
    occupied = _cylinder_voxels()
    views = global_viewpoints(rng, occupied, distance=4.0, count=200, resolution=0.2)
    radial = np.linalg.norm(views.poses[:, :2], axis=1)
    assert len(views) >= 150  # the outward sense of almost every sample is kept
    np.testing.assert_allclose(radial, 7.0, atol=0.25)  # 3 m radius + 4 m
    heading = np.column_stack([np.cos(views.poses[:, 3]), np.sin(views.poses[:, 3])])
    towards_axis = -views.poses[:, :2] / radial[:, None]
    assert np.all(np.sum(heading * towards_axis, axis=1) > 0.99)


def test_frontier_viewpoints_stand_off_along_the_normal_facing_the_centre() -> None:
    centres = np.array([[0.0, 0.0, 25.0], [10.0, 0.0, 25.0]])
    normals = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    views = frontier_viewpoints(centres, normals, 3.0)
    np.testing.assert_allclose(views.poses[:, :3], [[3.0, 0.0, 25.0], [10.0, -3.0, 25.0]], atol=1e-9)
    np.testing.assert_allclose(np.cos(views.poses[:, 3]), [-1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.sin(views.poses[:, 3]), [0.0, 1.0], atol=1e-12)


def test_keep_valid_drops_out_of_bounds_and_colliding() -> None:
    views = frontier_viewpoints(np.zeros((3, 3)) + [0, 0, 25], np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0]]), 3.0)
    kept = keep_valid(views, [-2.0, -5.0, 20.0], [5.0, 5.0, 30.0], np.array([False, True, False]))
    np.testing.assert_allclose(kept.poses[:, :3], [[3.0, 0.0, 25.0]], atol=1e-9)


def test_tilted_camera_puts_the_target_on_its_optical_axis() -> None:
    camera = CameraGeometry.from_mount(Pose([0.3, 0.0, 0.1], np.radians([0.0, -30.0, 0.0])))
    centres = np.array([[0.0, 0.0, 25.0], [4.0, 4.0, 30.0]])
    normals = np.array([[1.0, 0.0, 0.0], [0.05, 0.0, -1.0]])  # a wall, and the top of a slab
    views = frontier_viewpoints(centres, normals, 3.0, camera)
    for pose, centre in zip(views.poses, centres, strict=True):
        c, s_ = np.cos(pose[3]), np.sin(pose[3])
        rotation = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        lens = pose[:3] + rotation @ camera.offset
        np.testing.assert_allclose(centre - lens, 3.0 * rotation @ camera.axis, atol=1e-9)
    # Looking down at 30 degrees: above the wall's target, and above the slab's top.
    assert views.poses[0, 2] < 25.0 - 1.4 and views.poses[1, 2] < 30.0 - 1.4
    assert abs(np.cos(views.poses[0, 3]) + 1.0) < 1e-9  # facing the wall (south)


def test_global_viewpoints_with_a_tilted_camera_look_at_the_structure() -> None:
    rng = np.random.default_rng(4)
    camera = CameraGeometry.from_mount(Pose([0.0, 0.0, 0.0], np.radians([0.0, -20.0, 0.0])))
    views = global_viewpoints(rng, _cylinder_voxels(), distance=4.0, count=100, resolution=0.2, camera=camera)
    assert len(views) >= 60
    to_target = views.targets - views.poses[:, :3]
    np.testing.assert_allclose(np.linalg.norm(to_target, axis=1), 4.0, atol=1e-9)
    assert np.all(to_target[:, 2] > 0)  # looking down onto the targets
