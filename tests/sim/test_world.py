"""The simulator's settings stand alone: a world built in plain Python, checked on construction."""

from __future__ import annotations

from dataclasses import replace

import pytest

from merrow.config import load_vehicle
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.sim.currents import DepthProfileCurrentSettings, TidalCurrentSettings
from merrow.sim.sensor_settings import DepthCameraSettings, ImuSettings, SensorSuite
from merrow.sim.simulator import Simulator, SimulatorSettings
from merrow.sim.structures import Monopile, TestTank
from merrow.sim.world import IntegrationSettings, Water, World
from merrow.types import Bounds, PoseSettings


def _world() -> World:
    vehicle = load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml")
    return World(
        vehicle=vehicle,
        water=Water(depth=30.0),
        bounds=Bounds(min=(-20.0, -20.0, 1.0), max=(20.0, 20.0, 29.0)),
        initial_pose=PoseSettings(position=(-10.0, 0.0, 15.0)),
        structures=[Monopile(position=(0.0, 0.0, 30.0))],
    )


def test_a_world_without_yaml_runs_in_the_simulator() -> None:
    world = _world()
    assert world.structures == (Monopile(position=(0.0, 0.0, 30.0)),)
    assert world.sensors == SensorSuite() and world.simulation == IntegrationSettings()
    sim = Simulator(world, settings=SimulatorSettings(depth_camera=False))
    sim.setup()
    log = sim.run(1.0)
    assert log.imu.size == pytest.approx(100, abs=1)


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: Monopile(position=(0.0, 0.0, 30.0), pile_radius=-1.0), "pile_radius: expected numbers > 0"),
        (lambda: Monopile(position=(0.0, 0.0)), "position: expected 3 values"),
        (lambda: TestTank(position=(0.0, 0.0, 4.0), size=(12.0, 8.0, float("nan"))), "size: expected finite numbers"),
        (
            lambda: TidalCurrentSettings(max_speed=0.5, minor_axis_ratio=1.5),
            "minor_axis_ratio: expected numbers in [0.0, 1.0]",
        ),
        (
            lambda: DepthProfileCurrentSettings(depths=(0.0, 0.0), velocities=((0, 0, 0), (0, 0, 0))),
            "depths: expected strictly increasing",
        ),
        (lambda: DepthCameraSettings(min_range=5.0, max_range=4.0), "min_range: expected min_range < max_range"),
        (lambda: ImuSettings(rate=0.0), "rate: expected numbers > 0"),
        (lambda: Water(depth=30.0, density=800.0), "density: expected numbers in [900.0, 1100.0]"),
        (lambda: Water(depth=30.0, visibility=0.0), "visibility: expected numbers > 0"),
        (lambda: Water(depth=30.0, visibility=float("nan")), "visibility"),
        (lambda: IntegrationSettings(dt=0.5), "dt: expected numbers in (0.0, 0.1]"),
        (
            lambda: replace(_world(), initial_pose=PoseSettings(position=(50.0, 0.0, 15.0))),
            "initial_pose: position [50.0, 0.0, 15.0] lies outside bounds",
        ),
        (lambda: replace(_world(), structures=()), "structures: expected at least one structure"),
    ],
)
def test_bad_settings_name_their_field(build, message: str) -> None:
    with pytest.raises(ValueError) as info:
        build()
    assert str(info.value).startswith(message)
