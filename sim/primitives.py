"""Structure primitives a scenario can assemble into any structure: cylinders, boxes and ship hulls.

A :class:`Cylinder` runs between two points with a radius (a pile of any size, a brace
at any angle), capped flat at both ends; a :class:`Box` has a centre, a size and a yaw
(a wall, a deck, a slab); a :class:`ShipHull` is a smooth closed hull given by its
length, beam, draft, position and heading. Every mesh is closed (watertight), in the
NED world frame with normals pointing out of the material, and each type has an
exact point-containment formula matching its mesh (:func:`contains`) and its
axis-aligned extent (:func:`extent`), so a scenario is checked without building meshes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import trimesh
from numpy.typing import NDArray

from merrow import checks
from merrow.frames import FloatArray, rotation_matrix

CYLINDER_SECTIONS = 48
"""Segments around a cylinder: the chord error is ``r * (1 - cos(pi / 48))``, 0.2 % of the radius."""
HULL_STATIONS = 41
"""Cross-sections along a ship hull."""
HULL_SECTION_POINTS = 25
"""Points on the underwater half-section of a ship hull, keel to waterline on both sides."""
HULL_SECTION_EXPONENT = 2.5
"""Order of the superellipse of a hull's underwater sections (2 is an ellipse, larger is boxier)."""
HULL_END = 0.995
"""The hull's end stations, as a fraction of the half-length (the tips are closed by a fan)."""


@dataclass(frozen=True, kw_only=True)
class Cylinder:
    """A solid circular cylinder between two points, capped flat at both ends.

    Attributes:
        type: ``"cylinder"``.
        name: Label of the structure.
        start: Centre of one end cap, NED (m).
        end: Centre of the other end cap, NED (m); at least 1 mm from ``start``.
        radius: Radius (m), > 0.
    """

    type: Literal["cylinder"] = "cylinder"
    name: str = "cylinder"
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    radius: float

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "type", ["cylinder"])
        checks.length(self, "start", 3)
        checks.length(self, "end", 3)
        checks.positive(self, "radius")
        length = float(np.linalg.norm(np.subtract(self.end, self.start)))
        checks.require(length >= 1e-3, "end", f"{list(self.end)} must be at least 1 mm from start {list(self.start)}")

    @property
    def length(self) -> float:
        """Distance between the two cap centres (m)."""
        return float(np.linalg.norm(np.subtract(self.end, self.start)))


@dataclass(frozen=True, kw_only=True)
class Box:
    """A solid rectangular box turned about the vertical by ``yaw_deg``.

    Attributes:
        type: ``"box"``.
        name: Label of the structure.
        centre: Centre of the box, NED (m).
        size: ``[length, width, height]`` (m), each > 0: length along the heading
            ``yaw_deg``, width across it, height vertical.
        yaw_deg: Heading of the box's length axis, degrees clockwise from north.
    """

    type: Literal["box"] = "box"
    name: str = "box"
    centre: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "type", ["box"])
        checks.length(self, "centre", 3)
        checks.length(self, "size", 3)
        checks.positive(self, "size")


@dataclass(frozen=True, kw_only=True)
class ShipHull:
    """A smooth closed ship hull floating at the surface.

    In the hull's own frame (x forward, y starboard, z down, waterline at z = 0) the
    half-beam at ``s = 2 x / length`` is ``beam / 2 * sqrt(1 - |s|^3)`` and the keel
    depth ``draft * sqrt(1 - s^6)``; underwater sections are superellipses of order
    :data:`HULL_SECTION_EXPONENT`, topsides vertical up to a flat deck at ``freeboard``
    above the waterline.

    Attributes:
        type: ``"ship_hull"``.
        name: Label of the structure.
        position: Centre of the hull on its waterline, NED (m); its z is the waterline
            depth (0 for a ship afloat at the surface).
        heading_deg: Heading of the bow, degrees clockwise from north.
        length: Length overall (m), > 0.
        beam: Largest width (m), > 0 and at most ``length``.
        draft: Depth of the keel below the waterline (m), > 0.
        freeboard: Height of the deck above the waterline (m), >= 0.
    """

    type: Literal["ship_hull"] = "ship_hull"
    name: str = "ship_hull"
    position: tuple[float, float, float]
    heading_deg: float = 0.0
    length: float
    beam: float
    draft: float
    freeboard: float = 1.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "type", ["ship_hull"])
        checks.length(self, "position", 3)
        checks.positive(self, "length", "beam", "draft")
        checks.non_negative(self, "freeboard")
        checks.require(self.beam <= self.length, "beam", f"{self.beam} must not exceed length {self.length}")


