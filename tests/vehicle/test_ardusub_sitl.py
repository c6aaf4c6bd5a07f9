"""The ArduSub adapter against ArduPilot's real ArduSub (SITL), not a mock.

One SITL process for the module; the tests run in order on it: streams and conversions,
external navigation (parameters, reboot, GUIDED refused then accepted), a ruckig
reference flown through GUIDED position targets, the wrench path in MANUAL, a camera
pitch on ArduSub's mount servo, ArduSub's
GCS-heartbeat failsafe, merrow's own link-loss detection, and reconnecting.

The external navigation fed to ArduSub's EKF3 is SITL's physics state (SIM_STATE),
standing in for an external positioning sensor (SITL has none); ArduSub's GPS is off.
"""

from __future__ import annotations

import math
import os
import signal
import time
from collections import Counter

import numpy as np
import pytest

from merrow.control.trajectory import MotionLimits, RuckigTrajectory
from merrow.types import AttitudeSample, ImuSample, PressureDepthSample, ReferenceSample
from merrow.vehicle.ardusub import ArduSubVehicle
from merrow.vehicle.ardusub_settings import (
    EXTERNAL_NAVIGATION_PARAMETERS,
    MANUAL_WRENCH_PARAMETERS,
    ArduSubSettings,
)
from merrow.vehicle.interface import CameraPitchCommand, SetpointCommand, VehicleInterface, WrenchCommand
from merrow.vehicle.mavlink_conversions import WrenchLimits
from merrow.vehicle.sitl import HOME, ArduSubSitl, TruthNavigation, feed_navigation, fly_reference, truth_state

pytestmark = pytest.mark.slow

MAV_RESULT_FAILED = 4
MAV_RESULT_ACCEPTED = 0
MAV_CMD_DO_MOUNT_CONTROL = 205
MAV_CMD_DO_SET_MODE = 176


def _settings(sitl: ArduSubSitl, **overrides: object) -> ArduSubSettings:
    base: dict[str, object] = {
        "connection": sitl.connection,
        "pressure_message": "SCALED_PRESSURE",  # SITL's water-pressure sensor is baro 1
        "extra_message_rates": (("SIM_STATE", 20.0),),
        "command_timeout_s": 3.0,
    }
    base.update(overrides)
    return ArduSubSettings(**base)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def vehicle(sitl: ArduSubSitl) -> ArduSubVehicle:
    v = ArduSubVehicle(_settings(sitl))
    assert v.wait_connected(20.0), sitl.log_tail()
    return v


def _run(v: ArduSubVehicle, seconds: float, feed: bool = False) -> list[object]:
    out: list[object] = []
    last = -np.inf
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out.extend(v.poll(time.monotonic()))
        if feed:
            last = feed_navigation(v, last, 20.0)
        time.sleep(0.002)
    return out


def _truth(v: ArduSubVehicle) -> np.ndarray:
    latest = v.latest("SIM_STATE")
    assert latest is not None
    return truth_state(latest[0], latest[1]).eta


def test_streams_arrive_at_the_requested_rates_and_convert_plausibly(vehicle: ArduSubVehicle) -> None:
    assert isinstance(vehicle, VehicleInterface)
    _run(vehicle, 1.0)  # let the requested rates take effect
    window = 4.0
    messages = _run(vehicle, window)
    kinds = Counter(type(m).__name__ for m in messages)
    rates = {k: n / window for k, n in kinds.items()}
    s = vehicle.settings
    assert 0.7 * s.imu_rate_hz <= rates["ImuSample"] <= 1.3 * s.imu_rate_hz, rates
    assert 0.7 * s.attitude_rate_hz <= rates["AttitudeSample"] <= 1.3 * s.attitude_rate_hz, rates
    assert 0.7 * s.pressure_rate_hz <= rates["PressureDepthSample"] <= 1.3 * s.pressure_rate_hz, rates

    imu = [m for m in messages if isinstance(m, ImuSample)]
    force = np.mean([m.specific_force for m in imu], axis=0)
    assert np.linalg.norm(force) == pytest.approx(9.81, rel=0.02)  # gravity, reading up (-z FRD)
    assert force[2] < -9.5
    att = [m for m in messages if isinstance(m, AttitudeSample)]
    assert np.all(np.abs([m.rpy[:2] for m in att]) < 0.1)  # floating level at the surface
    depth = [m for m in messages if isinstance(m, PressureDepthSample)]
    true_depth = _truth(vehicle)[2]
    assert abs(depth[-1].depth) < 0.5  # at the surface
    assert depth[-1].depth == pytest.approx(true_depth, abs=0.05)
    times = [m.t for m in imu]
    assert np.all(np.diff(times) > 0)
    arrival = vehicle.latest("SCALED_IMU")
    assert arrival is not None and abs(arrival[0] - times[-1]) < 0.2  # the clocks agree
    assert vehicle.status(time.monotonic()).link == "connected"


