"""The JSON physics without SITL: packets, ArduSub's motor layout on merrow's thrusters, the state SITL reads."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from merrow.config import load_scenario
from merrow.control.vehicle_model import GRAVITY, VehicleModel
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.sim.ardupilot_json import (
    ARDUSUB_FRAMES,
    JsonBridgeSettings,
    JsonPhysics,
    ServoPacket,
    encode_state,
    full_stick_wrench,
    motor_map,
    pack_servo_packet,
    parse_servo_packet,
    sitl_parameters,
    state_message,
)
from merrow.sim.currents import ConstantCurrentSettings
from merrow.sim.simulator import SimulatorSettings
from merrow.sim.truth import no_mismatch

SCENARIO = LAUNCH_CONFIGS_DIR / "scenarios" / "monopile.yaml"
OPEN_WATER = SimulatorSettings(depth_camera=False, contact=False, scene=False)


def _still_water():  # type: ignore[no-untyped-def]
    # The vehicle file flown exactly: these tests check the motor layout, not the mismatch.
    still = ConstantCurrentSettings(velocity=(0.0, 0.0, 0.0))
    return replace(load_scenario(SCENARIO), current=still, truth=no_mismatch())


def test_servo_packets_round_trip_and_foreign_datagrams_are_refused() -> None:
    for channels in (16, 32):
        packet = ServoPacket(400, 123456, tuple(range(1000, 1000 + channels)))
        data = pack_servo_packet(packet)
        assert len(data) == 8 + 2 * channels
        assert parse_servo_packet(data) == packet
    assert int.from_bytes(pack_servo_packet(ServoPacket(400, 0, (1500,) * 16))[:2], "little") == 18458
    assert parse_servo_packet(b"\x00" * 40) is None  # wrong magic
    assert parse_servo_packet(pack_servo_packet(ServoPacket(400, 0, (1500,) * 16))[:-2]) is None


def test_ardusub_heavy_motors_map_onto_the_bluerov2_heavy_thrusters() -> None:
    scenario = load_scenario(SCENARIO)
    model = VehicleModel(scenario.vehicle, scenario.water.density)
    names = [t.name for t in scenario.vehicle.thrusters]
    mapping = motor_map(model, "vectored_6dof")
    assert [names[j] for j, _ in mapping] == [
        "h_front_right",
        "h_front_left",
        "h_rear_right",
        "h_rear_left",
        "v_front_right",
        "v_front_left",
        "v_rear_right",
        "v_rear_left",
    ]
    with pytest.raises(ValueError, match="motor 5"):
        motor_map(model, "vectored")  # the 6-thruster frame does not fit 8 thrusters

    # ArduSub's mix of each pilot axis, turned into PWM and back into thrust by the bridge,
    # pushes merrow's vehicle along that axis (FRD: up is -Z) more than along any other;
    # what leaks into the others comes from the thrusters' forward/reverse asymmetry.
    full_scale = np.abs(model.thruster_matrix) @ model.thrust_max
    physics_settings = JsonBridgeSettings()
    factors = np.array(ARDUSUB_FRAMES["vectored_6dof"], dtype=float)
    axes = {"roll": (0, 3), "pitch": (1, 4), "yaw": (2, 5), "throttle": (3, 2), "forward": (4, 0), "lateral": (5, 1)}
    physics = JsonPhysics(_still_water(), physics_settings, simulator=OPEN_WATER, coverage_spacing=None)
    for axis, (column, wrench_index) in axes.items():
        output = 0.5 * factors[:, column]
        pwm = tuple(int(round(1500 + 400 * u)) for u in output) + (0,) * 8
        wrench = model.thruster_matrix @ physics.thrust_from_pwm(pwm)
        expected_sign = -1.0 if axis == "throttle" else 1.0
        assert np.sign(wrench[wrench_index]) == expected_sign, (axis, wrench)
        relative = np.abs(wrench) / full_scale
        assert np.argmax(relative) == wrench_index, (axis, wrench)


def test_pwm_to_thrust_uses_the_forward_and_reverse_limits_and_ignores_disabled_channels() -> None:
    physics = JsonPhysics(_still_water(), simulator=OPEN_WATER, coverage_spacing=None)
    model = physics.model
    pwm = [1500] * 16
    pwm[2] = 1900  # motor 3 (rear right, same direction as its thruster): full forward
    pwm[0] = 1900  # motor 1 (front right, opposite to its thruster): full reverse of it
    pwm[4] = 1300  # motor 5 (front right vertical, down): half up
    pwm[5] = 0  # disabled
    thrust = physics.thrust_from_pwm(tuple(pwm))
    assert thrust[2] == pytest.approx(model.thrust_max[2])
    assert thrust[0] == pytest.approx(model.thrust_min[0])
    assert thrust[4] == pytest.approx(0.5 * model.thrust_min[4])
    assert np.count_nonzero(thrust) == 3


def test_the_state_is_in_ardupilots_frames_and_sitls_parser_format() -> None:
    eta = np.array([1.0, 2.0, 3.0, 0.0, 0.0, np.pi / 2])  # heading east
    nu = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.1])
    message = state_message(7.5, eta, nu, np.zeros(6))
    assert message["timestamp"] == 7.5
    assert np.allclose(message["velocity"], [0.0, 0.5, 0.0], atol=1e-12)  # NED
    imu = message["imu"]
    assert isinstance(imu, dict)
    # at constant surge with a yaw rate: centripetal r * u to the right, gravity reading up
    assert np.allclose(imu["accel_body"], [0.0, 0.1 * 0.5, -GRAVITY])
    assert imu["gyro"] == [0.0, 0.0, 0.1]
    line = encode_state(message)
    assert line.startswith(b"\n") and line.endswith(b"\n")
    assert b": " not in line and b'"gyro":[' in line  # SITL reads the value right after the colon
    assert json.loads(line) == message


def test_frames_step_the_plant_and_a_repeated_frame_is_answered_without_stepping() -> None:
    physics = JsonPhysics(_still_water(), simulator=OPEN_WATER, coverage_spacing=None)
    start = physics.plant.sim.state.eta.copy()
    down = [1500] * 16
    for motor in range(4, 8):  # ArduSub's throttle mix at 40 % down (the vertical thrusters at CG height)
        down[motor] = int(1500 - 160 * ARDUSUB_FRAMES["vectored_6dof"][motor][3])
    times = []
    for count in range(800):  # 2 s at 400 Hz
        reply = physics.handle(pack_servo_packet(ServoPacket(400, count, tuple(down))))
        assert reply is not None
        times.append(json.loads(reply)["timestamp"])
    assert np.allclose(np.diff(times), 1.0 / 400)
    assert times[-1] == pytest.approx(2.0)
    again = physics.handle(pack_servo_packet(ServoPacket(400, 799, tuple(down))))
    assert again == reply and physics.repeated == 1 and physics.frames == 800
    moved = physics.plant.sim.state.eta - start
    assert moved[2] > 0.2 and np.all(np.abs(moved[:2]) < 0.1 * moved[2]), moved
    assert np.all(np.abs(moved[3:]) < 0.02), moved  # no roll, pitch or yaw from the heave
    assert physics.handle(b"not a servo packet") is None


def test_sitl_parameters_put_each_motor_on_its_channel() -> None:
    params = dict(sitl_parameters(JsonBridgeSettings(channels=(1, 2, 3, 4, 5, 6, 7, 9))))
    assert params["FRAME_CONFIG"] == 2
    assert params["SERVO1_FUNCTION"] == 33 and params["SERVO7_FUNCTION"] == 39 and params["SERVO9_FUNCTION"] == 40
    assert "SERVO8_FUNCTION" not in params


def test_full_stick_wrench_is_the_mean_of_the_thrusters_forward_and_reverse_pushes() -> None:
    scenario = load_scenario(SCENARIO)
    model = VehicleModel(scenario.vehicle, scenario.water.density)
    surge, sway, heave, yaw = full_stick_wrench(model, JsonBridgeSettings())
    horizontal = [t for t in scenario.vehicle.thrusters if t.direction[2] == 0]
    vertical = [t for t in scenario.vehicle.thrusters if t.direction[2] != 0]
    mean_push = [(t.max_forward + t.max_reverse) / 2 for t in horizontal]
    assert surge == pytest.approx(sum(p * abs(t.direction[0]) for p, t in zip(mean_push, horizontal, strict=True)))
    assert sway == pytest.approx(sum(p * abs(t.direction[1]) for p, t in zip(mean_push, horizontal, strict=True)))
    assert heave == pytest.approx(sum((t.max_forward + t.max_reverse) / 2 for t in vertical))
    assert yaw > 0


def test_forwarded_messages_are_stamped_with_the_quickest_frames_clock_offset() -> None:
    settings = JsonBridgeSettings(forward=("imu",))
    physics = JsonPhysics(_still_water(), settings, simulator=OPEN_WATER, coverage_spacing=None)
    dt = 1.0 / settings.rate_hz
    stamps: list[tuple[float, float]] = []
    for k in range(400):
        late = 0.2 if 200 <= k < 240 else 0.0  # a stall: these frames are answered 0.2 s late
        physics.handle(pack_servo_packet(ServoPacket(400, k, (1500,) * 16)), wall_time=100.0 + (k + 1) * dt + late)
        stamps += [(m.t, physics.t) for m in physics.take_messages()]
    assert len(stamps) > 30
    # each message (measured at the start of its frame) is stamped wall = 100 s + physics time
    assert all(abs(stamp - (100.0 + t - dt)) < 1e-9 for stamp, t in stamps), stamps[:3]
