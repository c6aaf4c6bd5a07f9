"""Never hit what has not been seen: thin structures the vehicle has not (fully) mapped.

Full missions (MPC + EKF, the default autonomy settings, the shipped BlueROV2 Heavy)
judged from the simulator's truth: no contact in the simulator's log, and the true
vehicle box keeps a positive distance to the true structure surface.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from merrow.config import ScenarioConfig, load_mission, load_vehicle
from merrow.frames import Pose
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.mission import MissionRunner
from merrow.planner.operators import Action, NoOperator, Operator, OperatorCommand, ScriptedOperator
from merrow.sim.currents import ConstantCurrentSettings
from merrow.sim.primitives import Cylinder
from merrow.sim.sensor_settings import DepthCameraSettings, SensorSuite
from merrow.sim.world import Water
from merrow.types import Bounds, PoseSettings

# Whole missions with the MPC and the EKF: far longer than the suite's 300 s default on a loaded machine.
MISSION_TIMEOUT_S = 1800

VEHICLE = load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml")
DEPTH = 12.0
# The shipped scenarios' camera: forward, 20 degrees down.
CAMERA = DepthCameraSettings(mount=PoseSettings(position=(0.2, 0.0, 0.05), rpy_deg=(0.0, -20.0, 0.0)))


def _pile(x: float, y: float, diameter: float, name: str) -> Cylinder:
    return Cylinder(name=name, start=(x, y, DEPTH + 0.5), end=(x, y, 2.0), radius=0.5 * diameter)


def _fly(
    name: str,
    structures: tuple[Cylinder, ...],
    bounds: Bounds,
    start: PoseSettings,
    current: tuple[float, float, float],
    time_limit: float,
    operator: Operator,
) -> MissionRunner:
    scenario = ScenarioConfig(
        name=name,
        vehicle=VEHICLE,
        water=Water(depth=DEPTH),
        bounds=bounds,
        initial_pose=start,
        structures=structures,
        current=ConstantCurrentSettings(velocity=current),
        sensors=SensorSuite(depth_camera=CAMERA),
    )
    base = load_mission(LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_inspection.yaml")
    config = dataclasses.replace(base, name=name, scenario=scenario, time_limit=time_limit, seed=0)
    assert config.control.controller == "mpc" and config.control.estimator == "ekf"
    runner = MissionRunner(config, operator=operator, seed=0)
    runner.run()
    return runner


def _true_clearance(runner: MissionRunner) -> float:
    """Smallest distance (m) of the true vehicle box to the true structures, at every 10th integration step."""
    sim = runner.simulator
    size = np.asarray(VEHICLE.size)
    return min(sim.scene.vehicle_clearance(Pose.from_eta(eta), size) for eta in sim.log.states["eta"][::10])


def _contacts(runner: MissionRunner) -> list[str]:
    return [f"{c.what} at t={c.t:.1f} s, {c.penetration:.3f} m" for c in runner.simulator.log.collisions]


@pytest.mark.slow
@pytest.mark.timeout(MISSION_TIMEOUT_S)
@pytest.mark.parametrize("diameter", [0.6, 1.0])
def test_goal_behind_an_unseen_pile_behind_the_vehicle_is_flown_without_touching_it(diameter: float) -> None:
    # The vehicle faces north; the pile is 2 m behind its back face (south), never in
    # the camera's view at the start; the operator sends it to the pile's far side.
    radius = 0.5 * diameter
    back_to_centre = 0.5 * VEHICLE.size[0]
    start = PoseSettings(position=(radius + 2.0 + back_to_centre, 0.0, 8.0), rpy_deg=(0.0, 0.0, 0.0))
    goal = np.array([-(radius + 3.0), 0.0, 8.0, 0.0])  # looking back north at the pile
    operator = ScriptedOperator([OperatorCommand(t=1.0, action=Action.INJECT, goal=goal)])
    runner = _fly(
        f"unseen_pile_{diameter}",
        (_pile(0.0, 0.0, diameter, "pile"),),
        Bounds((-7.0, -5.0, 3.0), (7.0, 5.0, DEPTH - 0.4)),
        start,
        (-0.1, 0.05, 0.0),  # a light current towards the pile
        60.0,
        operator,
    )
    assert not runner.simulator.log.collisions, _contacts(runner)
    assert _true_clearance(runner) > 0.0
    # It did fly the operator's goal (or towards it), and looked where it went: the pile is in the map.
    assert any(origin == "operator_inject" for _, _, origin in runner.engine.state.goals), runner.engine.state.events
    occupied = runner.engine.map.occupied_centers()
    assert len(occupied) and float(np.min(np.hypot(occupied[:, 0], occupied[:, 1]))) < radius + 0.3


@pytest.mark.slow
@pytest.mark.timeout(MISSION_TIMEOUT_S)
def test_mission_in_a_partly_seen_cluster_of_thin_piles_has_no_contact() -> None:
    # A 3 x 3 grid of 0.4 m piles 3 m apart; the vehicle starts outside one corner
    # looking along one row, so most of the cluster is hidden or beyond its view.
    piles = tuple(_pile(3.0 * i, 3.0 * j, 0.4, f"pile_{i}_{j}") for i in (-1, 0, 1) for j in (-1, 0, 1))
    start = PoseSettings(position=(-5.5, -3.0, 7.0), rpy_deg=(0.0, 0.0, 0.0))
    runner = _fly(
        "thin_pile_cluster",
        piles,
        Bounds((-6.5, -6.0, 3.0), (6.0, 6.0, DEPTH - 0.4)),
        start,
        (0.15, 0.1, 0.0),
        150.0,
        NoOperator(),
    )
    assert runner.t >= 30.0, "the mission ended before flying"  # it must have flown among the piles
    assert not runner.simulator.log.collisions, _contacts(runner)
    assert _true_clearance(runner) > 0.0
