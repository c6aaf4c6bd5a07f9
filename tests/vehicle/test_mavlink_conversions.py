"""Unit and frame conversions between merrow and MAVLink, checked against pymavlink's definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from merrow.frames import Pose
from merrow.types import ReferenceSample, VehicleState
from merrow.vehicle import mavlink_conversions as conv


def test_imu_milli_g_and_milli_rad_become_si_with_gravity_reading_up() -> None:
    msg = mav.MAVLink_scaled_imu_message(1000, 0, 0, -1000, 100, -200, 300, 0, 0, 0, 0)
    sample = conv.imu_from_message(2.0, msg)
    assert sample.specific_force == pytest.approx([0.0, 0.0, -conv.GRAVITY])
    assert sample.angular_velocity == pytest.approx([0.1, -0.2, 0.3])
    assert sample.t == 2.0


def test_depth_and_pressure_are_inverse_and_use_rho_g() -> None:
    # 10 m of sea water (1025 kg/m^3) adds 1025 * 9.80665 * 10 Pa = 1005.18 hPa.
    assert conv.pressure_from_depth(10.0, 1013.25, 1025.0) == pytest.approx(1013.25 + 1005.18, abs=0.01)
    for depth in (-0.3, 0.0, 2.5, 100.0):
        p = conv.pressure_from_depth(depth, 1000.0, 997.0)
        assert conv.depth_from_pressure(p, 1000.0, 997.0) == pytest.approx(depth)
    # fresh water reads deeper than sea water for the same pressure
    assert conv.depth_from_pressure(1100.0, 1000.0, 997.0) > conv.depth_from_pressure(1100.0, 1000.0, 1025.0)


def test_covariance_upper_triangle_round_trips_and_is_row_major() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(6, 6))
    cov = a @ a.T
    upper = conv.covariance_to_upper(cov, 6)
    assert len(upper) == 21
    assert upper[:6] == pytest.approx(cov[0, :])  # first row complete
    assert upper[6] == pytest.approx(cov[1, 1])
    assert upper[-1] == pytest.approx(cov[5, 5])
    assert conv.covariance_from_upper(upper, 6) == pytest.approx(cov)
    unknown = conv.covariance_to_upper(None, 6)
    assert math.isnan(unknown[0]) and conv.covariance_from_upper(unknown, 6) is None


def test_geodetic_offsets_give_ned_metres() -> None:
    origin = (-35.0, 149.0, 10.0)
    north = conv.ned_from_geodetic(-35.0 + 1e-5, 149.0, 10.0, origin)
    east = conv.ned_from_geodetic(-35.0, 149.0 + 1e-5, 7.0, origin)
    assert north == pytest.approx([1.113, 0.0, 0.0], abs=1e-3)
    assert east == pytest.approx([0.0, 1.113 * math.cos(math.radians(35.0)), 3.0], abs=1e-3)


def test_wrench_maps_to_manual_control_axes_with_500_centred_up_positive_z() -> None:
    limits = conv.WrenchLimits(surge=40.0, sway=20.0, heave=30.0, yaw=10.0)
    assert conv.manual_control_axes(np.zeros(6), limits) == (0, 0, 500, 0)
    # half surge forward, full sway right, 15 N down (FRD +Z), yaw clockwise 2.5 N m
    assert conv.manual_control_axes([20.0, 20.0, 15.0, 1.0, 1.0, 2.5], limits) == (500, 1000, 250, 250)
    # an upward force raises z above 500; beyond the limits it clips
    assert conv.manual_control_axes([-400.0, -40.0, -300.0, 0, 0, -50.0], limits) == (-1000, -1000, 1000, -1000)


def test_clock_sync_fits_offset_and_rate_from_round_trips() -> None:
    sync = conv.ClockSync()
    for i in range(12):
        local = 100.0 + i
        delay = 0.002 + 0.001 * (i % 3)
        remote = 5.0 + 4.0 * (local + delay / 2 - 100.0)  # a SITL at speed-up 4
        sync.add_round_trip(local, local + delay, remote)
    assert sync.rate == pytest.approx(4.0, rel=1e-6)
    assert sync.to_local(5.0 + 4.0 * 3.0) == pytest.approx(103.0, abs=1e-6)
    assert sync.to_remote(sync.to_local(42.0)) == pytest.approx(42.0)
    # a reboot (remote clock back to near zero) restarts the fit
    sync.add_round_trip(200.0, 200.002, 0.5)
    assert sync.rate == 1.0 and sync.to_local(0.5) == pytest.approx(200.001)


def test_clock_sync_without_round_trips_takes_arrival_as_measurement_time() -> None:
    sync = conv.ClockSync()
    with pytest.raises(RuntimeError):
        sync.to_local(1.0)
    sync.observe(50.0, 3.0)
    assert not sync.synchronised and sync.to_local(4.0) == pytest.approx(51.0)


def test_world_velocity_rotates_body_velocity() -> None:
    state = VehicleState(eta=np.array([0, 0, 0, 0, 0, math.pi / 2]), nu=np.array([1.0, 0, 0, 0, 0, 0]))
    assert conv.world_velocity(state) == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)
    assert Pose.from_eta(state.eta).rotation @ np.array([1.0, 0, 0]) == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)


def test_type_masks_match_the_mavlink_bits() -> None:
    assert conv.TYPE_MASK_POSITION_VELOCITY == 0x01C0
    assert conv.TYPE_MASK_POSITION | mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE == 0x0DF8
    ref = ReferenceSample(0.0, np.array([1, 2, 3, 7.0]), np.zeros(4), np.zeros(4))
    msg = conv.position_target_message(ref, 0, 1, 1, conv.TYPE_MASK_POSITION_VELOCITY)
    assert msg.yaw == pytest.approx(7.0 - 2 * math.pi)  # wrapped into [-pi, pi]
