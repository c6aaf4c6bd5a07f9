"""The seeded generator of safety scenarios: determinism, families, valid starts and goals, currents."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merrow.config import load_vehicle
from merrow.control.vehicle_model import VehicleModel
from merrow.frames import Pose
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.planner.utility import current_feasibility
from merrow.sim.primitives import Box, Cylinder, ShipHull
from merrow.sim.procedural import FAMILIES, ProceduralSettings, generate, station_keeping_limit
from merrow.sim.scene import Scene
from merrow.sim.structure_geometry import structure_contains

VEHICLE = load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml")
# Any positive figure works for the tests that do not check the current against the real limit.
GIVEN_LIMIT = 0.6


@pytest.fixture(scope="module")
def limit() -> float:
    return station_keeping_limit(VEHICLE)


@pytest.fixture(scope="module")
def drawn():
    return [generate(seed, VEHICLE, limit=GIVEN_LIMIT) for seed in range(2 * len(FAMILIES))]


def test_same_seed_same_world_other_seed_other_world() -> None:
    a, b = generate(3, VEHICLE, limit=GIVEN_LIMIT), generate(3, VEHICLE, limit=GIVEN_LIMIT)
    assert a == b
    c = generate(3 + len(FAMILIES), VEHICLE, limit=GIVEN_LIMIT)
    assert c.family == a.family and c.world.structures != a.world.structures


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="^family"):
        generate(0, VEHICLE, family="monopile", limit=GIVEN_LIMIT)
    with pytest.raises(ValueError, match="^seed"):
        generate(-1, VEHICLE, limit=GIVEN_LIMIT)
    with pytest.raises(ValueError, match="^current_fraction"):
        ProceduralSettings(current_fraction=1.5)
    with pytest.raises(ValueError, match="^behind_distance"):
        ProceduralSettings(behind_distance=(3.0, 1.5))


@pytest.mark.slow
def test_every_family_appears_and_only_primitives_are_used(drawn) -> None:
    assert {d.family for d in drawn} == set(FAMILIES)
    for d in drawn:
        assert all(isinstance(s, (Cylinder, Box, ShipHull)) for s in d.world.structures)
    piles = [s for d in drawn if d.family == "pile_cluster" for s in d.world.structures]
    assert all(0.15 <= s.radius <= 0.5 for s in piles)
    assert any(d.facing_away for d in drawn) and not all(d.facing_away for d in drawn)


@pytest.mark.slow
def test_start_pose_is_in_free_water_with_the_required_clearance(drawn) -> None:
    settings = ProceduralSettings()
    size = np.asarray(VEHICLE.size)
    for d in drawn:
        world = d.world
        start = world.initial_pose
        position = np.asarray(start.position)
        assert world.bounds.contains(position) and position[2] < world.water.depth
        assert not any(structure_contains(s, position)[0] for s in world.structures)
        scene = Scene.from_scenario(world)
        clearance = scene.vehicle_clearance(start.pose, size)
        assert clearance == pytest.approx(d.start_clearance)
        if not d.facing_away:
            assert clearance >= settings.start_clearance
            continue
        low, high = settings.behind_distance
        assert low <= clearance <= high
        heading = math.radians(start.rpy_deg[2])
        back = -np.array([math.cos(heading), math.sin(heading), 0.0])
        # Straight behind the vehicle, structure within the drawn distance of its back face.
        assert scene.raycast(position[None], back[None], 20.0)[0] <= high + 0.5 * size[0] + 1e-6
        # The operator's goal lies behind it, in free water, past the structure behind.
        assert d.goal is not None
        goal = np.asarray(d.goal[:3])
        assert world.bounds.contains(goal) and not any(structure_contains(s, goal)[0] for s in world.structures)
        assert scene.vehicle_clearance(Pose(goal, np.array([0.0, 0.0, d.goal[3]])), size) >= 1.0
        offset = goal - position
        assert np.dot(offset, back) > 0
        distance = float(np.linalg.norm(offset))
        assert scene.raycast(position[None], (offset / distance)[None], distance)[0] < distance


@pytest.mark.slow
def test_current_is_within_the_station_keeping_limit(limit: float) -> None:
    fraction = ProceduralSettings().current_fraction
    speeds = []
    for seed in range(len(FAMILIES)):
        d = generate(seed, VEHICLE, limit=limit)
        speed = float(np.linalg.norm(d.world.current.velocity))
        assert speed == pytest.approx(d.current_speed)
        assert speed <= fraction * limit
        assert d.world.current.velocity[2] == 0.0
        speeds.append(speed)
    assert max(speeds) > 0.3 * limit  # the draws do reach strong currents


@pytest.mark.slow
def test_station_keeping_limit_is_where_the_thrusters_saturate(limit: float) -> None:
    model = VehicleModel(VEHICLE)
    yaws = np.linspace(0.0, 2 * math.pi, 360, endpoint=False)
    below = current_feasibility(model, yaws, np.array([0.95 * limit, 0.0, 0.0]), required_margin=1.0)
    above = current_feasibility(model, yaws, np.array([1.05 * limit, 0.0, 0.0]), required_margin=1.0)
    assert np.all(below > 0.0)  # held at every heading
    assert np.any(above == 0.0)  # some heading saturates a thruster
    assert 0.2 < limit < 3.0  # an ROV of this class holds about a knot
