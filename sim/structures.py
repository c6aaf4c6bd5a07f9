"""Triangle meshes of the structures a scenario places in the water, and the seabed.

Every mesh is in the NED world frame (x north, y east, z down, metres). Solid
structures are single closed surfaces (watertight, normals pointing out of the
material) so that hidden internal faces never enter ray casts or coverage sampling:
the gravity base and the monopile are surfaces of revolution of their profile, the
test tank is one closed shell around its cavity, the harbour wall is a box and the
quarry face a rough slab. A mesh file is loaded as it is (watertight if the file is).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Literal, Union

import numpy as np
import trimesh

from merrow import checks
from merrow.frames import FloatArray, rotation_matrix
from merrow.sim.primitives import Box, Cylinder, ShipHull, primitive_mesh
from merrow.types import Bounds, PoseSettings

# Segments around a full circle for surfaces of revolution: the chord error is
# r * (1 - cos(pi / n)), about 1 cm for an 8 m slab.
REVOLVE_SECTIONS = 96
# Height of a monopile's scour-protection berm (m): a rock apron sloping from the pile
# down to ``scour_protection_radius``.
SCOUR_BERM_HEIGHT = 1.0
# Grid spacing of the quarry face relief (m) and depth of rock behind the mean face (m).
QUARRY_GRID_SPACING = 0.5
QUARRY_THICKNESS = 3.0
# Correlation length of the quarry face relief (m).
QUARRY_CORRELATION = 1.5


@dataclass(frozen=True, kw_only=True)
class GravityBase:
    """A gravity-base wind-turbine foundation: base slab, cone, shaft to the surface.

    Attributes:
        type: ``"gravity_base"``.
        name: Label of the structure.
        position: Centre of the slab's underside, NED (m); usually on the seabed.
        slab_radius: Radius of the circular base slab (m).
        slab_height: Height of the slab (m).
        cone_base_radius: Radius of the cone where it sits on the slab (m).
        cone_top_radius: Radius at the top of the cone (m).
        cone_height: Height of the cone (m).
        shaft_radius: Radius of the shaft above the cone (m).
        top_depth: Depth of the top of the shaft (m); 0 reaches the surface.
    """

    type: Literal["gravity_base"] = "gravity_base"
    name: str = "gravity_base"
    position: tuple[float, float, float]
    slab_radius: float = 8.0
    slab_height: float = 2.0
    cone_base_radius: float = 6.0
    cone_top_radius: float = 2.5
    cone_height: float = 8.0
    shaft_radius: float = 2.5
    top_depth: float = 0.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "type", ["gravity_base"])
        checks.length(self, "position", 3)
        checks.positive(
            self, "slab_radius", "slab_height", "cone_base_radius", "cone_top_radius", "cone_height", "shaft_radius"
        )
        checks.non_negative(self, "top_depth")
        cone_top = self.position[2] - self.slab_height - self.cone_height
        checks.require(
            self.top_depth < cone_top,
            "top_depth",
            f"{self.top_depth} must be shallower than the cone top at depth {cone_top}",
        )
        checks.require(
            self.cone_base_radius <= self.slab_radius,
            "cone_base_radius",
            f"{self.cone_base_radius} must not exceed slab_radius {self.slab_radius}",
        )
        checks.require(
            self.shaft_radius <= self.slab_radius,
            "shaft_radius",
            f"{self.shaft_radius} must not exceed slab_radius {self.slab_radius}",
        )


@dataclass(frozen=True, kw_only=True)
class Monopile:
    """A monopile with a transition piece.

    Attributes:
        type: ``"monopile"``.
        name: Label of the structure.
        position: Centre of the pile where it meets the seabed, NED (m).
        pile_radius: Radius of the pile (m).
        transition_piece_radius: Radius of the transition piece (m), larger than the pile.
        transition_piece_bottom_depth: Depth of the transition piece's lower end (m).
        top_depth: Depth of the top of the structure (m); 0 reaches the surface.
        scour_protection_radius: Radius of the rock berm around the foot (m), 0 for none.
    """

    type: Literal["monopile"] = "monopile"
    name: str = "monopile"
    position: tuple[float, float, float]
    pile_radius: float = 3.0
    transition_piece_radius: float = 3.4
    transition_piece_bottom_depth: float = 10.0
    top_depth: float = 0.0
    scour_protection_radius: float = 0.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "type", ["monopile"])
        checks.length(self, "position", 3)
        checks.positive(self, "pile_radius", "transition_piece_radius")
        checks.non_negative(self, "transition_piece_bottom_depth", "top_depth", "scour_protection_radius")
        foot = self.position[2]
        checks.require(
            self.top_depth < self.transition_piece_bottom_depth < foot,
            "transition_piece_bottom_depth",
            f"{self.transition_piece_bottom_depth} must lie between "
            f"top_depth {self.top_depth} and the foot at depth {foot}",
        )
        checks.require(
            self.transition_piece_radius > self.pile_radius,
            "transition_piece_radius",
            f"{self.transition_piece_radius} must exceed pile_radius {self.pile_radius}",
        )
        checks.require(
            self.scour_protection_radius == 0.0 or self.scour_protection_radius > self.pile_radius,
            "scour_protection_radius",
            f"{self.scour_protection_radius} must be 0 or exceed pile_radius {self.pile_radius}",
        )
        checks.require(
            self.scour_protection_radius == 0.0 or foot - self.transition_piece_bottom_depth > SCOUR_BERM_HEIGHT,
            "transition_piece_bottom_depth",
            f"the transition piece must start above the {SCOUR_BERM_HEIGHT} m scour berm",
        )


@dataclass(frozen=True, kw_only=True)
class HarbourWall:
    """A straight quay or harbour wall rising from the seabed.

    Attributes:
        type: ``"harbour_wall"``.
        name: Label of the structure.
        position: Centre of the wall's foot on its water side, NED (m).
        yaw_deg: Heading of the wall's outward normal (towards the water), degrees.
        length: Length along the wall (m).
        height: Height above its foot (m).
        thickness: Thickness (m).
    """

    type: Literal["harbour_wall"] = "harbour_wall"
    name: str = "harbour_wall"
    position: tuple[float, float, float]
    yaw_deg: float = 0.0
    length: float = 30.0
    height: float = 10.0
    thickness: float = 2.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "type", ["harbour_wall"])
        checks.length(self, "position", 3)
        checks.positive(self, "length", "height", "thickness")


@dataclass(frozen=True, kw_only=True)
class TestTank:
    """A rectangular test tank: four walls and a floor (the floor replaces the seabed).

    Attributes:
        type: ``"test_tank"``.
        name: Label of the structure.
        position: Centre of the tank floor, NED (m).
        size: Inner ``[length (north), width (east), depth]`` (m).
        wall_thickness: Thickness of walls and floor (m).
    """

    __test__: ClassVar[bool] = False  # not a pytest test class despite its name

    type: Literal["test_tank"] = "test_tank"
    name: str = "test_tank"
    position: tuple[float, float, float]
    size: tuple[float, float, float]
    wall_thickness: float = 0.3

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "type", ["test_tank"])
        checks.length(self, "position", 3)
        checks.length(self, "size", 3)
        checks.positive(self, "size", "wall_thickness")


@dataclass(frozen=True, kw_only=True)
class QuarryFace:
    """A rough, near-vertical rock face (as in a flooded quarry).

    Attributes:
        type: ``"quarry_face"``.
        name: Label of the structure.
        position: Centre of the face's foot, NED (m).
        yaw_deg: Heading of the face's outward normal, degrees.
        width: Width along the face (m).
        height: Height above the foot (m).
        roughness: Standard deviation of the face relief (m).
        seed: Seed of the relief.
    """

    type: Literal["quarry_face"] = "quarry_face"
    name: str = "quarry_face"
    position: tuple[float, float, float]
    yaw_deg: float = 0.0
    width: float = 25.0
    height: float = 12.0
    roughness: float = 0.4
    seed: int = 0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "type", ["quarry_face"])
        checks.length(self, "position", 3)
        checks.positive(self, "width", "height")
        checks.non_negative(self, "roughness", "seed")


@dataclass(frozen=True, kw_only=True)
class MeshFile:
    """Any triangle mesh file (STL, OBJ, PLY) placed with a pose.

    Attributes:
        type: ``"mesh"``.
        name: Label of the structure.
        file: Path of the mesh; the launch-config loader resolves it relative to the
            scenario file.
        pose: Placement of the mesh's frame in NED; the mesh's own axes are taken as NED.
        scale: Uniform scale applied to the mesh's vertices.
    """

    type: Literal["mesh"] = "mesh"
    name: str = "mesh"
    file: Path
    pose: PoseSettings
    scale: float = 1.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "type", ["mesh"])
        checks.positive(self, "scale")
        object.__setattr__(self, "file", Path(self.file))


Structure = Union[GravityBase, Monopile, HarbourWall, TestTank, QuarryFace, MeshFile, Cylinder, Box, ShipHull]
"""Any structure; its ``type`` tells which."""


def structure_mesh(config: Structure) -> trimesh.Trimesh:
    """Build the triangle mesh of one structure.

    Args:
        config: One of the structures (:class:`GravityBase`, :class:`Monopile`,
            :class:`HarbourWall`, :class:`TestTank`, :class:`QuarryFace`,
            :class:`MeshFile`, and the primitives :class:`~merrow.sim.primitives.Cylinder`,
            :class:`~merrow.sim.primitives.Box`, :class:`~merrow.sim.primitives.ShipHull`).

    Returns:
        The mesh in NED (m), outward normals; watertight for every parametric type.

    Raises:
        ValueError: when the parameters describe an impossible shape (the message
            names the structure, the fields and their values).
            A mesh file that cannot be read is one too (``structure 'name': file: ...``).
        TypeError: for an object that is not a structure config.
    """
    builders = {
        GravityBase: _gravity_base,
        Monopile: _monopile,
        HarbourWall: _harbour_wall,
        TestTank: _test_tank,
        QuarryFace: _quarry_face,
        MeshFile: _mesh_file,
        Cylinder: primitive_mesh,
        Box: primitive_mesh,
        ShipHull: primitive_mesh,
    }
    builder: Any = builders.get(type(config))
    if builder is None:
        raise TypeError(
            f"expected a structure config ({', '.join(b.__name__ for b in builders)}), got {type(config).__name__}"
        )
    return builder(config)


def seabed_mesh(depth: float, bounds: Bounds, margin: float = 50.0) -> trimesh.Trimesh:
    """A flat seabed at ``depth`` covering ``bounds`` plus ``margin`` on every side.

    Args:
        depth: Depth of the seabed (m, NED z).
        bounds: The scenario's exploration volume (NED).
        margin: Extra extent beyond the bounds in x and y (m).

    Returns:
        A rectangle of two triangles whose normal points up (NED -z, into the water).
    """
    if margin < 0:
        raise ValueError(f"seabed margin: expected a value >= 0, got {margin}")
    x0, y0 = bounds.min[0] - margin, bounds.min[1] - margin
    x1, y1 = bounds.max[0] + margin, bounds.max[1] + margin
    vertices = np.array([[x0, y0, depth], [x1, y0, depth], [x1, y1, depth], [x0, y1, depth]], dtype=float)
    # Winding chosen so that the face normal is -z (up in NED).
    faces = np.array([[0, 2, 1], [0, 3, 2]])
    return trimesh.Trimesh(vertices, faces, process=False)


def _outward(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Flip the winding of a closed mesh whose normals point inwards."""
    if mesh.is_watertight and mesh.volume < 0:
        mesh.invert()
    return mesh


