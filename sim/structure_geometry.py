"""Point queries on the structures without building their meshes: containment and extent.

The loader uses them to check a scenario (a start pose inside a structure, a structure
outside the bounds) in well under a millisecond per parametric structure: each
structure type has an exact formula matching the mesh :mod:`merrow.sim.structures`
builds; a mesh file is loaded once and tested with trimesh.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray

from merrow.frames import FloatArray, rotation_matrix
from merrow.sim import primitives
from merrow.sim.structures import (
    SCOUR_BERM_HEIGHT,
    GravityBase,
    HarbourWall,
    MeshFile,
    Monopile,
    QuarryFace,
    Structure,
    TestTank,
    _mesh_file,
    _quarry_back,
    _quarry_relief,
)


def structure_contains(config: Structure, points: Any) -> NDArray[np.bool_]:
    """Which points lie inside the solid material of a structure (on the surface counts as inside).

    Analytic for every parametric type, so checking a scenario costs microseconds; a
    mesh file is loaded (once per file) and tested with :meth:`trimesh.Trimesh.contains`
    when it is watertight, otherwise nothing counts as inside it.

    Args:
        config: One structure.
        points: (N, 3) or (3,) NED positions (m).

    Returns:
        (N,) flags.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if isinstance(config, (primitives.Cylinder, primitives.Box, primitives.ShipHull)):
        return primitives.contains(config, p)
    if isinstance(config, (GravityBase, Monopile)):
        height = config.position[2] - p[:, 2]  # above the foot
        radial = np.hypot(p[:, 0] - config.position[0], p[:, 1] - config.position[1])
        total = config.position[2] - config.top_depth
        return (height >= 0.0) & (height <= total) & (radial <= _profile_radius(config, height))
    if isinstance(config, HarbourWall):
        x, y, z = _local(p, config.position, config.yaw_deg)
        return (
            (x >= -config.thickness)
            & (x <= 0.0)
            & (np.abs(y) <= 0.5 * config.length)
            & (z >= -config.height)
            & (z <= 0.0)
        )
    if isinstance(config, TestTank):
        x, y, z = _local(p, config.position, 0.0)
        hx, hy, t = 0.5 * config.size[0], 0.5 * config.size[1], config.wall_thickness
        outer = (np.abs(x) <= hx + t) & (np.abs(y) <= hy + t) & (z >= -config.size[2]) & (z <= t)
        cavity = (np.abs(x) < hx) & (np.abs(y) < hy) & (z < 0.0)
        return outer & ~cavity
    if isinstance(config, QuarryFace):
        x, y, z = _local(p, config.position, config.yaw_deg)
        grid_y, grid_up, relief = _quarry_relief(config)
        inside = (np.abs(y) <= 0.5 * config.width) & (-z >= 0.0) & (-z <= config.height)
        front = np.zeros(len(p))
        if inside.any():
            from scipy.interpolate import RegularGridInterpolator

            front[inside] = RegularGridInterpolator((grid_y, grid_up), relief)(np.column_stack([y[inside], -z[inside]]))
        return inside & (x >= _quarry_back(config)) & (x <= front)
    if isinstance(config, MeshFile):
        mesh = _placed_mesh_file(config)
        return mesh.contains(p) if mesh.is_watertight else np.zeros(len(p), dtype=bool)
    raise TypeError(f"expected a structure config, got {type(config).__name__}")


def structure_extent(config: Structure) -> tuple[FloatArray, FloatArray]:
    """The axis-aligned box ``(lowest corner, highest corner)`` around a structure (NED, m)."""
    if isinstance(config, (primitives.Cylinder, primitives.Box, primitives.ShipHull)):
        return primitives.extent(config)
    if isinstance(config, (GravityBase, Monopile)):
        radius = (
            max(config.slab_radius, config.shaft_radius)
            if isinstance(config, GravityBase)
            else max(config.pile_radius, config.transition_piece_radius, config.scour_protection_radius)
        )
        centre = np.asarray(config.position, dtype=float)
        return centre - (radius, radius, centre[2] - config.top_depth), centre + (radius, radius, 0.0)
    if isinstance(config, HarbourWall):
        corners = _box_corners(
            (-config.thickness, 0.0), (-0.5 * config.length, 0.5 * config.length), (-config.height, 0.0)
        )
        return _world_extent(corners, config.position, config.yaw_deg)
    if isinstance(config, TestTank):
        hx, hy, t = (
            0.5 * config.size[0] + config.wall_thickness,
            0.5 * config.size[1] + config.wall_thickness,
            config.wall_thickness,
        )
        return _world_extent(_box_corners((-hx, hx), (-hy, hy), (-config.size[2], t)), config.position, 0.0)
    if isinstance(config, QuarryFace):
        relief = _quarry_relief(config)[2]
        corners = _box_corners(
            (_quarry_back(config), float(relief.max())),
            (-0.5 * config.width, 0.5 * config.width),
            (-config.height, 0.0),
        )
        return _world_extent(corners, config.position, config.yaw_deg)
    if isinstance(config, MeshFile):
        bounds = _placed_mesh_file(config).bounds
        return np.asarray(bounds[0], dtype=float), np.asarray(bounds[1], dtype=float)
    raise TypeError(f"expected a structure config, got {type(config).__name__}")


def _profile_radius(c: GravityBase | Monopile, height: FloatArray) -> FloatArray:
    """Radius of a structure of revolution at each height above its foot (m)."""
    if isinstance(c, GravityBase):
        shaft_bottom = c.slab_height + c.cone_height
        cone = c.cone_base_radius + (c.cone_top_radius - c.cone_base_radius) * (height - c.slab_height) / c.cone_height
        return np.where(height <= c.slab_height, c.slab_radius, np.where(height <= shaft_bottom, cone, c.shaft_radius))
    tp_bottom = c.position[2] - c.transition_piece_bottom_depth
    radius = np.where(height < tp_bottom, c.pile_radius, c.transition_piece_radius)
    if c.scour_protection_radius > 0.0:
        berm = c.scour_protection_radius + (c.pile_radius - c.scour_protection_radius) * height / SCOUR_BERM_HEIGHT
        radius = np.where(height <= SCOUR_BERM_HEIGHT, np.maximum(radius, berm), radius)
    return np.asarray(radius, dtype=float)


def _local(
    p: FloatArray, position: tuple[float, float, float], yaw_deg: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Points in a structure's local frame (rotated by ``-yaw`` about z around ``position``)."""
    d = p - np.asarray(position, dtype=float)
    yaw = math.radians(yaw_deg)
    c, s = math.cos(yaw), math.sin(yaw)
    return c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]


def _box_corners(xs: tuple[float, float], ys: tuple[float, float], zs: tuple[float, float]) -> FloatArray:
    return np.array([(x, y, z) for x in xs for y in ys for z in zs], dtype=float)


def _world_extent(
    corners: FloatArray, position: tuple[float, float, float], yaw_deg: float
) -> tuple[FloatArray, FloatArray]:
    world = corners @ rotation_matrix([0.0, 0.0, math.radians(yaw_deg)]).T + np.asarray(position, dtype=float)
    return world.min(axis=0), world.max(axis=0)


@functools.lru_cache(maxsize=16)
def _placed_mesh_file(c: MeshFile) -> trimesh.Trimesh:
    """A mesh file's placed mesh, loaded once per structure (callers must not modify it)."""
    return _mesh_file(c)
