"""Frontier voxels: rules, incremental maintenance on the dense view, clustering.

Two voxel rules (``FrontierSettings.rule``), both on the 6 face neighbours and
treating voxels outside the map bounds as neither free nor unknown:

* ``"surface"`` (the paper's frontier, the boundary between the mapped structure and
  what is yet to be explored): an OCCUPIED voxel ``v`` with at least one FREE voxel
  among its 26 neighbours is a frontier voxel when at least one face neighbour ``u``
  is UNKNOWN and lies along the seen surface, neither behind nor in front of it:
  ``-behind_cos <= dot(u - v, n) <= front_cos``, with ``n`` the unit normal of the
  seen surface at ``v`` (a plane fitted to ``v`` and its occupied 26-neighbours,
  oriented towards the free ones; the mean direction to the free neighbours where no
  plane fits). Behind the surface is the structure's never-observable inside; in
  front of it is water that no ray happened to cross. What remains is where the
  surface continues into unknown space.
* ``"classic"`` (free/unknown boundary, for the baselines): a FREE voxel with at
  least one UNKNOWN face neighbour.

The unknown side of a frontier voxel is the unit mean of the offsets to its
qualifying unknown face neighbours; a cluster's ``unknown_direction`` is the normalised
sum of those over its voxels. On a surface frontier it runs along the surface, towards
its unseen part.

A cluster's ``normal``, along which the paper places the frontier viewpoint facing the
cluster centre, is the outward normal of the structure's surface at the cluster: a plane
fitted (SVD) to the occupied voxels within ``normal_radius`` of the cluster voxel nearest
the cluster's centre, oriented towards the free water there (away from the structure's
inside); where they fit no plane, the direction from the occupied to the free voxels of
that neighbourhood. Classic (free/unknown) clusters have no surface: their normal is the
unknown direction. (The unknown direction as the normal, used before, looks at a cluster
at a grazing angle. Measured with ``benchmarks/exploration.py``, seed 0: gravity base
25.9 % coverage in 300 s against 37.5 % with the surface normal; monopile 34.1 % in 200 s
against 31.3 %, the one case where it did better.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from merrow import checks
from merrow.frames import FloatArray
from merrow.mapping.dense_view import OUTSIDE, DenseView, VoxelState
from merrow.mapping.kernels import touching_components

__all__ = [
    "FrontierSettings",
    "FrontierCluster",
    "frontier_flags",
    "outward_normal",
    "unknown_side",
    "update_frontiers",
    "recompute_frontiers",
    "cluster_frontiers",
]

IntArray = NDArray[np.int64]

_FACE = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64)
_CUBE = np.array(
    [[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)], dtype=np.int64
)
_CUBE_UNIT = _CUBE / np.linalg.norm(_CUBE, axis=1, keepdims=True)
_CUBE_SELF = np.vstack([np.zeros((1, 3), dtype=np.int64), _CUBE])


@dataclass(frozen=True)
class FrontierSettings:
    """Frontier rule and clustering.

    Attributes:
        rule: ``"surface"`` (occupied/unknown, the paper's) or ``"classic"`` (free/unknown).
        behind_cos: Surface rule only: an unknown neighbour is ignored when the cosine
            between its offset and the seen side ``n`` is below ``-behind_cos``
            (0.5: more than 30 degrees behind the surface's tangent plane).
        front_cos: Surface rule only: an unknown neighbour is ignored when that cosine
            exceeds ``front_cos`` (0.5: more than 30 degrees in front of the tangent
            plane). Water in front of a seen surface that no ray happened to cross is
            not where the surface continues; counting it would make nearly every voxel
            of a surface seen at a slant a frontier voxel.
        cluster_distance: Largest distance (m) between two voxels of one cluster;
            ``None`` gives 26-connectivity (touching voxels).
        min_cluster_size: Clusters with fewer voxels are dropped.
        normal_radius: Radius (m) of the neighbourhood the surface normal is fitted to:
            about 5 voxels of the default map, wide enough for a plane through the noise
            of a stereo surface, narrow enough to stay on one face of a structure.
    """

    rule: Literal["surface", "classic"] = "surface"
    behind_cos: float = 0.5
    front_cos: float = 0.5
    cluster_distance: float | None = None
    min_cluster_size: int = 3
    normal_radius: float = 1.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "rule", ("surface", "classic"))
        checks.positive(self, "normal_radius")
        checks.in_range(self, "behind_cos", -1.0, 1.0)
        checks.in_range(self, "front_cos", -1.0, 1.0)
        checks.positive(self, "cluster_distance")
        checks.in_range(self, "min_cluster_size", 1)


@dataclass(frozen=True)
class FrontierCluster:
    """A connected group of frontier voxels.

    Attributes:
        center: Mean of the voxel centres, NED (m).
        size: Number of voxels.
        normal: Unit normal along which the cluster is viewed (NED): the structure's
            outward surface normal at the cluster (``unknown_direction`` for the classic
            rule), see the module docstring.
        extent: Size (m) of the cluster's axis-aligned bounding box.
        points: (size, 3) voxel centres, NED (m).
        indices: (size, 3) grid indices in the dense view.
        unknown_direction: Unit vector from the cluster into the unknown side (NED).
    """

    center: FloatArray
    size: int
    normal: FloatArray
    extent: FloatArray
    points: FloatArray
    indices: IntArray
    unknown_direction: FloatArray


def _neighbour_states(view: DenseView, idx: IntArray, offsets: IntArray) -> NDArray[np.int8]:
    nb = idx[:, None, :] + offsets[None, :, :]
    shape = np.asarray(view.shape)
    inside = np.all((nb >= 0) & (nb < shape), axis=2)
    lin = (np.clip(nb, 0, shape - 1) * np.array([view.shape[1] * view.shape[2], view.shape[2], 1])).sum(axis=2)
    states = view.state.reshape(-1)[lin]
    return np.where(inside, states, np.int8(OUTSIDE)).astype(np.int8)


def _surface_normal(occupied: NDArray[np.bool_], free_side: FloatArray) -> FloatArray:
    """Unit normal of the seen surface at each voxel, pointing to its free side.

    The plane is fitted (PCA) to the voxel and its occupied 26-neighbours; where they
    do not define a plane, or the plane's normal is nearly tangent to the free side,
    the free side itself is used. At the rim of a patch seen at a grazing angle the
    free voxels lie towards the camera, not along the surface normal: the fitted
    plane keeps the structure's inside "behind" there too.
    """
    w = occupied.astype(float)  # (N, 26)
    count = w.sum(axis=1) + 1.0  # the voxel itself sits at offset 0
    mean = (w @ _CUBE) / count[:, None]
    second = np.einsum("nk,ki,kj->nij", w, _CUBE.astype(float), _CUBE.astype(float)) / count[:, None, None]
    cov = second - mean[:, :, None] * mean[:, None, :]
    values, vectors = np.linalg.eigh(cov)
    normal = vectors[:, :, 0]
    planar = (count >= 4.0) & (values[:, 1] > 2.0 * values[:, 0] + 1e-9)
    along = np.einsum("ni,ni->n", normal, free_side)
    normal = normal * np.where(along < 0.0, -1.0, 1.0)[:, None]
    usable = planar & (np.abs(along) > 0.3)
    return np.where(usable[:, None], normal, free_side)


def unknown_side(view: DenseView, idx: ArrayLike, settings: FrontierSettings) -> tuple[NDArray[np.bool_], FloatArray]:
    """Frontier test and unknown-side direction for voxels of the view.

    Args:
        view: The dense view.
        idx: (N, 3) grid indices inside the view.
        settings: Rule to apply.

    Returns:
        ``(is_frontier (N,), direction (N, 3))``; ``direction`` is the unit mean offset
        to the qualifying unknown face neighbours (zero where not a frontier voxel).
    """
    i = np.asarray(idx, dtype=np.int64).reshape(-1, 3)
    own = view.state[i[:, 0], i[:, 1], i[:, 2]]
    face = _neighbour_states(view, i, _FACE)
    qualifying = face == VoxelState.UNKNOWN
    if settings.rule == "classic":
        qualifying &= (own == VoxelState.FREE)[:, None]
    else:
        cube = _neighbour_states(view, i, _CUBE)
        free_side = (cube == VoxelState.FREE).astype(float) @ _CUBE_UNIT
        norm = np.linalg.norm(free_side, axis=1)
        has_free = norm > 1e-9
        free_side = np.where(has_free[:, None], free_side / np.where(has_free, norm, 1.0)[:, None], 0.0)
        seen_side = _surface_normal(cube == VoxelState.OCCUPIED, free_side)
        cos = seen_side @ _FACE.T.astype(float)  # (N, 6)
        qualifying &= (
            (cos >= -settings.behind_cos)
            & (cos <= settings.front_cos)
            & has_free[:, None]
            & (own == VoxelState.OCCUPIED)[:, None]
        )
    mask = qualifying.any(axis=1)
    direction = qualifying.astype(float) @ _FACE.astype(float)
    length = np.linalg.norm(direction, axis=1)
    direction = np.where(length[:, None] > 1e-9, direction / np.where(length > 1e-9, length, 1.0)[:, None], 0.0)
    return mask, direction


def frontier_flags(view: DenseView, idx: ArrayLike, settings: FrontierSettings) -> NDArray[np.bool_]:
    """Whether each grid index (N, 3) is a frontier voxel under ``settings.rule``."""
    return unknown_side(view, idx, settings)[0]


def update_frontiers(view: DenseView, changed: ArrayLike, settings: FrontierSettings) -> int:
    """Refresh ``view.frontier`` around voxels whose state changed.

    Only the changed voxels and their neighbours (26 for the surface rule, 6 for the
    classic rule) are re-evaluated: a voxel's flag depends on nothing farther.

    Args:
        view: The dense view, with ``state`` already updated.
        changed: (K, 3) grid indices whose state changed.
        settings: Rule to apply.

    Returns:
        The change in the number of frontier voxels.
    """
    c = np.asarray(changed, dtype=np.int64).reshape(-1, 3)
    if len(c) == 0:
        return 0
    offsets = _CUBE_SELF if settings.rule == "surface" else np.vstack([np.zeros((1, 3), dtype=np.int64), _FACE])
    wanted = VoxelState.OCCUPIED if settings.rule == "surface" else VoxelState.FREE
    flat_f = view.frontier.reshape(-1)
    lin_changed = view.linear(c)
    # Neighbours by linear offsets; only voxels on the grid's faces need the
    # per-axis path (their offsets would wrap around).
    shape = np.asarray(view.shape)
    interior = np.all((c >= 1) & (c <= shape - 2), axis=1)
    strides = np.array([view.shape[1] * view.shape[2], view.shape[2], 1], dtype=np.int64)
    nb_lin = (lin_changed[interior, None] + (offsets @ strides)[None, :]).reshape(-1)
    if not interior.all():
        edge = (c[~interior][:, None, :] + offsets[None, :, :]).reshape(-1, 3)
        nb_lin = np.concatenate([nb_lin, view.linear(edge[view.contains_index(edge)])])
    nb_lin = nb_lin[view.state.reshape(-1)[nb_lin] == wanted]
    lin = np.unique(nb_lin)
    touched = np.union1d(lin, lin_changed)
    before = int(flat_f[touched].sum())
    flat_f[lin_changed] = False
    flat_f[lin] = frontier_flags(view, view.unravel(lin), settings)
    after = int(flat_f[touched].sum())
    return after - before


def recompute_frontiers(view: DenseView, settings: FrontierSettings) -> None:
    """Recompute every frontier flag of the view (after loading a map)."""
    wanted = VoxelState.OCCUPIED if settings.rule == "surface" else VoxelState.FREE
    view.frontier[...] = False
    idx = np.argwhere(view.state == wanted).astype(np.int64)
    if len(idx):
        flags = frontier_flags(view, idx, settings)
        view.frontier[idx[flags, 0], idx[flags, 1], idx[flags, 2]] = True


def outward_normal(view: DenseView, anchor: ArrayLike, radius: float, fallback: ArrayLike) -> FloatArray:
    """Outward unit normal (NED) of the mapped surface at a grid index.

    A plane is fitted (SVD) to the occupied voxels within ``radius`` (m) of ``anchor``;
    its normal is oriented towards the free voxels of that neighbourhood, i.e. away from
    the structure's inside. Where the occupied voxels fit no plane (fewer than 3, or no
    direction of clearly least spread) the direction from their mean to the free voxels'
    mean is used; ``fallback`` where the neighbourhood has no free voxel either.
    """
    centre = np.asarray(anchor, dtype=np.int64).reshape(3)
    reach = int(np.ceil(radius / view.resolution))
    lo = np.maximum(centre - reach, 0)
    hi = np.minimum(centre + reach + 1, np.asarray(view.shape))
    block = view.state[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
    offsets = np.argwhere(np.ones(block.shape, dtype=bool)) + lo - centre
    near = np.linalg.norm(offsets, axis=1) <= radius / view.resolution
    states = block.reshape(-1)[near]
    offsets = offsets[near].astype(float)
    occupied = offsets[states == VoxelState.OCCUPIED]
    free = offsets[states == VoxelState.FREE]
    solid = occupied.mean(axis=0) if len(occupied) else np.zeros(3)
    towards_free = free.mean(axis=0) - solid if len(free) else np.asarray(fallback, dtype=float).reshape(3)
    normal = towards_free
    if len(occupied) >= 3:
        _, spread, axes = np.linalg.svd(occupied - solid, full_matrices=False)
        if spread[2] < 0.5 * spread[1]:
            normal = axes[2] if np.dot(axes[2], towards_free) >= 0.0 else -axes[2]
    length = float(np.linalg.norm(normal))
    if length < 1e-9:
        return np.asarray(fallback, dtype=float).reshape(3)
    return np.asarray(normal / length, dtype=float)


def cluster_frontiers(view: DenseView, settings: FrontierSettings) -> list[FrontierCluster]:
    """Group the view's frontier voxels into clusters, largest first.

    Voxels closer than ``settings.cluster_distance`` (default: touching, 26-connectivity)
    are linked and every connected component is a cluster.
    """
    idx = view.frontier_indices()
    if len(idx) == 0:
        return []
    if settings.cluster_distance is None:
        labels = touching_components(
            view.linear(idx), np.ascontiguousarray(idx), np.asarray(view.shape, dtype=np.int64)
        )
    else:
        pairs = cKDTree(idx.astype(float)).query_pairs(
            r=settings.cluster_distance / view.resolution, output_type="ndarray"
        )
        n = len(idx)
        graph = (
            coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
            if len(pairs)
            else coo_matrix((n, n))
        )
        _, labels = connected_components(graph, directed=False)
    _, direction = unknown_side(view, idx, settings)
    points = view.index_to_center(idx)
    order = np.argsort(labels, kind="stable")
    bounds = np.flatnonzero(np.diff(labels[order])) + 1
    clusters: list[FrontierCluster] = []
    for members in np.split(order, bounds):
        if len(members) < settings.min_cluster_size:
            continue
        pts = points[members]
        unknown = direction[members].sum(axis=0)
        length = np.linalg.norm(unknown)
        if length < 1e-9:
            # Balanced unknown sides: fall back to the PCA direction of least spread.
            centred = pts - pts.mean(axis=0)
            unknown = np.linalg.svd(centred, full_matrices=False)[2][-1] if len(pts) > 2 else np.array([1.0, 0.0, 0.0])
            length = np.linalg.norm(unknown)
        unknown = unknown / length
        center = pts.mean(axis=0)
        normal = unknown
        if settings.rule == "surface":
            anchor = idx[members][np.argmin(np.linalg.norm(pts - center, axis=1))]
            normal = outward_normal(view, anchor, settings.normal_radius, unknown)
        clusters.append(
            FrontierCluster(
                center=center,
                size=int(len(members)),
                normal=normal,
                extent=pts.max(axis=0) - pts.min(axis=0) + view.resolution,
                points=pts,
                indices=idx[members],
                unknown_direction=unknown,
            )
        )
    clusters.sort(key=lambda c: -c.size)
    return clusters
