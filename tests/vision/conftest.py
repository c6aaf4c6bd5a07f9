"""Shared scenes and rendered sequences of the vision tests."""

from __future__ import annotations

import pytest

from merrow.frames import Pose
from merrow.sim.scene import Scene
from merrow.sim.sensor_settings import StereoRenderSettings
from merrow.sim.stereo_recording import render_sequence
from merrow.sim.stereo_render import StereoRenderer
from merrow.sim.structures import GravityBase, HarbourWall, seabed_mesh, structure_mesh
from merrow.types import Bounds, PoseSettings
from merrow.vision.camera import StereoCameraSettings
from merrow.vision.sources import StereoPair

WATER_DEPTH = 14.0
# The camera looks 15 deg down, as on an inspection ROV, so the seabed is in view too.
TILTED = StereoCameraSettings(mount=PoseSettings(position=(0.2, 0.05, 0.1), rpy_deg=(0.0, -15.0, 0.0)))


def wall_scene() -> Scene:
    """A 100 m wall whose face is the plane x = 0 (facing -x), over the seabed at 14 m."""
    wall = HarbourWall(position=(0.0, 0.0, WATER_DEPTH), yaw_deg=180.0, length=100.0, height=WATER_DEPTH, thickness=2.0)
    bounds = Bounds(min=(-30.0, -50.0, 0.0), max=(0.0, 50.0, WATER_DEPTH))
    return Scene({"wall": structure_mesh(wall)}, WATER_DEPTH, seabed_mesh(WATER_DEPTH, bounds))


@pytest.fixture(scope="session")
def scene() -> Scene:
    return wall_scene()


@pytest.fixture(scope="session")
def cone_scene() -> Scene:
    # A gravity base: at 7 m depth its cone has a radius of about 3.8 m.
    base = GravityBase(position=(0.0, 0.0, WATER_DEPTH))
    bounds = Bounds(min=(-20.0, -20.0, 0.0), max=(20.0, 20.0, WATER_DEPTH))
    return Scene({"base": structure_mesh(base)}, WATER_DEPTH, seabed_mesh(WATER_DEPTH, bounds))


@pytest.fixture(scope="session")
def tilted_camera() -> StereoCameraSettings:
    return TILTED


@pytest.fixture(scope="session")
def recorded_sequence(scene: Scene) -> list[StereoPair]:
    """A small recorded-style sequence: 6 pairs at 5 Hz moving along the wall at 0.5 m/s."""
    renderer = StereoRenderer(scene, StereoRenderSettings(), TILTED, seed=11)
    times = [0.2 * k for k in range(6)]
    poses = [Pose([-3.0, 0.1 * k, 8.0], [0.0, 0.0, 0.02 * k]) for k in range(6)]
    return render_sequence(renderer, times, poses)
