"""The three viewpoint generators of the paper (section II).

A viewpoint is a pose ``[x, y, z, yaw]`` (NED, level attitude) from which the
simulated sensor is evaluated. The generators:

1. :func:`local_viewpoints`: random poses in a box around the vehicle (the paper's
   yellow box), headings uniform.
2. :func:`global_viewpoints`: poses on the boundary of the occupied map enlarged by a
   distance ``d``: for sampled occupied voxels, the point ``d`` along the local surface
   normal (both senses tried) is kept when no occupied voxel is closer to it than
   ``(1 - tolerance) d``, i.e. when it lies on the dilated map's boundary; it faces the
   voxel it came from.
3. :func:`frontier_viewpoints`: for each frontier cluster, the point at a distance
   along the cluster's outward normal, facing the cluster centre.

Every generator returns a :class:`ViewpointSet`; :func:`keep_valid` drops poses out
of bounds or in collision. Random sources take a numpy Generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from merrow.frames import FloatArray

SOURCES = ("local", "global", "frontier")


@dataclass(frozen=True)
class ViewpointSet:
    """Candidate viewpoints from one generator.

    Attributes:
        source: ``local``, ``global`` or ``frontier``.
        poses: (N, 4) ``[x, y, z, yaw]`` NED (m, rad).
        targets: (N, 3) the point each viewpoint was made to look at (nan for local).
    """

    source: str
    poses: FloatArray
    targets: FloatArray

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"ViewpointSet.source: expected one of {SOURCES}, got {self.source!r}")
        poses = np.asarray(self.poses, dtype=float).reshape(-1, 4)
        targets = np.asarray(self.targets, dtype=float).reshape(-1, 3)
        if len(poses) != len(targets):
            raise ValueError(f"ViewpointSet: {len(poses)} poses but {len(targets)} targets")
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "targets", targets)

    def __len__(self) -> int:
        return len(self.poses)

    def subset(self, keep: NDArray[np.bool_] | NDArray[np.intp]) -> ViewpointSet:
        """The viewpoints selected by a mask or index array."""
        return ViewpointSet(self.source, self.poses[keep], self.targets[keep])


def _facing(positions: FloatArray, targets: FloatArray) -> FloatArray:
    delta = targets - positions
    return np.arctan2(delta[:, 1], delta[:, 0])


def local_viewpoints(rng: np.random.Generator, center: ArrayLike, box_size: ArrayLike, count: int) -> ViewpointSet:
    """Random poses uniformly in an axis-aligned box centred on the vehicle.

    Args:
        rng: Random source.
        center: (3,) box centre, NED (m): the vehicle position.
        box_size: (3,) edge lengths of the box (m).
        count: Number of poses.
    """
    center = np.asarray(center, dtype=float).reshape(3)
    half = 0.5 * np.asarray(box_size, dtype=float).reshape(3)
    positions = rng.uniform(center - half, center + half, size=(count, 3))
    yaws = rng.uniform(-np.pi, np.pi, size=count)
    return ViewpointSet("local", np.column_stack([positions, yaws]), np.full((count, 3), np.nan))


def surface_normals(points: FloatArray, tree: cKDTree, radius: float, indices: NDArray[np.intp]) -> FloatArray:
    """Unit normals (PCA: least-variance direction of the neighbours within ``radius``)
    of ``points[indices]``; the sign is arbitrary."""
    normals = np.zeros((len(indices), 3))
    for row, neighbours in enumerate(tree.query_ball_point(points[indices], radius)):
        local = points[neighbours]
        if len(local) < 3:
            normals[row] = [1.0, 0.0, 0.0]
            continue
        _, vectors = np.linalg.eigh(np.cov((local - local.mean(axis=0)).T))
        normals[row] = vectors[:, 0]
    return normals


def global_viewpoints(rng: np.random.Generator, occupied: ArrayLike, distance: float, count: int, resolution: float, tolerance: float = 0.15) -> ViewpointSet:
    """Poses on the boundary of the occupied map dilated by ``distance``, facing the map.

    Args:
        rng: Random source (which occupied voxels are sampled).
        occupied: (M, 3) occupied voxel centres, NED (m).
        distance: Dilation distance (m).
        count: Number of occupied voxels sampled (each yields up to two poses).
        resolution: Voxel size (m), sets the normal-estimation neighbourhood.
        tolerance: Fraction of ``distance`` by which another occupied voxel may be
            closer than the source voxel before the pose is rejected.
    """
    occupied = np.asarray(occupied, dtype=float).reshape(-1, 3)
    if len(occupied) < 3 or count <= 0:
        return ViewpointSet("global", np.empty((0, 4)), np.empty((0, 3)))
    tree = cKDTree(occupied)
    picks = rng.choice(len(occupied), size=min(count, len(occupied)), replace=False)
    normals = surface_normals(occupied, tree, 3.0 * resolution, picks)
    sources = np.concatenate([occupied[picks], occupied[picks]])
    candidates = sources + distance * np.concatenate([normals, -normals])
    nearest, _ = tree.query(candidates)
    keep = nearest >= (1.0 - tolerance) * distance
    positions, targets = candidates[keep], sources[keep]
    return ViewpointSet("global", np.column_stack([positions, _facing(positions, targets)]), targets)


def frontier_viewpoints(centres: ArrayLike, normals: ArrayLike, distance: float) -> ViewpointSet:
    """One pose per frontier cluster: ``distance`` along its outward normal, facing its centre.

    Args:
        centres: (K, 3) cluster centres, NED (m).
        normals: (K, 3) outward unit normals (towards the unknown side).
        distance: Stand-off along the normal (m).
    """
    centres = np.asarray(centres, dtype=float).reshape(-1, 3)
    normals = np.asarray(normals, dtype=float).reshape(-1, 3)
    positions = centres + distance * normals
    yaws = _facing(positions, centres)
    # A normal pointing straight up or down gives no heading: face along the normal's
    # horizontal part, or north when there is none.
    vertical = np.linalg.norm(normals[:, :2], axis=1) < 1e-6
    yaws[vertical] = 0.0
    return ViewpointSet("frontier", np.column_stack([positions, yaws]), centres)


def keep_valid(viewpoints: ViewpointSet, bounds_min: ArrayLike, bounds_max: ArrayLike, in_collision: NDArray[np.bool_]) -> ViewpointSet:
    """Drop viewpoints outside the bounds or flagged in collision.

    Args:
        viewpoints: The candidates.
        bounds_min: (3,) lowest corner of the exploration volume (m).
        bounds_max: (3,) highest corner (m).
        in_collision: (N,) collision flag of each candidate (from the collision world).
    """
    positions = viewpoints.poses[:, :3]
    inside = np.all((positions >= np.asarray(bounds_min)) & (positions <= np.asarray(bounds_max)), axis=1)
    return viewpoints.subset(inside & ~np.asarray(in_collision, dtype=bool))