def _revolved(profile: list[tuple[float, float]], foot: tuple[float, float, float]) -> trimesh.Trimesh:
    """Surface of revolution of ``(radius, height above foot)`` points about a vertical axis.

    The profile must start and end on the axis (radius 0), so the result is closed.
    Heights are upward; NED z of a point is ``foot_z - height``.
    """
    line = np.asarray(profile, dtype=float)
    mesh = trimesh.creation.revolve(line, sections=REVOLVE_SECTIONS)
    # z-up to NED: mirror z (this reverses the winding, fixed by _outward) and shift.
    transform = np.diag([1.0, 1.0, -1.0, 1.0])
    transform[:3, 3] = foot
    mesh.apply_transform(transform)
    return _outward(mesh)


def _gravity_base(c: GravityBase) -> trimesh.Trimesh:
    foot_z = c.position[2]
    shaft_bottom = c.slab_height + c.cone_height
    total = foot_z - c.top_depth
    profile = [
        (0.0, 0.0),
        (c.slab_radius, 0.0),
        (c.slab_radius, c.slab_height),
        (c.cone_base_radius, c.slab_height),
        (c.cone_top_radius, shaft_bottom),
        (c.shaft_radius, shaft_bottom),
        (c.shaft_radius, total),
        (0.0, total),
    ]
    return _revolved(_dedupe(profile), c.position)


