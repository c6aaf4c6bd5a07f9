"""ArduSub SITL flying merrow's simulator through ArduPilot's JSON external physics.

One physics process and one SITL (``--model JSON``, instance ``MERROW_JSON_SITL_INSTANCE``,
default 20) for the module: ArduSub boots on merrow's plant, its own view of the
vehicle (SIM_STATE, ATTITUDE, pressure depth) agrees with the plant's truth, and a
MANUAL_CONTROL thrust command in STABILIZE moves the plant the commanded way.
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Iterator

import numpy as np
import pytest

from merrow.config import default_mission_path, load_mission
from merrow.sim.ardupilot_json import OFFSET_WINDOW, JsonBridgeSettings, JsonPhysics, sitl_parameters
from merrow.sim.ardupilot_json_process import ArduSubInTheLoop, JsonPhysicsProcess
from merrow.types import AttitudeSample, DepthFrame, PressureDepthSample, VisualOdometrySample
from merrow.vehicle import mavlink_conversions as conv
from merrow.vehicle.ardusub import ArduSubVehicle
from merrow.vehicle.ardusub_settings import MANUAL_WRENCH_PARAMETERS, ArduSubSettings
from merrow.vehicle.interface import VehicleInterface, WrenchCommand
from merrow.vehicle.sitl import ArduSubSitl
from tests.vehicle.conftest import require_sitl

pytestmark = pytest.mark.slow

BRIDGE = JsonBridgeSettings()


@pytest.fixture(scope="module")
def loop() -> Iterator[ArduSubInTheLoop]:
    require_sitl()
    scenario = load_mission(default_mission_path()).scenario
    instance = int(os.environ.get("MERROW_JSON_SITL_INSTANCE", "20"))
    sitl = ArduSubSitl(instance, model="JSON", parameters=(*sitl_parameters(BRIDGE), *MANUAL_WRENCH_PARAMETERS))
    physics = JsonPhysicsProcess(functools.partial(JsonPhysics, scenario, BRIDGE), sitl.json_port)
    try:
        sitl.start()
        autopilot = ArduSubVehicle(
            ArduSubSettings(
                connection=sitl.connection,
                command_path="manual",
                pressure_message="SCALED_PRESSURE",  # SITL's water-pressure sensor is baro 1
                extra_message_rates=(("SIM_STATE", 20.0), ("SERVO_OUTPUT_RAW", 10.0)),
                wrench_limits=conv.WrenchLimits(surge=100.0, sway=100.0, heave=100.0, yaw=20.0),
            )
        )
        assert autopilot.wait_connected(30.0), sitl.log_tail()
        yield ArduSubInTheLoop(autopilot, physics)
        autopilot.close()
    finally:
        sitl.stop()
        physics.close()


def _run(v: ArduSubInTheLoop, seconds: float, wrench: np.ndarray | None = None) -> list[object]:
    out: list[object] = []
    end = time.monotonic() + seconds
    while (now := time.monotonic()) < end:
        out.extend(v.poll(now))
        if wrench is not None:
            v.send(WrenchCommand(now, wrench))
        time.sleep(0.05)
    return out


def test_ardusub_runs_on_the_json_physics_and_sees_its_truth(loop: ArduSubInTheLoop) -> None:
    assert isinstance(loop, VehicleInterface)
    _run(loop, 2.0)
    first = loop.physics.latest()
    assert first is not None
    messages = _run(loop, 6.0)
    last = loop.physics.latest()
    assert last is not None
    # Lock-step: every frame is one 1/400 s physics step, and SITL never runs the physics
    # ahead of the wall clock. How close to real time a machine keeps it is a speed
    # figure (benchmarks/runtime_sitl.py reports the frame rate), not a test.
    steps = last.frames - first.frames
    assert steps > 0
    assert (last.t - first.t) / steps == pytest.approx(1.0 / BRIDGE.rate_hz, rel=0.01)
    real_time_factor = (last.t - first.t) / (last.wall - first.wall)
    assert real_time_factor < 1.2

    # SITL's own physics state is the plant's (the current drifts it: compare at one time)
    arrival, sim_state = loop.autopilot.latest("SIM_STATE")  # type: ignore[attr-defined, misc]
    truth = min(loop.physics.states, key=lambda s: abs(s.wall - arrival))
    position = conv.ned_from_geodetic(
        sim_state.lat_int * 1e-7,
        sim_state.lon_int * 1e-7,
        sim_state.alt,
        (
            -35.363261,
            149.165230,
            0.0,
        ),
    )
    assert np.linalg.norm(position - truth.eta[:3]) < 0.1, (position, truth.eta)
    assert np.allclose([sim_state.roll, sim_state.pitch], truth.eta[3:5], atol=0.01)
    assert abs(np.remainder(sim_state.yaw - truth.eta[5] + np.pi, 2 * np.pi) - np.pi) < 0.01

    # ArduSub's sensors: the plant's roll and pitch (a drawn vehicle trims off level), its
    # depth from the pressure sensor
    attitude = [m for m in messages if isinstance(m, AttitudeSample)]
    depth = [m for m in messages if isinstance(m, PressureDepthSample)]
    assert len(attitude) > 50 and len(depth) > 20
    states = list(loop.physics.states)
    walls = np.array([s.wall for s in states])
    plant = np.array([states[int(np.argmin(np.abs(walls - m.t)))].eta[3:5] for m in attitude])
    assert np.all(np.abs(np.array([m.rpy[:2] for m in attitude]) - plant) < 0.02)
    assert depth[-1].depth == pytest.approx(last.eta[2], abs=0.15)  # 32 m down
    # and the sensors ArduSub does not carry, from the same plant, on the runtime's clock
    frames = [m for m in messages if isinstance(m, DepthFrame)]
    odometry = [m for m in messages if isinstance(m, VisualOdometrySample)]
    assert len(frames) >= 20 and len(odometry) >= 20  # 5 Hz each
    # Stamped by the quickest frame of the last OFFSET_WINDOW physics seconds: on a machine
    # that keeps the physics behind real time, that clock offset lags by the drift over
    # the window.
    drift = max(0.0, 1.0 / real_time_factor - 1.0) * OFFSET_WINDOW
    lag = time.monotonic() - frames[-1].t
    assert -0.1 < lag < 1.0 + drift, (lag, real_time_factor, last.t, last.wall)
    assert np.linalg.norm(frames[-1].camera_pose.position - last.eta[:3]) < 1.0


def test_a_manual_control_thrust_moves_the_plant_the_commanded_way(loop: ArduSubInTheLoop) -> None:
    v = loop.autopilot
    end = time.monotonic() + 30.0
    while not v.arm(True):
        assert time.monotonic() < end, v.statustexts[-5:]  # type: ignore[attr-defined]
        _run(loop, 1.0)
    assert v.set_mode("STABILIZE")  # ArduSub levels the vehicle; the sticks are thrust
    _run(loop, 1.0)
    before = loop.physics.latest()
    assert before is not None
    _run(loop, 4.0, np.array([40.0, 0.0, 0.0, 0.0, 0.0, 0.0]))  # forward
    after = loop.physics.latest()
    assert after is not None
    heading = np.array([np.cos(before.eta[5]), np.sin(before.eta[5])])
    surge = float(np.dot(after.eta[:2] - before.eta[:2], heading))
    assert surge > 0.5, (before.eta, after.eta)
    assert np.all(np.abs(after.eta[3:5]) < 0.3), after.eta  # kept level by ArduSub
    # ArduSub's forward mix: the front horizontal motors below trim, the rear ones above
    assert after.pwm[0] < 1500 and after.pwm[1] < 1500 and after.pwm[2] > 1500 and after.pwm[3] > 1500, after.pwm

    before = after
    _run(loop, 4.0, np.array([0.0, 0.0, 40.0, 0.0, 0.0, 0.0]))  # down
    after = loop.physics.latest()
    assert after is not None
    assert after.eta[2] - before.eta[2] > 0.3, (before.eta, after.eta)
    _run(loop, 1.0, np.zeros(6))
    v.arm(False)
