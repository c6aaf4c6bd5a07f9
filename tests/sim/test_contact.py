"""Vehicle-structure contact: clear, touching with the right depth, seabed, buried boxes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merrow.config import Bounds, HarbourWallConfig, MonopileConfig, TestTankConfig as TankConfig
from merrow.frames import Pose
from merrow.sim.scene import Scene
from merrow.sim.structures import REVOLVE_SECTIONS, seabed_mesh, structure_mesh
from merrow.types import CollisionEvent

SIZE = (0.5, 0.4, 0.3)
DEPTH = 30.0


@pytest.fixture(scope="module")
def scene() -> Scene:
    pile = MonopileConfig(type="monopile", name="pile", position=(0.0, 0.0, DEPTH), pile_radius=3.0, transition_piece_radius=3.4, transition_piece_bottom_depth=10.0)
    wall = HarbourWallConfig(type="harbour_wall", name="quay", position=(0.0, 20.0, DEPTH), yaw_deg=-90.0, length=30.0, height=30.0, thickness=2.0)
    bounds = Bounds(min=(-25.0, -25.0, 1.0), max=(25.0, 25.0, 29.5))
    return Scene({"pile": structure_mesh(pile), "quay": structure_mesh(wall)}, DEPTH, seabed_mesh(DEPTH, bounds))


def test_clear_of_everything_is_none(scene: Scene) -> None:
    assert scene.vehicle_contact(0.0, Pose([-6.0, 0.0, 20.0]), SIZE) is None
    # Close but not touching: 5 cm from the pile, 5 cm above the seabed, 5 cm from the quay.
    assert scene.vehicle_contact(0.0, Pose([-3.30, 0.0, 20.0]), SIZE) is None
    assert scene.vehicle_contact(0.0, Pose([-10.0, 0.0, DEPTH - 0.2]), SIZE) is None
    assert scene.vehicle_contact(0.0, Pose([0.0, 19.75, 20.0]), SIZE) is None


def test_overlapping_the_pile_reports_it_with_the_penetration(scene: Scene) -> None:
    # Bow 10 cm into the pile (radius 3 m; the 96-gon's flats lie up to 1.6 mm inside).
    event = scene.vehicle_contact(4.25, Pose([-3.15, 0.0, 20.0]), SIZE)
    assert isinstance(event, CollisionEvent)
    assert event.what == "pile" and event.t == 4.25
    flat = 3.0 * math.cos(math.pi / REVOLVE_SECTIONS)
    assert 0.1 - (3.0 - flat) - 1e-3 <= event.penetration <= 0.1 + 1e-3
    np.testing.assert_allclose(event.position, [-3.15, 0.0, 20.0])
    # Deeper than a facet is wide (coal alone would report the way out sideways, 0.2 m).
    deeper = scene.vehicle_contact(0.0, Pose([-3.0, 0.0, 20.0]), SIZE)
    assert deeper is not None and deeper.penetration == pytest.approx(0.25, abs=0.01)


def test_more_than_halfway_through_a_face_is_still_measured_from_the_water_side(scene: Scene) -> None:
    # The quay's face is the plane y = 20; the 0.4 m wide box reaches 0.35 m into it,
    # where the shortest way out of the face's triangle would be onward (0.05 m).
    event = scene.vehicle_contact(0.0, Pose([5.0, 20.15, 12.0]), SIZE)
    assert event is not None and event.what == "quay"
    assert event.penetration == pytest.approx(0.35, abs=1e-6)


def test_contact_follows_the_box_orientation(scene: Scene) -> None:
    # Facing the pile, the 0.5 m long box reaches 3 cm into it; turned 90 deg it
    # presents its 0.4 m width and stays 2 cm clear.
    assert scene.vehicle_contact(0.0, Pose([-3.22, 0.0, 20.0], [0.0, 0.0, math.pi / 2]), SIZE) is None
    assert scene.vehicle_contact(0.0, Pose([-3.22, 0.0, 20.0], [0.0, 0.0, 0.0]), SIZE) is not None


def test_the_right_structure_is_named(scene: Scene) -> None:
    event = scene.vehicle_contact(0.0, Pose([5.0, 19.9, 12.0]), SIZE)
    assert event is not None and event.what == "quay"
    assert event.penetration == pytest.approx(0.1, abs=1e-3)


def test_seabed_contact_is_detected(scene: Scene) -> None:
    event = scene.vehicle_contact(1.0, Pose([-10.0, 5.0, DEPTH - 0.1]), SIZE)
    assert event is not None and event.what == "seabed"
    assert event.penetration == pytest.approx(0.05, abs=1e-6)
    # Pitched 30 deg, the lowest corner reaches deeper than the level box.
    pitched = Pose([-10.0, 5.0, DEPTH - 0.2], [0.0, math.radians(30.0), 0.0])
    lowest = pitched.position[2] + np.abs(pitched.rotation[2]) @ (0.5 * np.asarray(SIZE))
    event = scene.vehicle_contact(1.0, pitched, SIZE)
    assert event is not None and event.what == "seabed"
    assert event.penetration == pytest.approx(lowest - DEPTH, abs=1e-6)


def test_boxes_buried_inside_a_solid_or_under_the_seabed_are_reported(scene: Scene) -> None:
    inside = scene.vehicle_contact(0.0, Pose([0.5, 0.0, 20.0]), SIZE)
    assert inside is not None and inside.what == "pile"
    # At least its distance to the surface (3 - 0.75 m along x) plus half its height.
    assert inside.penetration > 2.0
    below = scene.vehicle_contact(0.0, Pose([-10.0, 0.0, DEPTH + 1.0]), SIZE)
    assert below is not None and below.what == "seabed"
    assert below.penetration == pytest.approx(1.15)


def test_tank_floor_and_walls_without_a_seabed() -> None:
    tank = TankConfig(type="test_tank", position=(0.0, 0.0, 4.0), size=(12.0, 8.0, 4.0))
    scene = Scene({"tank": structure_mesh(tank)})
    assert scene.names == ["tank"]
    assert scene.vehicle_contact(0.0, Pose([0.0, 0.0, 2.0]), SIZE) is None
    floor = scene.vehicle_contact(0.0, Pose([0.0, 0.0, 3.9]), SIZE)
    assert floor is not None and floor.what == "tank" and floor.penetration == pytest.approx(0.05, abs=1e-6)
    wall = scene.vehicle_contact(0.0, Pose([5.8, 0.0, 2.0]), SIZE)
    assert wall is not None and wall.penetration == pytest.approx(0.05, abs=1e-6)


def test_bad_size_is_rejected(scene: Scene) -> None:
    with pytest.raises(ValueError, match="size"):
        scene.vehicle_contact(0.0, Pose([-6.0, 0.0, 20.0]), [0.5, 0.4])
    with pytest.raises(ValueError, match="size"):
        scene.vehicle_contact(0.0, Pose([-6.0, 0.0, 20.0]), [0.5, -0.4, 0.3])
