"""Structure primitives: closed meshes, extents, containment and their place in scenario files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from merrow.cli import app
from merrow.config import load_scenario
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.sim.primitives import CYLINDER_SECTIONS, Box, Cylinder, ShipHull
from merrow.sim.references import default_orbit, structures_centroid
from merrow.sim.scene import Scene
from merrow.sim.structure_geometry import structure_contains, structure_extent
from merrow.sim.structures import structure_mesh

PRIMITIVES = [
    Cylinder(start=(1.0, -2.0, 20.0), end=(1.0, -2.0, 4.0), radius=0.3),
    Cylinder(start=(0.0, 0.0, 12.0), end=(4.0, 3.0, 7.0), radius=0.25),
    Box(centre=(2.0, 1.0, 8.0), size=(10.0, 6.0, 0.6), yaw_deg=35.0),
    Box(centre=(-3.0, 0.0, 10.0), size=(0.4, 12.0, 8.0), yaw_deg=-80.0),
    ShipHull(position=(5.0, -4.0, 0.0), heading_deg=120.0, length=24.0, beam=7.0, draft=3.5, freeboard=1.2),
    ShipHull(position=(0.0, 0.0, 0.0), heading_deg=0.0, length=12.0, beam=4.0, draft=2.0, freeboard=0.0),
]
IDS = ["pile", "brace", "deck", "wall", "hull", "hull_flush"]


@pytest.mark.parametrize("config", PRIMITIVES, ids=IDS)
def test_mesh_is_closed_with_outward_normals(config) -> None:
    mesh = structure_mesh(config)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0
    rng = np.random.default_rng(0)
    faces = rng.choice(len(mesh.faces), size=min(300, len(mesh.faces)), replace=False)
    faces = faces[mesh.area_faces[faces] > 1e-3]
    centres, normals = mesh.triangles_center[faces], mesh.face_normals[faces]
    assert not mesh.contains(centres + 0.01 * normals).any()


@pytest.mark.parametrize("config", PRIMITIVES, ids=IDS)
def test_extent_is_the_mesh_bounding_box(config) -> None:
    low, high = structure_extent(config)
    bounds = structure_mesh(config).bounds
    # A cylinder's polygon lies inside its circle; a hull's plan is sampled more finely than its mesh.
    tolerance = 0.005 * config.length if isinstance(config, ShipHull) else 0.0
    chord = config.radius * (1.0 - math.cos(math.pi / CYLINDER_SECTIONS)) if isinstance(config, Cylinder) else 0.0
    assert np.all(low <= bounds[0] + 1e-9) and np.all(high >= bounds[1] - 1e-9)
    assert np.all(bounds[0] - low <= chord + tolerance + 1e-9)
    assert np.all(high - bounds[1] <= chord + tolerance + 1e-9)


@pytest.mark.parametrize("config", PRIMITIVES, ids=IDS)
def test_containment_matches_the_mesh(config) -> None:
    low, high = structure_extent(config)
    points = np.random.default_rng(1).uniform(low - 0.5, high + 0.5, size=(20000, 3))
    analytic = structure_contains(config, points)
    meshed = structure_mesh(config).contains(points)
    assert analytic.sum() > 100  # the test samples the inside too
    # The faceted mesh differs only in a thin skin (polygon chords, the hull's pointed tips).
    assert np.count_nonzero(analytic != meshed) <= 0.002 * len(points)


def test_cylinder_geometry() -> None:
    c = Cylinder(start=(0.0, 0.0, 10.0), end=(3.0, 4.0, 10.0), radius=0.5)
    assert c.length == pytest.approx(5.0)
    inside = structure_contains(c, [[1.5, 2.0, 10.0], [1.5, 2.0, 10.49], [1.5, 2.0, 10.51], [-0.01, 0.0, 10.0]])
    assert inside.tolist() == [True, True, False, False]
    mesh = structure_mesh(c)
    polygon = CYLINDER_SECTIONS / (2 * math.pi) * math.sin(2 * math.pi / CYLINDER_SECTIONS)
    assert mesh.volume == pytest.approx(math.pi * 0.25 * 5.0 * polygon, rel=1e-6)


def test_box_geometry_and_yaw() -> None:
    b = Box(centre=(0.0, 0.0, 5.0), size=(4.0, 1.0, 2.0), yaw_deg=90.0)  # long axis points east
    inside = structure_contains(b, [[0.0, 1.9, 5.0], [1.9, 0.0, 5.0], [0.0, 0.0, 5.99], [0.0, 0.0, 6.01]])
    assert inside.tolist() == [True, False, True, False]
    low, high = structure_extent(b)
    np.testing.assert_allclose(low, [-0.5, -2.0, 4.0], atol=1e-12)
    np.testing.assert_allclose(high, [0.5, 2.0, 6.0], atol=1e-12)
    assert structure_mesh(b).volume == pytest.approx(8.0)


def test_hull_shape() -> None:
    h = ShipHull(position=(0.0, 0.0, 0.0), heading_deg=90.0, length=20.0, beam=6.0, draft=3.0, freeboard=1.0)
    # Bow to the east: midship keel and beam, nothing beyond the ends or below the keel.
    inside = structure_contains(
        h, [[0.0, 0.0, 2.95], [0.0, 0.0, 3.05], [2.95, 0.0, 0.5], [3.05, 0.0, -0.5], [0.0, 9.5, 0.1], [0.0, 10.1, 0.0]]
    )
    assert inside.tolist() == [True, False, True, False, True, False]
    mesh = structure_mesh(h)
    # Smaller than the box around it, larger than the diamond inside it.
    assert 0.25 * 20 * 6 * 4 < mesh.volume < 20 * 6 * 4


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: Cylinder(start=(0, 0, 1), end=(0, 0, 1), radius=1.0), "end"),
        (lambda: Cylinder(start=(0, 0, 1), end=(0, 0, 5), radius=0.0), "radius"),
        (lambda: Cylinder(start=(0, 0), end=(0, 0, 5), radius=1.0), "start"),
        (lambda: Box(centre=(0, 0, 1), size=(1, -1, 1)), "size"),
        (lambda: Box(centre=(0, 0, 1), size=(1, 1, 1), yaw_deg=math.nan), "yaw_deg"),
        (lambda: ShipHull(position=(0, 0, 0), length=10, beam=12, draft=2), "beam"),
        (lambda: ShipHull(position=(0, 0, 0), length=10, beam=3, draft=0), "draft"),
        (lambda: ShipHull(position=(0, 0, 0), length=10, beam=3, draft=2, freeboard=-1), "freeboard"),
    ],
)
def test_invalid_parameters_name_the_field(make, field: str) -> None:
    with pytest.raises(ValueError, match=rf"^{field}\b"):
        make()


def _pier_scenario() -> dict:
    piles = [
        {"type": "cylinder", "start": [x, y, 12.5], "end": [x, y, 5.0], "radius": 0.3}
        for x in (-3.0, 0.0, 3.0)
        for y in (-2.0, 2.0)
    ]
    return {
        "kind": "scenario",
        "name": "pier",
        "vehicle": str(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml"),
        "water": {"depth": 12.0},
        "bounds": {"min": [-7.0, -6.0, 1.0], "max": [7.0, 6.0, 11.6]},
        "initial_pose": {"position": [-6.0, 0.0, 8.0]},
        "structures": [
            *piles,
            {"type": "box", "name": "deck", "centre": [0.0, 0.0, 4.7], "size": [8.0, 5.0, 0.6], "yaw_deg": 0.0},
            {"type": "cylinder", "name": "brace", "start": [-3.0, -2.0, 11.0], "end": [0.0, -2.0, 6.0], "radius": 0.2},
            {"type": "ship_hull", "position": [0.0, 9.0, 0.0], "heading_deg": 90, "length": 12, "beam": 3, "draft": 2},
        ],
    }


def test_scenario_file_with_primitives_validates_and_builds(tmp_path: Path) -> None:
    path = tmp_path / "pier.yaml"
    path.write_text(yaml.safe_dump(_pier_scenario()))
    result = CliRunner().invoke(app, ["validate", str(path)])
    assert result.exit_code == 0, result.output
    scenario = load_scenario(path)
    assert [type(s).__name__ for s in scenario.structures].count("Cylinder") == 7
    scene = Scene.from_scenario(scenario)
    assert scene.names[-1] == "seabed" and "deck" in scene.names
    # `merrow sim` orbits the structures' centroid: a cylinder and a box count by their centres.
    # Six piles centred at depth 8.75, the deck, the brace's middle and the hull's waterline centre.
    expected = np.array([-1.5, -2.0 + 9.0, 6 * 8.75 + 4.7 + 8.5 + 0.0]) / 9.0
    np.testing.assert_allclose(structures_centroid(scenario), expected, atol=1e-9)
    assert default_orbit(scenario).sample(0.0).position.shape == (4,)


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (lambda d: d["structures"][0].update(radius=-0.3), "structures[0]: radius: expected numbers > 0"),
        (lambda d: d["structures"][6].update(size=[8.0, 5.0]), "structures[6].size"),
        (lambda d: d["structures"][8].update(beam=30), "structures[8]: beam: 30.0 must not exceed length"),
        (lambda d: d["structures"][8].pop("draft"), "structures[8].draft"),
        (lambda d: d.update(initial_pose={"position": [0.0, 0.0, 4.7]}), "inside structure 'deck'"),
    ],
    ids=["negative_radius", "short_size", "beam_over_length", "missing_draft", "start_inside"],
)
def test_bad_primitive_in_a_scenario_file_names_the_field(tmp_path: Path, change, expected: str) -> None:
    data = _pier_scenario()
    change(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    result = CliRunner().invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and expected in errors[0], result.output