def _monopile(c: Monopile) -> trimesh.Trimesh:
    foot_z = c.position[2]
    total = foot_z - c.top_depth
    tp_bottom = foot_z - c.transition_piece_bottom_depth
    # the shape was checked when the settings were built (Monopile.__post_init__)
    profile = [(0.0, 0.0)]
    if c.scour_protection_radius > 0.0:
        profile += [(c.scour_protection_radius, 0.0), (c.pile_radius, SCOUR_BERM_HEIGHT)]
    else:
        profile += [(c.pile_radius, 0.0)]
    profile += [
        (c.pile_radius, tp_bottom),
        (c.transition_piece_radius, tp_bottom),
        (c.transition_piece_radius, total),
        (0.0, total),
    ]
    return _revolved(profile, c.position)


def _dedupe(profile: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Drop consecutive duplicate profile points (e.g. a cone as wide as the shaft)."""
    out = [profile[0]]
    for point in profile[1:]:
        if not np.allclose(point, out[-1]):
            out.append(point)
    return out


def _placed(mesh: trimesh.Trimesh, position: tuple[float, float, float], yaw: float) -> trimesh.Trimesh:
    transform = np.eye(4)
    transform[:3, :3] = rotation_matrix([0.0, 0.0, yaw])
    transform[:3, 3] = position
    mesh.apply_transform(transform)
    return _outward(mesh)


def _harbour_wall(c: HarbourWall) -> trimesh.Trimesh:
    # Local frame: x = outward normal (towards the water), y along the wall, z down;
    # the wall's water face passes through the origin (the foot's centre).
    box = trimesh.creation.box(extents=(c.thickness, c.length, c.height))
    box.apply_translation((-0.5 * c.thickness, 0.0, -0.5 * c.height))
    return _placed(box, c.position, math.radians(c.yaw_deg))


def _test_tank(c: TestTank) -> trimesh.Trimesh:
    """One closed shell: outer box with the open-topped cavity cut out of it."""
    length, width, depth = c.size
    t = c.wall_thickness
    hx, hy = 0.5 * length, 0.5 * width
    ox, oy = hx + t, hy + t
    z_floor = 0.0  # inner floor surface (local, NED z)
    z_top = -depth  # rim
    z_bottom = t  # outer underside
    rect = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    outer_bottom = [(sx * ox, sy * oy, z_bottom) for sx, sy in rect]  # 0-3
    outer_top = [(sx * ox, sy * oy, z_top) for sx, sy in rect]  # 4-7
    inner_top = [(sx * hx, sy * hy, z_top) for sx, sy in rect]  # 8-11
    inner_floor = [(sx * hx, sy * hy, z_floor) for sx, sy in rect]  # 12-15
    vertices = np.array(outer_bottom + outer_top + inner_top + inner_floor, dtype=float)
    faces: list[tuple[int, int, int]] = []

    def quad(a: int, b: int, cc: int, d: int) -> None:
        faces.extend([(a, b, cc), (a, cc, d)])

    quad(0, 3, 2, 1)  # outer underside
    quad(12, 13, 14, 15)  # inner floor
    for i in range(4):
        j = (i + 1) % 4
        quad(i, j, 4 + j, 4 + i)  # outer side
        quad(4 + i, 4 + j, 8 + j, 8 + i)  # rim
        quad(8 + i, 8 + j, 12 + j, 12 + i)  # inner side, facing the cavity
    mesh = trimesh.Trimesh(vertices, np.array(faces), process=True)
    if not mesh.is_winding_consistent:
        raise RuntimeError("test tank shell has inconsistent winding")
    return _placed(mesh, c.position, 0.0)


def _quarry_face(c: QuarryFace) -> trimesh.Trimesh:
    """A rock slab whose water side carries smooth seeded relief of std ``roughness``."""
    y, up, relief = _quarry_relief(c)
    ny, nz = len(y), len(up)
    back = _quarry_back(c)
    yy, uu = np.meshgrid(y, up, indexing="ij")
    front = np.stack([relief, yy, -uu], axis=-1).reshape(-1, 3)
    rear = np.stack([np.full_like(yy, back), yy, -uu], axis=-1).reshape(-1, 3)
    vertices = np.vstack([front, rear])
    n_front = ny * nz

    def index(i: int, j: int, rear_side: bool = False) -> int:
        return i * nz + j + (n_front if rear_side else 0)

    faces: list[tuple[int, int, int]] = []
    for i in range(ny - 1):
        for j in range(nz - 1):
            a, b, cc, d = index(i, j), index(i + 1, j), index(i + 1, j + 1), index(i, j + 1)
            faces += [(a, b, cc), (a, cc, d)]
            a, b, cc, d = (index(i, j, True), index(i + 1, j, True), index(i + 1, j + 1, True), index(i, j + 1, True))
            faces += [(a, cc, b), (a, d, cc)]
    # Boundary strips joining front and rear along the four edges of the grid.
    ring = [(i, 0) for i in range(ny)] + [(ny - 1, j) for j in range(1, nz)]
    ring += [(i, nz - 1) for i in range(ny - 2, -1, -1)] + [(0, j) for j in range(nz - 2, 0, -1)]
    for k, (i, j) in enumerate(ring):
        i2, j2 = ring[(k + 1) % len(ring)]
        a, b = index(i, j), index(i2, j2)
        ar, br = index(i, j, True), index(i2, j2, True)
        faces += [(a, ar, br), (a, br, b)]
    mesh = trimesh.Trimesh(vertices, np.array(faces), process=True)
    if not mesh.is_winding_consistent:
        raise RuntimeError("quarry face mesh has inconsistent winding")
    return _placed(mesh, c.position, math.radians(c.yaw_deg))


def _smooth_relief(ny: int, nz: int, correlation_cells: float, seed: int) -> FloatArray:
    """Unit-std Gaussian-filtered white noise on an ``(ny, nz)`` grid."""
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    field = gaussian_filter(rng.standard_normal((ny, nz)), sigma=correlation_cells, mode="reflect")
    std = float(field.std())
    return field / std if std > 0 else field


def _mesh_file(c: MeshFile) -> trimesh.Trimesh:
    try:
        loaded = trimesh.load(c.file, force="mesh")
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise ValueError("no triangles")
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise ValueError(
            f"structure {c.name!r}: file: expected a readable STL/OBJ/PLY mesh, {c.file} failed ({exc})"
        ) from None
    mesh = loaded.copy()
    mesh.apply_scale(c.scale)
    transform = np.eye(4)
    transform[:3, :3] = rotation_matrix(np.radians(c.pose.rpy_deg))
    transform[:3, 3] = c.pose.position
    mesh.apply_transform(transform)
    return _outward(mesh)


def ship_hull_mesh(
    length: float = 30.0,
    beam: float = 8.0,
    draft: float = 4.0,
    freeboard: float = 1.5,
    stations: int = 25,
    section_points: int = 13,
) -> trimesh.Trimesh:
    """A closed, simplified ship hull (the source of ``launch_configs/meshes/hull.stl``).

    Sections are superellipses (boxy midship, bilge rounded) with vertical topsides up
    to a flat deck; the half-beam narrows towards a fine bow and a fuller stern, the
    keel rises towards both ends.

    Args:
        length: Length of the hull along x (m).
        beam: Largest width along y (m).
        draft: Depth of the keel below the waterline (m).
        freeboard: Height of the deck above the waterline (m).
        stations: Number of cross-sections along the length (>= 3).
        section_points: Points on the underwater part of each section (>= 3).

    Returns:
        Watertight mesh in the hull's own frame: x forward (bow at +length/2), y
        starboard, z down, waterline at z = 0 (so the keel is at z = draft).
    """
    if min(length, beam, draft, freeboard) <= 0:
        raise ValueError(
            f"expected positive hull dimensions, got length={length} beam={beam} draft={draft} freeboard={freeboard}"
        )
    if stations < 3 or section_points < 3:
        raise ValueError(f"expected stations >= 3 and section_points >= 3, got {stations} and {section_points}")
    s = np.linspace(-0.98, 0.98, stations)  # stern (-) to bow (+); the ends are capped
    half_beam = 0.5 * beam * (1.0 - np.abs(s) ** np.where(s > 0, 2.5, 6.0))
    keel = draft * (1.0 - np.abs(s) ** 8)
    theta = np.linspace(0.0, np.pi, section_points)
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    exponent = 2.0 / 4.0  # superellipse of order 4
    rings = []
    for x, w, d in zip(s * 0.5 * length, half_beam, keel, strict=True):
        y = w * np.sign(cos_t) * np.abs(cos_t) ** exponent
        z = d * np.abs(sin_t) ** exponent
        ys = np.concatenate([[w], y, [-w]])
        zs = np.concatenate([[-freeboard], z, [-freeboard]])
        rings.append(np.stack([np.full_like(ys, x), ys, zs], axis=1))
    m = len(rings[0])
    vertices = np.vstack(rings + [rings[0].mean(axis=0, keepdims=True), rings[-1].mean(axis=0, keepdims=True)])
    stern_centre, bow_centre = len(vertices) - 2, len(vertices) - 1
    faces = []
    for i in range(stations - 1):
        for j in range(m):
            a, b = i * m + j, i * m + (j + 1) % m
            c, d = a + m, b + m
            faces += [(a, c, d), (a, d, b)]
    for j in range(m):
        faces.append((stern_centre, j, (j + 1) % m))
        last = (stations - 1) * m
        faces.append((bow_centre, last + (j + 1) % m, last + j))
    mesh = trimesh.Trimesh(vertices, np.array(faces), process=True)
    if not mesh.is_winding_consistent:
        raise RuntimeError("ship hull mesh has inconsistent winding")
    return _outward(mesh)


def _quarry_back(c: QuarryFace) -> float:
    return -(QUARRY_THICKNESS + 3.0 * c.roughness)


def _quarry_relief(c: QuarryFace) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The face's grid (along the face, up) and its relief, as :func:`_quarry_face` builds them."""
    ny = max(2, int(math.ceil(c.width / QUARRY_GRID_SPACING)) + 1)
    nz = max(2, int(math.ceil(c.height / QUARRY_GRID_SPACING)) + 1)
    relief = _smooth_relief(ny, nz, QUARRY_CORRELATION / QUARRY_GRID_SPACING, c.seed) * c.roughness
    # Keep the edges on the mean plane so the slab's sides stay flat and closed.
    relief[0, :] = relief[-1, :] = 0.0
    relief[:, 0] = relief[:, -1] = 0.0
    return np.linspace(-0.5 * c.width, 0.5 * c.width, ny), np.linspace(0.0, c.height, nz), relief
