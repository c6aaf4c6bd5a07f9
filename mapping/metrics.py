"""Map metrics: known volume, frontier count, surface voxels, ground-truth coverage."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from merrow.mapping.dense_view import OUTSIDE, DenseView, VoxelState
from merrow.mapping.occupancy import OccupancyMap

__all__ = ["MapMetrics", "map_metrics", "surface_coverage", "occupied_surface_voxels"]

_FACE = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64)
_CUBE_SELF = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], dtype=np.int64)


@dataclass(frozen=True)
class MapMetrics:
    """Summary of a map.

    Attributes:
        known_volume: Volume (m^3) of free plus occupied voxels inside the bounds.
        free_volume: Volume (m^3) of free voxels.
        occupied_volume: Volume (m^3) of occupied voxels.
        unknown_volume: Volume (m^3) of unknown voxels inside the bounds.
        frontier_count: Number of frontier voxels.
        occupied_surface_voxels: Occupied voxels with at least one free face neighbour
            (the structure's surface as seen).
        coverage: Area-weighted fraction of the ground-truth surface samples whose
            voxel or a touching voxel (26-neighbourhood) is occupied; ``None`` without
            ground truth.
    """

    known_volume: float
    free_volume: float
    occupied_volume: float
    unknown_volume: float
    frontier_count: int
    occupied_surface_voxels: int
    coverage: float | None


def _gather(view: DenseView, idx: NDArray[np.int64], offsets: NDArray[np.int64]) -> NDArray[np.int8]:
    nb = idx[:, None, :] + offsets[None, :, :]
    shape = np.asarray(view.shape)
    inside = np.all((nb >= 0) & (nb < shape), axis=2)
    clipped = np.clip(nb, 0, shape - 1)
    states = view.state[clipped[..., 0], clipped[..., 1], clipped[..., 2]]
    return np.where(inside, states, np.int8(OUTSIDE)).astype(np.int8)


def occupied_surface_voxels(view: DenseView) -> int:
    """Occupied voxels with at least one free face neighbour."""
    idx = view.indices_with_state_occupied()
    if len(idx) == 0:
        return 0
    return int(np.any(_gather(view, idx, _FACE) == VoxelState.FREE, axis=1).sum())


def surface_coverage(view: DenseView, points: ArrayLike, area: ArrayLike | None = None) -> float:
    """Area-weighted fraction of surface samples that the map has as occupied.

    A sample counts as covered when its voxel or one of the 26 touching voxels is
    occupied (a sample on a voxel face may fall on either side). Samples outside the
    view's bounds are left out.

    Args:
        view: The dense view.
        points: (N, 3) ground-truth surface samples, NED (m).
        area: (N,) area (m^2) each sample stands for; equal weights when ``None``.

    Returns:
        Coverage in [0, 1]; 0 when no sample lies in the bounds.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    w = np.ones(len(p)) if area is None else np.asarray(area, dtype=float).reshape(-1)
    if len(w) != len(p):
        raise ValueError(f"area must have one entry per point ({len(p)}), got {len(w)}")
    idx = view.index_of(p)
    inside = view.contains_index(idx)
    idx, w = idx[inside], w[inside]
    if len(idx) == 0 or w.sum() <= 0.0:
        return 0.0
    covered = np.any(_gather(view, idx, _CUBE_SELF) == VoxelState.OCCUPIED, axis=1)
    return float(w[covered].sum() / w.sum())


def map_metrics(
    occupancy_map: OccupancyMap, surface_points: ArrayLike | None = None, surface_area: ArrayLike | None = None
) -> MapMetrics:
    """Metrics of a map, with coverage when ground-truth surface samples are given.

    Args:
        occupancy_map: The map.
        surface_points: (N, 3) ground-truth surface samples (e.g. ``SurfaceSamples.points``
            of the simulator's scene), NED (m).
        surface_area: (N,) area per sample (``SurfaceSamples.area``), optional.
    """
    view = occupancy_map.view
    counts = view.counts()
    cell = view.resolution**3
    coverage = None if surface_points is None else surface_coverage(view, surface_points, surface_area)
    return MapMetrics(
        known_volume=(counts[VoxelState.FREE] + counts[VoxelState.OCCUPIED]) * cell,
        free_volume=counts[VoxelState.FREE] * cell,
        occupied_volume=counts[VoxelState.OCCUPIED] * cell,
        unknown_volume=counts[VoxelState.UNKNOWN] * cell,
        frontier_count=occupancy_map.frontier_count,
        occupied_surface_voxels=occupied_surface_voxels(view),
        coverage=coverage,
    )