def test_external_navigation_parameters_then_guided_refused_without_position_and_accepted_with_it(
    vehicle: ArduSubVehicle,
) -> None:
    for name, value in EXTERNAL_NAVIGATION_PARAMETERS:
        assert vehicle.set_parameter(name, value), name
    assert vehicle.reboot()  # GPS1_TYPE and VISO_TYPE take effect at boot
    assert vehicle.wait_connected(30.0)
    for name, value in EXTERNAL_NAVIGATION_PARAMETERS:
        assert vehicle.get_parameter(name) == value, name
    _run(vehicle, 1.0)
    assert vehicle.latest("SIM_STATE") is not None  # the streams were requested again after the reboot

    end = time.monotonic() + 25.0
    while not vehicle.arm(True):
        assert time.monotonic() < end, vehicle.statustexts[-5:]
        _run(vehicle, 1.0)
    assert not vehicle.set_mode("GUIDED")  # no GPS, no external navigation yet
    assert vehicle.last_ack(MAV_CMD_DO_SET_MODE) == MAV_RESULT_FAILED

    vehicle.set_origin(*HOME)
    end = time.monotonic() + 25.0
    while not vehicle.set_mode("GUIDED"):
        assert time.monotonic() < end, vehicle.statustexts[-5:]
        _run(vehicle, 1.0, feed=True)
    assert any("external nav" in text for _, text in vehicle.statustexts)
    status = vehicle.status(time.monotonic())
    assert status.mode == "GUIDED" and status.armed


def test_a_ruckig_reference_is_tracked_through_guided_position_targets(vehicle: ArduSubVehicle) -> None:
    _run(vehicle, 1.0, feed=True)
    start = _truth(vehicle)
    goal = start[:3] + np.array([4.0, 3.0, 0.0])
    goal[2] = 2.0
    limits = MotionLimits(
        velocity=np.array([0.5, 0.5, 0.3, 0.3]), acceleration=np.array([0.3, 0.3, 0.2, 0.3]), jerk=np.ones(4)
    )
    waypoints = np.array([[*start[:3], start[5]], [*goal, start[5]]])
    trajectory = RuckigTrajectory.from_waypoints(waypoints, limits, start_time=time.monotonic() + 0.5)
    result = fly_reference(vehicle, trajectory, TruthNavigation(vehicle, 20.0), setpoint_rate_hz=10.0)
    assert len(result.errors) >= 5 * trajectory.duration  # LOCAL_POSITION_NED at ~10 Hz
    assert result.navigation_sent / result.duration >= 10.0
    assert result.rms <= 0.3, (result.rms, max(result.errors))
    assert result.truth_rms <= 0.3, result.truth_rms
    assert np.linalg.norm(_truth(vehicle)[:3] - goal) < 0.3


def test_the_wrench_path_drives_the_thrusters_in_manual(sitl: ArduSubSitl, vehicle: ArduSubVehicle) -> None:
    vehicle.close()
    manual = ArduSubVehicle(
        _settings(
            sitl,
            command_path="manual",
            parameters=MANUAL_WRENCH_PARAMETERS,
            wrench_limits=WrenchLimits(),
        )
    )
    assert manual.wait_connected(10.0)
    _run(manual, 0.5, feed=True)
    assert manual.set_mode("MANUAL")
    before = _truth(manual)
    end = time.monotonic() + 4.0
    last = -np.inf
    while time.monotonic() < end:
        manual.poll(time.monotonic())
        last = feed_navigation(manual, last, 20.0)
        manual.send(WrenchCommand(time.monotonic(), np.array([20.0, 0.0, 20.0, 0.0, 0.0, 0.0])))
        time.sleep(0.05)
    after = _truth(manual)
    heading = np.array([np.cos(before[5]), np.sin(before[5])])
    assert float(np.dot(after[:2] - before[:2], heading)) > 0.3  # surged forward
    assert after[2] - before[2] > 0.2  # went down
    reference = ReferenceSample(0.0, np.zeros(4), np.zeros(4), np.zeros(4))
    with pytest.raises(ValueError, match="^command"):
        manual.send(SetpointCommand(0.0, reference))  # a setpoint needs the guided path
    manual.close()


