"""A camera on a tilt servo looks where the vehicle goes: the pitch rule, and a climb it makes possible."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merrow.config import load_vehicle
from merrow.control.vehicle_model import VehicleModel
from merrow.frames import Pose
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.planner.camera_aim import CameraAim, CameraAimSettings
from merrow.planner.engine import AutonomyEngine
from merrow.planner.operators import NoOperator
from merrow.planner.replanning import MotionMode
from merrow.planner.settings import AutonomySettings, MappingSettings, MotionSettings
from merrow.sim.depth_camera import DepthCamera
from merrow.sim.scene import Scene
from merrow.sim.sensor_settings import CameraTiltSettings, DepthCameraSettings
from merrow.sim.structures import HarbourWall, seabed_mesh, structure_mesh
from merrow.types import Bounds, PoseSettings, VehicleState

REST = math.radians(-25.0)
HALF_FOV = math.radians(32.0)
LIMITS = (math.radians(-45.0), math.radians(45.0))
AIM = CameraAim(CameraAimSettings(view_margin=0.1), REST, HALF_FOV, LIMITS)


def test_level_travel_and_nearby_aims_leave_the_camera_at_rest() -> None:
    assert AIM.pitch_towards(np.array([3.0, 1.0, 0.5])) == pytest.approx(REST)
    assert AIM.pitch_towards(np.array([0.0, 0.0, -0.3])) == pytest.approx(REST)  # closer than min_distance
    assert AIM.pitch_towards(None) == pytest.approx(REST)


def test_a_climb_tilts_the_camera_just_enough_to_see_it_within_the_servo_limits() -> None:
    reach = HALF_FOV - 0.1
    up_20 = np.array([math.cos(math.radians(20.0)), 0.0, -math.sin(math.radians(20.0))]) * 4.0
    assert AIM.pitch_towards(up_20) == pytest.approx(math.radians(20.0) - reach)  # the aim 0.1 rad inside the top edge
    assert AIM.pitch_towards(np.array([0.0, 0.0, -4.0])) == pytest.approx(LIMITS[1])  # straight up: as far as it goes
    assert AIM.pitch_towards(np.array([0.0, 0.0, 4.0])) == pytest.approx(LIMITS[0])  # straight down
    fixed = CameraAim(CameraAimSettings(), REST, HALF_FOV, (REST, REST))
    off = CameraAim(CameraAimSettings(enabled=False), REST, HALF_FOV, LIMITS)
    assert fixed.fixed and off.fixed
    assert fixed.pitch_towards(np.array([0.0, 0.0, -4.0])) == off.pitch_towards(np.array([0.0, 0.0, -4.0])) == REST


def _climb(tilt: CameraTiltSettings | None) -> tuple[AutonomyEngine, DepthCamera, MotionMode]:
    """A vehicle at 30 m in open water (a wall 9 m ahead) is sent 3 m up and ahead: what it can plan after looking."""
    wall = HarbourWall(position=(0.0, 0.0, 60.0), yaw_deg=180.0, length=100.0, height=55.0, thickness=2.0)
    bounds = Bounds(min=(-20.0, -10.0, 20.0), max=(0.0, 10.0, 40.0))
    scene = Scene({"wall": structure_mesh(wall)}, 60.0, seabed_mesh(60.0, bounds))
    settings = DepthCameraSettings(mount=PoseSettings(position=(0.2, 0.0, 0.05), rpy_deg=(0.0, -25.0, 0.0)), tilt=tilt)
    camera = DepthCamera(settings, scene, seed=0)
    start = VehicleState(eta=np.array([-9.0, 0.0, 30.0, 0.0, 0.0, 0.0]))
    engine = AutonomyEngine(
        AutonomySettings(),
        MappingSettings(),
        MotionSettings(),
        operator=NoOperator(),
        model=VehicleModel(load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml")),
        intrinsics=camera.intrinsics,
        camera_mount=camera.rest,
        camera_pitch_limits=camera.pitch_limits if tilt is not None else None,
        bounds=bounds,
        start=start,
    )
    goal = np.array([-6.0, 0.0, 27.0, 0.0])
    body = Pose.from_eta(start.eta)
    engine.update_world()
    for k in range(40):  # 4 s holding station: the servo slews, the camera keeps taking frames
        t = 0.1 * k
        engine.estimate = start
        if k == 0:
            engine.go(goal)  # unseen water above: the vehicle turns to face it and its camera aims at it
        camera.command_pitch(engine.camera_pitch(t))
        frame = camera.capture(t, body)
        assert frame.mount is not None
        engine.ingest_depth(frame, body.compose(frame.mount))
    engine.update_world()
    return engine, camera, engine.motion.set_goal(4.0, goal, np.array([-9.0, 0.0, 30.0, 0.0])).mode


def test_a_camera_that_tilts_up_clears_the_water_above_so_the_vehicle_can_climb() -> None:
    engine, camera, mode = _climb(CameraTiltSettings())
    assert engine.loop.look_at == pytest.approx([-6.0, 0.0, 27.0])  # the goal beyond the edge of the seen water
    # the goal, 45 degrees up, is now inside the view (with the margin), not just at its edge
    half_fov = engine.camera_aim.half_fov
    assert camera.pitch + half_fov - 0.35 == pytest.approx(math.radians(45.0))
    assert mode is MotionMode.FOLLOWING


def test_a_fixed_camera_pitched_down_never_sees_above_and_the_climb_is_refused() -> None:
    engine, camera, mode = _climb(None)
    assert camera.pitch == pytest.approx(math.radians(-25.0))
    assert mode is MotionMode.HOLDING
