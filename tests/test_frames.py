"""Frames and pose conventions (NED world, FRD body, ZYX Euler)."""

import numpy as np
import pytest

from merrow.frames import (
    Pose,
    euler_rate_matrix,
    ned_rotation_to_zup,
    ned_to_zup,
    rotation_matrix,
    rpy_from_matrix,
    skew,
    wrap_angle,
)


def test_yaw_turns_forward_axis_from_north_to_east() -> None:
    forward_world = rotation_matrix([0.0, 0.0, np.pi / 2]) @ np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(forward_world, [0.0, 1.0, 0.0], atol=1e-12)


def test_positive_pitch_raises_the_nose() -> None:
    # Nose up means the forward axis gains a negative z (up) component in NED.
    forward_world = rotation_matrix([0.0, 0.2, 0.0]) @ np.array([1.0, 0.0, 0.0])
    assert forward_world[2] < 0


def test_rpy_round_trip() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        rpy = rng.uniform([-np.pi, -1.4, -np.pi], [np.pi, 1.4, np.pi])
        np.testing.assert_allclose(rpy_from_matrix(rotation_matrix(rpy)), rpy, atol=1e-9)


def test_pose_compose_and_inverse() -> None:
    a = Pose([1.0, 2.0, 3.0], [0.1, -0.2, 0.3])
    b = Pose([0.5, -1.0, 0.2], [0.0, 0.1, -1.0])
    identity = a.compose(a.inverse())
    np.testing.assert_allclose(identity.matrix(), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(a.compose(b).position, a.transform_points(b.position[None])[0])


def test_euler_rates_of_pure_yaw_rate() -> None:
    np.testing.assert_allclose(euler_rate_matrix([0.0, 0.0, 1.0]) @ [0.0, 0.0, 0.5], [0.0, 0.0, 0.5])


def test_wrap_and_skew() -> None:
    np.testing.assert_allclose(wrap_angle([np.pi, -np.pi, 3 * np.pi / 2]), [-np.pi, -np.pi, -np.pi / 2])
    v, w = np.array([1.0, 2.0, 3.0]), np.array([-1.0, 0.5, 2.0])
    np.testing.assert_allclose(skew(v) @ w, np.cross(v, w))


def test_zup_conversion_puts_depth_downwards() -> None:
    np.testing.assert_allclose(ned_to_zup([[10.0, 5.0, 30.0]]), [[5.0, 10.0, -30.0]])
    rot = ned_rotation_to_zup(np.eye(3))
    # A level vehicle heading north: its forward axis points along +y (north) in z-up.
    np.testing.assert_allclose(rot @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    assert np.isclose(np.linalg.det(rot), 1.0)


def test_pose_rejects_wrong_shape() -> None:
    with pytest.raises(ValueError):
        Pose([1.0, 2.0], [0.0, 0.0, 0.0])


def test_closed_form_rotation_equals_scipy() -> None:
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(7)
    for _ in range(200):
        rpy = rng.uniform([-np.pi, -np.pi / 2, -np.pi], [np.pi, np.pi / 2, np.pi])
        expected = Rotation.from_euler("ZYX", rpy[::-1]).as_matrix()
        np.testing.assert_allclose(rotation_matrix(rpy), expected, atol=1e-14)
        matrix = Rotation.from_euler("ZYX", rpy[::-1]).as_matrix()
        np.testing.assert_allclose(
            rpy_from_matrix(matrix), Rotation.from_matrix(matrix).as_euler("ZYX")[::-1], atol=1e-9
        )


def test_gimbal_lock_puts_the_turn_in_yaw_like_scipy() -> None:
    import warnings

    from scipy.spatial.transform import Rotation

    for pitch in (np.pi / 2, -np.pi / 2):
        matrix = rotation_matrix([0.3, pitch, -0.5])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # scipy warns about the gimbal lock
            expected = Rotation.from_matrix(matrix).as_euler("ZYX")[::-1]
        rpy = rpy_from_matrix(matrix)
        assert rpy[0] == 0.0
        np.testing.assert_allclose(rpy, expected, atol=1e-9)
        np.testing.assert_allclose(rotation_matrix(rpy), matrix, atol=1e-12)


def test_rotation_rejects_wrong_number_of_angles() -> None:
    with pytest.raises(ValueError, match="3 angles"):
        rotation_matrix([0.1, 0.2])
    with pytest.raises(ValueError, match="3, 3"):
        rpy_from_matrix(np.eye(4))
