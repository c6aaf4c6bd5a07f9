"""The three viewpoint generators of the paper (section II).

A viewpoint is a pose ``[x, y, z, yaw]`` (NED, level attitude) from which the
simulated sensor is evaluated. The generators:

1. :func:`local_viewpoints`: random poses in a box around the vehicle (the paper's
   yellow box), headings uniform.
2. :func:`global_viewpoints`: poses on the boundary of the occupied map enlarged by a
   distance ``d``: sampled occupied voxels are looked at from ``d`` away against their
   local surface normal (both senses tried), and a pose is kept when no occupied voxel
   is closer to it than ``(1 - tolerance) d``, i.e. when it lies on the dilated map's
   boundary.
3. :func:`frontier_viewpoints`: for each frontier cluster, a pose ``d`` away along its
   normal (:attr:`merrow.mapping.frontier.FrontierCluster.normal`, the structure's
   outward surface normal at the cluster), facing the cluster centre.

The global distance ``d`` is the paper's maximum sensing distance; missions take it
from the depth camera's range.

Both targeted generators use a :class:`CameraGeometry`: the heading is the one that
looks against the normal's horizontal part, and the pose is placed so that the target
sits on the camera's optical axis at distance ``d``: with a camera tilted down the
vehicle stands above and back from a wall, and can see horizontal surfaces (a slab's
top) that a level camera could not. Every generator returns a :class:`ViewpointSet`;
:func:`keep_valid` drops poses out of bounds or in collision. Random sources take a
numpy Generator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from merrow.frames import FloatArray, Pose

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


@dataclass(frozen=True)
class CameraGeometry:
    """Where the camera sits on the vehicle and where it looks.

    Attributes:
        axis: Unit viewing direction in the body frame (FRD); ``[1, 0, 0]`` for a level
            forward camera, ``[cos a, 0, sin a]`` for one tilted down by ``a``.
        offset: Camera position in the body frame (m).
    """

    axis: FloatArray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    offset: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        axis = np.asarray(self.axis, dtype=float).reshape(3)
        if np.linalg.norm(axis[:2]) < 1e-3:
            raise ValueError(f"CameraGeometry.axis: expected a camera that looks partly forward, got {axis}")
        object.__setattr__(self, "axis", axis / np.linalg.norm(axis))
        object.__setattr__(self, "offset", np.asarray(self.offset, dtype=float).reshape(3))

    @classmethod
    def from_mount(cls, mount: Pose) -> CameraGeometry:
        """From the camera mount pose in the body frame (its x axis is the viewing direction)."""
        return cls(mount.rotation[:, 0], mount.position)

    def stand_off(self, targets: FloatArray, normals: FloatArray, distance: float) -> FloatArray:
        """Poses (N, 4) that see each target on the optical axis from ``distance`` away.

        Each heads against the normal's horizontal part (north where it has none).
        """
        targets = np.asarray(targets, dtype=float).reshape(-1, 3)
        normals = np.asarray(normals, dtype=float).reshape(-1, 3)
        horizontal = np.linalg.norm(normals[:, :2], axis=1)
        yaws = np.where(horizontal > 1e-6, np.arctan2(-normals[:, 1], -normals[:, 0]), 0.0)
        yaws -= np.arctan2(self.axis[1], self.axis[0])  # a camera looking off the bow
        c, s = np.cos(yaws), np.sin(yaws)

        def rotate(v: FloatArray) -> FloatArray:
            return np.column_stack([c * v[0] - s * v[1], s * v[0] + c * v[1], np.full(len(yaws), v[2])])

        camera = targets - distance * rotate(self.axis)
        return np.column_stack([camera - rotate(self.offset), yaws])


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
    """Unit normals of ``points[indices]``; the sign is arbitrary.

    PCA: a normal is the least-variance direction of the neighbours within ``radius``.
    """
    normals = np.zeros((len(indices), 3))
    normals[:, 0] = 1.0
    rows, covariances = [], []
    for row, neighbours in enumerate(tree.query_ball_point(points[indices], radius)):
        local = points[neighbours]
        if len(local) >= 3:
            rows.append(row)
            covariances.append(np.cov((local - local.mean(axis=0)).T))
    if rows:
        # One batched call: the same symmetric solver runs on each matrix.
        _, vectors = np.linalg.eigh(np.stack(covariances))
        normals[rows] = vectors[:, :, 0]
    return normals


def global_viewpoints(
    rng: np.random.Generator,
    occupied: ArrayLike,
    distance: float,
    count: int,
    resolution: float,
    camera: CameraGeometry = CameraGeometry(),
    tolerance: float = 0.15,
) -> ViewpointSet:
    """Poses on the boundary of the occupied map dilated by ``distance``, facing the map.

    Args:
        rng: Random source (which occupied voxels are sampled).
        occupied: (M, 3) occupied voxel centres, NED (m).
        distance: Dilation distance (m).
        count: Number of occupied voxels sampled (each yields up to two poses).
        resolution: Voxel size (m), sets the normal-estimation neighbourhood.
        camera: Where the camera looks from the vehicle.
        tolerance: Fraction of ``distance`` by which another occupied voxel may be
            closer to the camera than the target before the pose is rejected.
    """
    occupied = np.asarray(occupied, dtype=float).reshape(-1, 3)
    if len(occupied) < 3 or count <= 0:
        return ViewpointSet("global", np.empty((0, 4)), np.empty((0, 3)))
    # Unbalanced, non-compact nodes: several times faster to build for one cycle's
    # queries, which return exactly the same neighbours and distances.
    tree = cKDTree(occupied, balanced_tree=False, compact_nodes=False)
    picks = rng.choice(len(occupied), size=min(count, len(occupied)), replace=False)
    normals = surface_normals(occupied, tree, 3.0 * resolution, picks)
    targets = np.concatenate([occupied[picks], occupied[picks]])
    poses = camera.stand_off(targets, np.concatenate([normals, -normals]), distance)
    yaw_cos, yaw_sin = np.cos(poses[:, 3]), np.sin(poses[:, 3])
    lens = poses[:, :3] + np.column_stack(
        [
            yaw_cos * camera.offset[0] - yaw_sin * camera.offset[1],
            yaw_sin * camera.offset[0] + yaw_cos * camera.offset[1],
            np.full(len(poses), camera.offset[2]),
        ]
    )
    # Only whether something is closer than the bound matters (inf beyond it).
    bound = (1.0 - tolerance) * distance
    nearest, _ = tree.query(lens, distance_upper_bound=bound)
    keep = nearest >= bound
    return ViewpointSet("global", poses[keep], targets[keep])


def frontier_viewpoints(
    centres: ArrayLike, normals: ArrayLike, distance: float, camera: CameraGeometry = CameraGeometry()
) -> ViewpointSet:
    """One pose per frontier cluster, ``distance`` from its centre on the side its outward normal points to.

    The centre lies on the camera's optical axis.

    Args:
        centres: (K, 3) cluster centres, NED (m).
        normals: (K, 3) unit normals to stand off along (the clusters' outward surface normals).
        distance: Stand-off (m).
        camera: Where the camera looks from the vehicle.
    """
    centres = np.asarray(centres, dtype=float).reshape(-1, 3)
    normals = np.asarray(normals, dtype=float).reshape(-1, 3)
    return ViewpointSet("frontier", camera.stand_off(centres, normals, distance), centres)


def keep_valid(
    viewpoints: ViewpointSet, bounds_min: ArrayLike, bounds_max: ArrayLike, in_collision: NDArray[np.bool_]
) -> ViewpointSet:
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
