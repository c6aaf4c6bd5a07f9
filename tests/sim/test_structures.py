"""Structure meshes: shape, size, closedness and outward normals of every type."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from merrow.config import ConfigError, load_scenario
from merrow.frames import Pose
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.sim.scene import Scene
from merrow.sim.structures import (
    REVOLVE_SECTIONS,
    SCOUR_BERM_HEIGHT,
    GravityBase,
    HarbourWall,
    MeshFile,
    Monopile,
    QuarryFace,
    seabed_mesh,
    ship_hull_mesh,
    structure_mesh,
)
from merrow.sim.structures import TestTank as Tank
from merrow.types import Bounds, PoseSettings

# A regular n-gon has this fraction of its circle's area.
POLYGON_AREA = REVOLVE_SECTIONS / (2 * math.pi) * math.sin(2 * math.pi / REVOLVE_SECTIONS)


def _frustum(r1: float, r2: float, h: float) -> float:
    return math.pi * h * (r1 * r1 + r1 * r2 + r2 * r2) / 3.0


def _assert_outward(mesh: trimesh.Trimesh, offset: float = 0.01) -> None:
    """Points just outside each face along its normal are outside, just inside are inside."""
    rng = np.random.default_rng(0)
    faces = rng.choice(len(mesh.faces), size=min(400, len(mesh.faces)), replace=False)
    faces = faces[mesh.area_faces[faces] > 1e-4]
    centres, normals = mesh.triangles_center[faces], mesh.face_normals[faces]
    assert not mesh.contains(centres + offset * normals).any()
    assert mesh.contains(centres - offset * normals).mean() > 0.97  # thin slivers near edges may miss


def test_gravity_base_profile_volume_and_bounds() -> None:
    c = GravityBase(position=(5.0, -3.0, 45.0), top_depth=2.0)
    mesh = structure_mesh(c)
    assert mesh.is_watertight and mesh.is_winding_consistent
    analytic = (
        math.pi * c.slab_radius**2 * c.slab_height
        + _frustum(c.cone_base_radius, c.cone_top_radius, c.cone_height)
        + math.pi * c.shaft_radius**2 * (45.0 - c.slab_height - c.cone_height - c.top_depth)
    )
    assert mesh.volume == pytest.approx(analytic * POLYGON_AREA, rel=1e-3)
    np.testing.assert_allclose(mesh.bounds, [[5.0 - 8.0, -3.0 - 8.0, 2.0], [5.0 + 8.0, -3.0 + 8.0, 45.0]], atol=1e-9)
    _assert_outward(mesh)
    # The shaft is where it should be: a point on its axis 10 m deep is inside, 3 m off it is not.
    assert mesh.contains([[5.0, -3.0, 10.0]])[0] and not mesh.contains([[5.0, 0.0, 10.0]])[0]


def test_monopile_with_transition_piece_and_scour_berm() -> None:
    c = Monopile(position=(0.0, 0.0, 30.0), transition_piece_bottom_depth=16.0, scour_protection_radius=6.0)
    mesh = structure_mesh(c)
    assert mesh.is_watertight
    pile_height = 30.0 - 16.0 - SCOUR_BERM_HEIGHT
    analytic = _frustum(6.0, 3.0, SCOUR_BERM_HEIGHT) + math.pi * 3.0**2 * pile_height + math.pi * 3.4**2 * 16.0
    assert mesh.volume == pytest.approx(analytic * POLYGON_AREA, rel=1e-3)
    np.testing.assert_allclose(mesh.bounds, [[-6.0, -6.0, 0.0], [6.0, 6.0, 30.0]], atol=1e-9)
    _assert_outward(mesh)
    # Pile radius below the transition piece, transition piece radius above it.
    assert mesh.contains([[2.9, 0.0, 20.0], [3.3, 0.0, 10.0]]).all()
    assert not mesh.contains([[3.1, 0.0, 20.0], [3.5, 0.0, 10.0]]).any()


def test_monopile_rejects_impossible_parameters_naming_them() -> None:
    with pytest.raises(ValueError, match="transition_piece_radius"):
        structure_mesh(Monopile(position=(0.0, 0.0, 30.0), pile_radius=3.0, transition_piece_radius=2.0))
    with pytest.raises(ValueError, match="transition_piece_bottom_depth"):
        structure_mesh(Monopile(position=(0.0, 0.0, 30.0), transition_piece_bottom_depth=40.0))


def test_harbour_wall_faces_its_yaw_direction() -> None:
    c = HarbourWall(position=(10.0, 0.0, 12.0), yaw_deg=90.0, length=30.0, height=12.0, thickness=2.0)
    mesh = structure_mesh(c)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(30.0 * 12.0 * 2.0)
    # Outward normal east: the water face is y = 0, the wall lies west of it, along x.
    np.testing.assert_allclose(mesh.bounds, [[-5.0, -2.0, 0.0], [25.0, 0.0, 12.0]], atol=1e-9)
    east = mesh.face_normals @ np.array([0.0, 1.0, 0.0]) > 0.99
    assert np.allclose(mesh.triangles_center[east][:, 1], 0.0)
    _assert_outward(mesh)


def test_test_tank_is_one_closed_shell_around_an_open_cavity() -> None:
    c = Tank(position=(0.0, 0.0, 4.0), size=(12.0, 8.0, 4.0), wall_thickness=0.3)
    mesh = structure_mesh(c)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(12.6 * 8.6 * 4.3 - 12.0 * 8.0 * 4.0)
    np.testing.assert_allclose(mesh.bounds, [[-6.3, -4.3, 0.0], [6.3, 4.3, 4.3]], atol=1e-9)
    # The water inside the cavity is outside the solid; the floor and walls are solid.
    assert not mesh.contains([[0.0, 0.0, 2.0], [5.9, 3.9, 3.9]]).any()
    assert mesh.contains([[0.0, 0.0, 4.1], [6.1, 0.0, 2.0], [0.0, -4.1, 2.0]]).all()
    # The inner floor faces up (NED -z), into the water.
    floor = np.isclose(mesh.triangles_center[:, 2], 4.0) & (np.abs(mesh.triangles_center[:, 0]) < 6.0)
    assert floor.any() and np.allclose(mesh.face_normals[floor], [0.0, 0.0, -1.0])
    _assert_outward(mesh)


def test_quarry_face_relief_is_seeded_and_sized() -> None:
    c = QuarryFace(position=(0.0, 0.0, 20.0), yaw_deg=0.0, width=25.0, height=12.0, roughness=0.4, seed=1)
    mesh = structure_mesh(c)
    assert mesh.is_watertight
    # Relief of the water side (outward normal north, mean plane x = 0).
    front = mesh.vertices[mesh.vertices[:, 0] > -2.0]
    interior = (np.abs(front[:, 1]) < 12.0) & (front[:, 2] < 19.5) & (front[:, 2] > 8.5)
    relief_std = front[interior, 0].std()
    assert 0.6 * c.roughness < relief_std < 1.2 * c.roughness
    assert mesh.bounds[0][2] == pytest.approx(8.0) and mesh.bounds[1][2] == pytest.approx(20.0)
    assert np.allclose(structure_mesh(c).vertices, mesh.vertices)
    other = structure_mesh(replace(c, seed=2))
    assert not np.allclose(other.vertices, mesh.vertices)
    _assert_outward(mesh, offset=0.005)
    flat = structure_mesh(replace(c, roughness=0.0))
    assert np.allclose(flat.vertices[flat.vertices[:, 0] > -1.0][:, 0], 0.0)


def test_mesh_file_is_scaled_and_placed() -> None:
    path = LAUNCH_CONFIGS_DIR / "meshes" / "hull.stl"
    assert path.stat().st_size < 100_000
    reference = ship_hull_mesh()
    placed = structure_mesh(
        MeshFile(file=path, pose=PoseSettings(position=(100.0, 0.0, 0.0), rpy_deg=(0.0, 0.0, 90.0)), scale=2.0)
    )
    assert placed.is_watertight
    assert placed.volume == pytest.approx(8.0 * reference.volume, rel=1e-5)
    lo, hi = reference.bounds * 2.0
    # Yaw 90 deg turns the bow (+x) to the east (+y).
    np.testing.assert_allclose(placed.bounds, [[100.0 - hi[1], lo[0], lo[2]], [100.0 - lo[1], hi[0], hi[2]]], atol=1e-4)
    _assert_outward(placed)


def test_unreadable_mesh_file_is_an_error(tmp_path: Path) -> None:
    bad = tmp_path / "broken.stl"
    bad.write_bytes(b"this is not a mesh")
    with pytest.raises(ValueError, match="broken.stl"):
        structure_mesh(MeshFile(file=bad, pose=PoseSettings(position=(0.0, 0.0, 0.0))))
    scenario = yaml.safe_load((LAUNCH_CONFIGS_DIR / "scenarios" / "hull.yaml").read_text())
    scenario["vehicle"] = str(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml")
    scenario["structures"][0]["file"] = str(bad)
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(scenario))
    with pytest.raises(ConfigError, match=r"structures\[0\]\.file"):
        load_scenario(path)


def test_seabed_covers_the_bounds_and_faces_up() -> None:
    bounds = Bounds(min=(-10.0, -20.0, 5.0), max=(10.0, 20.0, 29.0))
    seabed = seabed_mesh(30.0, bounds, margin=5.0)
    np.testing.assert_allclose(seabed.bounds, [[-15.0, -25.0, 30.0], [15.0, 25.0, 30.0]])
    np.testing.assert_allclose(seabed.face_normals, [[0.0, 0.0, -1.0]] * 2)
    assert seabed.area == pytest.approx(30.0 * 50.0)


@pytest.mark.parametrize("name", ["gravity_base", "monopile", "harbour_wall", "test_tank", "quarry", "hull"])
def test_shipped_scenarios_build_closed_scenes_that_start_clear(name: str) -> None:
    scenario = load_scenario(LAUNCH_CONFIGS_DIR / "scenarios" / f"{name}.yaml")
    scene = Scene.from_scenario(scenario)
    assert all(mesh.is_watertight for mesh in scene.structure_meshes().values())
    assert ("seabed" in scene.names) == scenario.water.seabed
    start = Pose(scenario.initial_pose.position, np.radians(scenario.initial_pose.rpy_deg))
    assert scene.vehicle_contact(0.0, start, scenario.vehicle.size) is None
    samples = scene.surface_samples(0.5, scenario.bounds)
    assert len(samples) > 200  # the bounds enclose a good part of the structure
