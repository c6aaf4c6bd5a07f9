"""MAVLink packing in both directions: pymavlink packs, the adapter's conversions decode; the adapter's
messages are packed to bytes and parsed back with pymavlink."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from merrow.frames import Pose
from merrow.types import ReferenceSample, VehicleState
from merrow.vehicle import mavlink_conversions as conv
from merrow.vehicle.ardusub_settings import MODES, ArduSubSettings


def _wire(msg: mav.MAVLink_message) -> mav.MAVLink_message:
    """Pack to MAVLink 2 bytes as a sender would and parse them back as a receiver would."""
    sender = mav.MAVLink(None, srcSystem=255, srcComponent=191)
    data = msg.pack(sender)
    receiver = mav.MAVLink(None)
    decoded = receiver.parse_buffer(data)
    assert decoded is not None and len(decoded) == 1
    out = decoded[0]
    assert out.get_type() == msg.get_type() and out.get_srcSystem() == 255
    return out


def test_scaled_imu_from_the_wire() -> None:
    msg = _wire(mav.MAVLink_scaled_imu_message(1234, 12, -34, -998, 5, -6, 7, 0, 0, 0, 2500))
    s = conv.imu_from_message(0.0, msg)
    assert s.specific_force == pytest.approx(np.array([12, -34, -998]) * 9.80665e-3)
    assert s.angular_velocity == pytest.approx([0.005, -0.006, 0.007])


def test_raw_imu_from_the_wire_uses_the_same_units() -> None:
    msg = _wire(mav.MAVLink_raw_imu_message(1_234_000, 0, 0, -1000, 0, 0, 1000, 0, 0, 0, 0, 0))
    s = conv.imu_from_message(0.0, msg)
    assert s.specific_force[2] == pytest.approx(-9.80665) and s.angular_velocity[2] == pytest.approx(1.0)


def test_scaled_pressure_from_the_wire() -> None:
    p = conv.pressure_from_depth(3.2, 1013.25, 1025.0)
    msg = _wire(mav.MAVLink_scaled_pressure2_message(1, p, 0.0, 1500))
    s = conv.pressure_depth_from_message(1.0, msg, 1013.25, 1025.0, 1e-4)
    assert s.depth == pytest.approx(3.2, abs=1e-4)  # float32 hPa: ~0.1 mm


def test_attitude_from_the_wire() -> None:
    msg = _wire(mav.MAVLink_attitude_message(10, 0.1, -0.2, 3.0, 0, 0, 0))
    s = conv.attitude_from_message(0.5, msg, 1e-4)
    assert s.rpy == pytest.approx([0.1, -0.2, 3.0], abs=1e-7) and s.covariance == pytest.approx(np.eye(3) * 1e-4)


def _state() -> VehicleState:
    return VehicleState(
        t=12.0,
        eta=np.array([3.0, -4.0, 5.5, 0.05, -0.1, 2.0]),
        nu=np.array([0.4, 0.1, -0.05, 0.01, 0.02, 0.03]),
        position_covariance=np.diag([0.04, 0.09, 0.01]),
    )


def test_vision_position_and_speed_estimates_on_the_wire() -> None:
    state = _state()
    pos = _wire(conv.vision_position_message(state, 12_000_000, 1e-3, reset_counter=2))
    assert pos.usec == 12_000_000 and pos.reset_counter == 2
    assert [pos.x, pos.y, pos.z, pos.roll, pos.pitch, pos.yaw] == pytest.approx(state.eta, abs=1e-6)
    cov = conv.covariance_from_upper(pos.covariance, 6)
    assert cov is not None
    assert cov[:3, :3] == pytest.approx(state.position_covariance, abs=1e-7)
    assert np.diag(cov)[3:] == pytest.approx([1e-3] * 3)
    speed = _wire(conv.vision_speed_message(state, 12_000_000, 0.02))
    world = Pose.from_eta(state.eta).rotation @ state.nu[:3]
    assert [speed.x, speed.y, speed.z] == pytest.approx(world, abs=1e-6)
    assert np.reshape(speed.covariance, (3, 3)) == pytest.approx(np.eye(3) * 0.02)


def test_odometry_on_the_wire_has_wxyz_quaternion_and_body_velocity() -> None:
    state = _state()
    odo = _wire(conv.odometry_message(state, 5, 1e-3, 0.02))
    assert odo.frame_id == mav.MAV_FRAME_LOCAL_FRD and odo.child_frame_id == mav.MAV_FRAME_BODY_FRD
    w, x, y, z = odo.q
    rotation = Pose.from_matrix(np.eye(4)).rotation  # identity, for shape
    assert rotation.shape == (3, 3)
    # rebuild the rotation from the quaternion and compare with the pose's
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    assert r == pytest.approx(Pose.from_eta(state.eta).rotation, abs=1e-6)
    assert [odo.vx, odo.vy, odo.vz, odo.rollspeed, odo.pitchspeed, odo.yawspeed] == pytest.approx(state.nu, abs=1e-6)
    pose_cov = conv.covariance_from_upper(odo.pose_covariance, 6)
    assert pose_cov is not None and pose_cov[1, 1] == pytest.approx(0.09)


def test_position_target_on_the_wire() -> None:
    ref = ReferenceSample(
        t=3.0,
        position=np.array([1.5, -2.0, 4.0, 0.3]),
        velocity=np.array([0.2, -0.1, 0.05, 0.01]),
        acceleration=np.array([0.02, 0.0, -0.01, 0.0]),
    )
    msg = _wire(conv.position_target_message(ref, 123_456, 1, 1, conv.TYPE_MASK_POSITION_VELOCITY))
    assert msg.coordinate_frame == mav.MAV_FRAME_LOCAL_NED and msg.type_mask == 0x01C0
    assert msg.time_boot_ms == 123_456 and msg.target_system == 1
    assert [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz] == pytest.approx([1.5, -2.0, 4.0, 0.2, -0.1, 0.05], abs=1e-6)
    assert [msg.afx, msg.afy, msg.afz] == pytest.approx([0.02, 0.0, -0.01], abs=1e-7)
    assert msg.yaw == pytest.approx(0.3) and msg.yaw_rate == pytest.approx(0.01)
    ignored = msg.type_mask & mav.POSITION_TARGET_TYPEMASK_AX_IGNORE
    assert ignored and not msg.type_mask & mav.POSITION_TARGET_TYPEMASK_X_IGNORE


def test_manual_control_on_the_wire() -> None:
    msg = _wire(conv.manual_control_message([10.0, 0.0, -20.0, 0, 0, 5.0], conv.WrenchLimits(), 1))
    assert (msg.target, msg.x, msg.y, msg.z, msg.r, msg.buttons) == (1, 250, 0, 750, 500, 0)


def test_settings_check_their_fields() -> None:
    with pytest.raises(ValueError, match="^command_path"):
        ArduSubSettings(command_path="velocity")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^water_density"):
        ArduSubSettings(water_density=0.0)
    with pytest.raises(ValueError, match="^extra_message_rates"):
        ArduSubSettings(extra_message_rates=(("NOT_A_MESSAGE", 1.0),))
    with pytest.raises(ValueError, match="^heartbeat_rate_hz"):
        ArduSubSettings(heartbeat_rate_hz=math.inf)
    settings = ArduSubSettings(pressure_message="SCALED_PRESSURE", extra_message_rates=(("SIM_STATE", 5.0),))
    rates = settings.message_rates()
    assert rates["SCALED_PRESSURE"] == 10.0 and rates["SIM_STATE"] == 5.0 and rates["SCALED_IMU"] == 50.0
    assert MODES["GUIDED"] == 4 and MODES["MANUAL"] == 19 and MODES["POSHOLD"] == 16