Primitive = Cylinder | Box | ShipHull
"""Any primitive structure."""


def primitive_mesh(config: Primitive) -> trimesh.Trimesh:
    """The closed mesh of a primitive (NED, m, outward normals)."""
    if isinstance(config, Cylinder):
        mesh = trimesh.creation.cylinder(
            radius=config.radius, segment=np.array([config.start, config.end], dtype=float), sections=CYLINDER_SECTIONS
        )
        return _outward(mesh)
    if isinstance(config, Box):
        mesh = trimesh.creation.box(extents=config.size)
        return _placed(mesh, config.centre, config.yaw_deg)
    if isinstance(config, ShipHull):
        return _placed(_hull_local(config), config.position, config.heading_deg)
    raise TypeError(f"expected a primitive structure, got {type(config).__name__}")


def contains(config: Primitive, points: FloatArray) -> NDArray[np.bool_]:
    """Which (N, 3) NED points lie inside a primitive's material (the surface counts as inside)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if isinstance(config, Cylinder):
        a = np.asarray(config.start, dtype=float)
        axis = np.subtract(config.end, config.start) / config.length
        along = (p - a) @ axis
        radial = np.linalg.norm((p - a) - along[:, None] * axis, axis=1)
        return (along >= 0.0) & (along <= config.length) & (radial <= config.radius)
    if isinstance(config, Box):
        local = _local(p, config.centre, config.yaw_deg)
        return np.all(np.abs(local) <= 0.5 * np.asarray(config.size, dtype=float), axis=1)
    if isinstance(config, ShipHull):
        x, y, z = _local(p, config.position, config.heading_deg).T
        s = 2.0 * x / config.length
        half_beam, keel = _hull_half_beam(config, s), _hull_keel(config, s)
        ends = np.abs(s) <= 1.0
        topside = (z >= -config.freeboard) & (z <= 0.0) & (np.abs(y) <= half_beam)
        with np.errstate(divide="ignore", invalid="ignore"):
            n = HULL_SECTION_EXPONENT
            section = (np.abs(y) / half_beam) ** n + (np.maximum(z, 0.0) / keel) ** n
        underwater = (z > 0.0) & (section <= 1.0)
        return ends & (topside | underwater)
    raise TypeError(f"expected a primitive structure, got {type(config).__name__}")


def extent(config: Primitive) -> tuple[FloatArray, FloatArray]:
    """The axis-aligned box ``(lowest corner, highest corner)`` around a primitive (NED, m)."""
    if isinstance(config, Cylinder):
        a, b = np.asarray(config.start, dtype=float), np.asarray(config.end, dtype=float)
        axis = (b - a) / config.length
        # A disc of radius r normal to the axis reaches r * sqrt(1 - axis_i^2) along axis i.
        reach = config.radius * np.sqrt(np.clip(1.0 - axis * axis, 0.0, 1.0))
        return np.minimum(a, b) - reach, np.maximum(a, b) + reach
    if isinstance(config, Box):
        half = 0.5 * np.asarray(config.size, dtype=float)
        return _world_extent(_corners(-half, half), config.centre, config.yaw_deg)
    if isinstance(config, ShipHull):
        # The plan outline is widest at and above the waterline: |y| <= half-beam(s).
        s = np.linspace(-1.0, 1.0, 2001)
        w = _hull_half_beam(config, s)
        x = 0.5 * config.length * np.concatenate([s, s])
        outline = np.column_stack([x, np.concatenate([w, -w]), np.zeros(len(x))])
        low, high = _world_extent(outline, config.position, config.heading_deg)
        low[2], high[2] = config.position[2] - config.freeboard, config.position[2] + config.draft
        return low, high
    raise TypeError(f"expected a primitive structure, got {type(config).__name__}")


def _hull_half_beam(c: ShipHull, s: FloatArray) -> FloatArray:
    return np.asarray(0.5 * c.beam * np.sqrt(np.clip(1.0 - np.abs(s) ** 3, 0.0, None)), dtype=float)


def _hull_keel(c: ShipHull, s: FloatArray) -> FloatArray:
    return np.asarray(c.draft * np.sqrt(np.clip(1.0 - s**6, 0.0, None)), dtype=float)


def _hull_local(c: ShipHull) -> trimesh.Trimesh:
    """The hull in its own frame: rings of (deck, starboard topside, section, port topside) points."""
    s = np.linspace(-HULL_END, HULL_END, HULL_STATIONS)
    theta = np.linspace(0.0, math.pi, HULL_SECTION_POINTS)  # starboard waterline, keel, port waterline
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    power = 2.0 / HULL_SECTION_EXPONENT
    rings = []
    for si, w, d in zip(s, _hull_half_beam(c, s), _hull_keel(c, s), strict=True):
        ys = w * np.sign(cos_t) * np.abs(cos_t) ** power
        zs = d * np.abs(sin_t) ** power
        if c.freeboard > 0.0:
            ys = np.concatenate([[w], ys, [-w]])
            zs = np.concatenate([[-c.freeboard], zs, [-c.freeboard]])
        rings.append(np.column_stack([np.full_like(ys, 0.5 * c.length * si), ys, zs]))
    m = len(rings[0])
    tips = [rings[0].mean(axis=0), rings[-1].mean(axis=0)]
    tips[0][0], tips[1][0] = -0.5 * c.length, 0.5 * c.length
    vertices = np.vstack([*rings, tips[0][None], tips[1][None]])
    stern, bow = len(vertices) - 2, len(vertices) - 1
    faces = []
    for i in range(HULL_STATIONS - 1):
        for j in range(m):
            a, b = i * m + j, i * m + (j + 1) % m
            faces += [(a, a + m, b + m), (a, b + m, b)]
    last = (HULL_STATIONS - 1) * m
    for j in range(m):
        faces += [(stern, j, (j + 1) % m), (bow, last + (j + 1) % m, last + j)]
    mesh = trimesh.Trimesh(vertices, np.array(faces), process=True)
    if not mesh.is_winding_consistent:
        raise RuntimeError("ship hull mesh has inconsistent winding")
    return _outward(mesh)


def _outward(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    if mesh.is_watertight and mesh.volume < 0:
        mesh.invert()
    return mesh


def _placed(mesh: trimesh.Trimesh, position: tuple[float, float, float], yaw_deg: float) -> trimesh.Trimesh:
    transform = np.eye(4)
    transform[:3, :3] = rotation_matrix([0.0, 0.0, math.radians(yaw_deg)])
    transform[:3, 3] = position
    mesh.apply_transform(transform)
    return _outward(mesh)


def _local(p: FloatArray, position: tuple[float, float, float], yaw_deg: float) -> FloatArray:
    """(N, 3) points in a frame turned by ``yaw_deg`` about z at ``position``."""
    rotation = rotation_matrix([0.0, 0.0, math.radians(yaw_deg)])
    return np.asarray((p - np.asarray(position, dtype=float)) @ rotation, dtype=float)


def _corners(low: FloatArray, high: FloatArray) -> FloatArray:
    return np.array([(x, y, z) for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])])


def _world_extent(
    corners: FloatArray, position: tuple[float, float, float], yaw_deg: float
) -> tuple[FloatArray, FloatArray]:
    world = corners @ rotation_matrix([0.0, 0.0, math.radians(yaw_deg)]).T + np.asarray(position, dtype=float)
    return world.min(axis=0), world.max(axis=0)
