"""Vehicle-structure contact: clear, touching with the right depth, seabed, buried boxes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merrow.frames import Pose
from merrow.sim.scene import Scene
from merrow.sim.structures import REVOLVE_SECTIONS, HarbourWall, Monopile, seabed_mesh, structure_mesh
from merrow.sim.structures import TestTank as Tank
from merrow.types import Bounds, CollisionEvent

SIZE = (0.5, 0.4, 0.3)
DEPTH = 30.0


@pytest.fixture(scope="module")
def scene() -> Scene:
    pile = Monopile(
        name="pile",
        position=(0.0, 0.0, DEPTH),
        pile_radius=3.0,
        transition_piece_radius=3.4,
        transition_piece_bottom_depth=10.0,
    )
    wall = HarbourWall(name="quay", position=(0.0, 20.0, DEPTH), yaw_deg=-90.0, length=30.0, height=30.0, thickness=2.0)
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
    tank = Tank(position=(0.0, 0.0, 4.0), size=(12.0, 8.0, 4.0))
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


def _fresh(scene: Scene) -> Scene:
    """The same scene with nothing remembered from earlier checks."""
    scene.forget_clearances()
    return scene


def test_remembered_clearances_never_change_the_answer(scene: Scene) -> None:
    # A random walk that brushes the pile, the quay and the seabed, turning as it goes:
    # every answer must equal the one of a check that remembers nothing.
    reference = Scene(
        {"pile": scene.structure_meshes()["pile"], "quay": scene.structure_meshes()["quay"]},
        DEPTH,
        seabed_mesh(DEPTH, Bounds(min=(-25.0, -25.0, 1.0), max=(25.0, 25.0, 29.5))),
    )
    rng = np.random.default_rng(11)
    position = np.array([-4.0, 0.0, 20.0])
    rpy = np.zeros(3)
    touching = clear = 0
    for _ in range(400):
        position = (
            position + rng.normal(0.0, 0.08, 3) + np.array([0.02, 0.05, 0.024])
        )  # drifts past the pile towards the quay and down
        rpy = rpy + rng.normal(0.0, 0.05, 3)
        pose = Pose(position, rpy)
        got = scene.vehicle_contact(0.0, pose, SIZE)
        expected = _fresh(reference).vehicle_contact(0.0, pose, SIZE)
        assert (got is None) == (expected is None)
        if got is not None and expected is not None:
            assert got.what == expected.what and got.penetration == pytest.approx(expected.penetration, abs=1e-12)
            touching += 1
        else:
            clear += 1
    assert touching > 10 and clear > 100  # the walk really tried both


def test_a_remembered_clearance_is_only_trusted_within_its_distance(scene: Scene) -> None:
    far = Pose([-4.0, 0.0, 20.0])  # 0.75 m from the pile
    assert _fresh(scene).vehicle_contact(0.0, far, SIZE) is None
    # A jump straight into the pile, much farther than the remembered 0.75 m.
    inside = scene.vehicle_contact(0.0, Pose([-3.1, 0.0, 20.0]), SIZE)
    assert inside is not None and inside.what == "pile"
    # Turning in place swings the bow into the pile: rotation counts as motion too.
    # (2 cm clear sideways on, the remembered distance; 3 cm in when facing it.)
    assert _fresh(scene).vehicle_contact(0.0, Pose([-3.22, 0.0, 20.0], [0.0, 0.0, math.pi / 2]), SIZE) is None
    assert scene.vehicle_contact(0.0, Pose([-3.22, 0.0, 20.0]), SIZE) is not None


def test_clearance_to_the_nearest_structure(scene: Scene) -> None:
    # 4.8 m from the quay's face (plane y = 20) and about 13 m from the pile.
    assert _fresh(scene).vehicle_clearance(Pose([5.0, 15.0, 12.0]), SIZE) == pytest.approx(4.8, abs=1e-6)
    # Beside the pile (radius 3 m, a 96-gon whose vertices lie on the circle).
    flat = 3.0 * math.cos(math.pi / REVOLVE_SECTIONS)
    beside = _fresh(scene).vehicle_clearance(Pose([-6.0, 0.0, 20.0]), SIZE)
    assert 6.0 - 0.25 - 3.0 - 1e-6 <= beside <= 6.0 - 0.25 - flat + 1e-6
    # The seabed is not a structure: 5 cm above it, still metres from the structures.
    assert _fresh(scene).vehicle_clearance(Pose([-10.0, 0.0, DEPTH - 0.2]), SIZE) > 5.0
    # Touching or inside a structure counts 0.
    assert _fresh(scene).vehicle_clearance(Pose([-3.15, 0.0, 20.0]), SIZE) == 0.0
    assert _fresh(scene).vehicle_clearance(Pose([0.5, 0.0, 20.0]), SIZE) == 0.0


def test_clearance_limit_skips_only_what_cannot_beat_it(scene: Scene) -> None:
    pose = Pose([5.0, 15.0, 12.0])
    exact = _fresh(scene).vehicle_clearance(pose, SIZE)
    # Below the limit the answer is exact; above it, anything >= the limit.
    assert _fresh(scene).vehicle_clearance(pose, SIZE, limit=10.0) == pytest.approx(exact, abs=1e-12)
    assert _fresh(scene).vehicle_clearance(pose, SIZE, limit=1.0) >= 1.0
    # A remembered distance bounds the next answer from below while the box moves less.
    moved = Pose([5.0, 15.1, 12.0])
    assert scene.vehicle_clearance(moved, SIZE, limit=1.0) >= 1.0
    assert scene.vehicle_clearance(moved, SIZE) == pytest.approx(4.7, abs=1e-6)