def test_a_camera_pitch_moves_ardusubs_mount_servo(sitl: ArduSubSitl, vehicle: ArduSubVehicle) -> None:
    # ArduSub's default Sub parameters drive the camera tilt on SERVO8 (function 7, mount
    # tilt) over MNT1_PITCH_MIN..MAX = -45..45 deg and SERVO8_MIN..MAX = 1100..1900 us.
    vehicle.close()  # SITL serves one link on its port
    v = ArduSubVehicle(_settings(sitl, extra_message_rates=(("SERVO_OUTPUT_RAW", 10.0),)))
    assert v.wait_connected(10.0)
    pwm = {}
    for degrees in (-30.0, 20.0):
        v.send(CameraPitchCommand(time.monotonic(), math.radians(degrees)))
        _run(v, 1.5)
        assert v.last_ack(MAV_CMD_DO_MOUNT_CONTROL) == MAV_RESULT_ACCEPTED
        latest = v.latest("SERVO_OUTPUT_RAW")
        assert latest is not None
        pwm[degrees] = latest[1].servo8_raw
    expected = {d: 1100.0 + (d + 45.0) / 90.0 * 800.0 for d in pwm}  # 1233 and 1678 us
    for d, measured in pwm.items():
        assert measured == pytest.approx(expected[d], abs=5.0), (pwm, expected)  # measured 1233, 1676
    v.close()


def test_ardusub_disarms_on_lost_gcs_heartbeats_and_merrow_sees_a_lost_link(sitl: ArduSubSitl) -> None:
    v = ArduSubVehicle(_settings(sitl))
    assert v.wait_connected(10.0)
    _run(v, 1.0, feed=True)
    assert v.set_mode("MANUAL") and v.arm(True)
    # A runtime that hangs sends no heartbeats: ArduSub's GCS failsafe (FS_GCS_TIMEOUT 5 s) disarms.
    stopped = time.monotonic()
    time.sleep(7.0)
    _run(v, 1.5)
    texts = [text for t, text in v.statustexts if t >= stopped]
    status = v.status(time.monotonic())
    assert not status.armed, texts
    assert any("GCS" in text or "heartbeat" in text.lower() for text in texts), texts
    # heartbeats resumed: the vehicle can be armed again
    _run(v, 1.5, feed=True)
    assert v.arm(True), v.statustexts[-5:]
    assert v.arm(False)

    # merrow's side: the autopilot's heartbeats stop (SITL frozen) -> the link is reported lost, then back.
    assert sitl.process is not None
    os.kill(sitl.process.pid, signal.SIGSTOP)
    try:
        time.sleep(v.settings.heartbeat_timeout_s + 1.0)
        assert v.status(time.monotonic()).link == "lost"
    finally:
        os.kill(sitl.process.pid, signal.SIGCONT)
    _run(v, 2.0)
    assert v.status(time.monotonic()).link == "connected"
    v.close()
    assert v.status(time.monotonic()).link == "closed"


def test_reconnects_after_a_closed_link_and_after_an_autopilot_reboot(sitl: ArduSubSitl) -> None:
    v = ArduSubVehicle(_settings(sitl))
    assert v.wait_connected(10.0)
    assert v.reboot()
    assert v.wait_connected(30.0)  # the TCP link dropped and was reopened by poll
    before = v.counts["SCALED_IMU"]
    messages = _run(v, 2.0)
    assert v.counts["SCALED_IMU"] > before and any(isinstance(m, ImuSample) for m in messages)
    v.close()
