"""Which map voxels are obstacles, and the coarse grid of water the vehicle can reach.

:func:`select_obstacles` applies the unknown policy of
:class:`~merrow.mapping.collision.CollisionSettings` to a map's dense view: it returns
the occupied voxels (checked with the full margin), the unknown voxels that go into the
unknown octree (checked with the unknown clearance) and the :class:`Reachability` grid
that stands for the unknown water beyond them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from merrow.frames import FloatArray
from merrow.mapping.dense_view import DenseView, VoxelState

if TYPE_CHECKING:
    from merrow.mapping.collision import CollisionSettings

__all__ = ["Reachability", "reachability", "select_obstacles"]

IndexBox = tuple[NDArray[np.int64], NDArray[np.int64]]


@dataclass(frozen=True)
class Reachability:
    """Connected water on a coarse grid: where the vehicle could possibly get to.

    A coarse cell (``factor`` voxels a side) is blocked when it holds an obstacle voxel;
    ``factor`` is chosen so that then every point of the cell lies closer to that voxel
    than the radius of the sphere inscribed in the vehicle box plus the smaller of the
    margin and the unknown clearance, i.e. the vehicle centre cannot be anywhere in the
    cell. Any collision-free path hence only crosses unblocked cells, and a place in
    another 26-connected component of unblocked cells than the vehicle is certainly
    unreachable (the converse need not hold).

    Attributes:
        labels: Component label of each coarse cell (0 blocked).
        origin: World position (NED, m) of the grid's corner.
        cell: Coarse cell side (m).
        margin: The margin (m) of the world it was built for; a world with a smaller
            margin must not use it.
    """

    labels: NDArray[np.int32]
    origin: FloatArray
    cell: float
    margin: float

    def blocked_at(self, position: FloatArray) -> bool:
        """True when ``position`` lies in a blocked cell (certainly in collision at ``margin``)."""
        o, c, shape = self.origin, self.cell, self.labels.shape
        i = math.floor((position[0] - o[0]) / c)
        j = math.floor((position[1] - o[1]) / c)
        k = math.floor((position[2] - o[2]) / c)
        if 0 <= i < shape[0] and 0 <= j < shape[1] and 0 <= k < shape[2]:
            return bool(self.labels[i, j, k] == 0)
        return False

    def label_at(self, positions: FloatArray) -> NDArray[np.int64]:
        """Component label of each position (0 blocked, -1 outside the grid)."""
        cells = np.floor((positions - self.origin) / self.cell).astype(np.int64)
        inside = np.all((cells >= 0) & (cells < np.asarray(self.labels.shape)), axis=1)
        out = np.full(len(positions), -1, dtype=np.int64)
        out[inside] = self.labels[tuple(cells[inside].T)]
        return out

    def labels_around(self, position: FloatArray) -> NDArray[np.int64]:
        """Labels of the components the vehicle at ``position`` is in.

        Its cell's, or when that cell is blocked (the vehicle was pushed into the margin)
        its neighbours'.
        """
        own = self.label_at(position[None, :])
        if own[0] > 0:
            return own
        cell = np.floor((position - self.origin) / self.cell).astype(np.int64)
        lo = np.maximum(cell - 1, 0)
        hi = np.minimum(cell + 2, np.asarray(self.labels.shape))
        if np.any(lo >= hi):
            return np.zeros(0, dtype=np.int64)
        around = np.unique(self.labels[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]])
        return around[around > 0].astype(np.int64)


def reachability(
    blocked: NDArray[np.bool_],
    offset: NDArray[np.int64],
    shape: tuple[int, ...],
    origin: FloatArray,
    res: float,
    inscribed: float,
    margin: float,
    outside_blocked: bool = False,
) -> Reachability:
    """Components of unblocked coarse cells of a grid of ``shape`` voxels.

    Of the grid, the block starting at voxel index ``offset`` is ``blocked`` where
    True; the rest is blocked when ``outside_blocked``, free otherwise. ``inscribed``
    (m) is the radius of the sphere inside the vehicle box plus the smallest clearance
    kept from any blocked voxel; ``margin`` (m) is recorded in the result.
    """
    # Largest factor k with (k - 1) * res * sqrt(3) < inscribed: the farthest point of a
    # k-voxel cell from a voxel inside it is (k - 1) voxel diagonals away.
    k = 1 + int(np.floor(inscribed / (res * np.sqrt(3.0)) - 1e-9))
    coarse = np.full([-(-n // k) for n in shape], outside_blocked, dtype=bool)
    start = (offset // k) * k
    cells = -(-(offset + np.asarray(blocked.shape) - start) // k)
    aligned = np.full(cells * k, outside_blocked, dtype=bool)
    a = offset - start
    aligned[a[0] : a[0] + blocked.shape[0], a[1] : a[1] + blocked.shape[1], a[2] : a[2] + blocked.shape[2]] = blocked
    end = np.asarray(shape) - start  # beyond the grid nothing is blocked (the bounds limit the centre)
    aligned[end[0] :, :, :] = False
    aligned[:, end[1] :, :] = False
    aligned[:, :, end[2] :] = False
    pooled = aligned.reshape(cells[0], k, cells[1], k, cells[2], k).any(axis=(1, 3, 5))
    c = start // k
    coarse[c[0] : c[0] + cells[0], c[1] : c[1] + cells[1], c[2] : c[2] + cells[2]] = pooled
    labels, _ = ndimage.label(~coarse, structure=np.ones((3, 3, 3), dtype=bool))
    return Reachability(labels.astype(np.int32), np.asarray(origin, dtype=float), k * res, margin)


def vehicle_boxes(positions: FloatArray | None, view: DenseView, size: FloatArray, margin: float) -> list[IndexBox]:
    """Voxel index ranges ``[a, b)`` of the box around each position that holds the vehicle at any heading."""
    if positions is None:
        return []
    # Any heading: the horizontal half extent of the yawed box (grown by the margin) is
    # its half diagonal; one voxel more so every voxel it touches is exempt.
    reach = float(np.hypot(0.5 * size[0] + margin, 0.5 * size[1] + margin))
    half = np.array([reach, reach, 0.5 * size[2] + margin]) + view.resolution
    shape = np.asarray(view.shape)
    out = []
    for p in positions:
        a = np.clip(np.floor((p - half - view.origin) / view.resolution).astype(np.int64), 0, shape)
        b = np.clip(np.floor((p + half - view.origin) / view.resolution).astype(np.int64) + 1, 0, shape)
        if np.all(b > a):
            out.append((a, b))
    return out


def _exempt(unknown: NDArray[np.bool_], boxes: list[IndexBox], lo: NDArray[np.int64]) -> None:
    """Clear ``unknown`` (a block starting at voxel ``lo``) inside the vehicle boxes."""
    for a, b in boxes:
        a = np.clip(a - lo, 0, unknown.shape)
        b = np.clip(b - lo, 0, unknown.shape)
        unknown[a[0] : b[0], a[1] : b[1], a[2] : b[2]] = False


def select_obstacles(
    view: DenseView, settings: CollisionSettings, size: FloatArray, positions: FloatArray | None
) -> tuple[NDArray[np.int64], NDArray[np.int64], Reachability]:
    """The obstacle voxels of a map under ``settings.unknown`` (rules in ``CollisionWorld.update_from_map``).

    Args:
        view: The map's dense view.
        settings: Margin, unknown clearance and unknown policy.
        size: Vehicle box extents (m).
        positions: (K, 3) vehicle positions (NED, m) whose boxes are exempt, or None.

    Returns:
        Indices (N, 3) of the occupied voxels, indices (U, 3) of the unknown voxels that
        go into the octree, and the reachability grid.
    """
    occ_idx = view.indices_with_state_occupied()
    policy = settings.unknown
    shape = np.asarray(view.shape)
    inscribed = float(size.min()) / 2.0 + min(settings.margin, settings.unknown_clearance)
    none = np.zeros((0, 3), dtype=np.int64)
    if policy == "obstacle":
        free = view.state == VoxelState.FREE
        free_any = [free.any(axis=(1, 2)), free.any(axis=(0, 2)), free.any(axis=(0, 1))]
        lows, highs = [], []
        if all(f.any() for f in free_any):
            lows.append(np.array([int(np.argmax(f)) for f in free_any]))
            highs.append(np.array([len(f) - int(np.argmax(f[::-1])) for f in free_any]))
        boxes = vehicle_boxes(positions, view, size, settings.margin)
        for a, b in boxes:
            lows.append(a)
            highs.append(b)
        if lows:
            lo = np.maximum(np.min(lows, axis=0) - 2, 0)
            hi = np.minimum(np.max(highs, axis=0) + 2, shape)
        else:
            lo = hi = np.zeros(3, dtype=np.int64)
        lo, hi = lo.astype(np.int64), np.maximum(hi, lo).astype(np.int64)
        block = view.state[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
        occupied = block == VoxelState.OCCUPIED
        unknown = block == VoxelState.UNKNOWN
        _exempt(unknown, boxes, lo)
        unknown_idx = none
        if unknown.size:
            water = ~(unknown | occupied)
            # Chebyshev distance <= 2 (two 26-connected dilations), as a separable box filter.
            near = ndimage.maximum_filter(water, size=5, mode="constant", cval=False)
            unknown_idx = np.argwhere(unknown & near) + lo
        reach = reachability(
            unknown | occupied, lo, view.shape, view.origin, view.resolution, inscribed, settings.margin, True
        )
    elif policy == "near_structure" and len(occ_idx):
        grow = int(np.ceil(settings.unknown_margin / view.resolution - 1e-9))
        lo = np.maximum(occ_idx.min(axis=0) - grow, 0)
        hi = np.minimum(occ_idx.max(axis=0) + grow + 1, shape)
        block = view.state[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
        # Unknown within unknown_margin (per axis) of an occupied voxel: a box
        # dilation, separable, so cheap on large blocks.
        occupied = block == VoxelState.OCCUPIED
        near_structure = ndimage.maximum_filter(occupied, size=2 * grow + 1, mode="constant", cval=False)
        unknown = (block == VoxelState.UNKNOWN) & near_structure
        _exempt(unknown, vehicle_boxes(positions, view, size, settings.margin), lo)
        # The shell along the block's sides too: passable unknown water lies beyond them.
        reachable = np.pad(~(unknown | occupied), 2, constant_values=True)
        near = ndimage.binary_dilation(reachable, structure=np.ones((3, 3, 3), dtype=bool), iterations=2)[
            2:-2, 2:-2, 2:-2
        ]
        unknown_idx = np.argwhere(unknown & near) + lo
        reach = reachability(
            unknown | occupied, lo, view.shape, view.origin, view.resolution, inscribed, settings.margin
        )
    else:
        inscribed = float(size.min()) / 2.0 + settings.margin  # only occupied voxels block
        reach = reachability(
            view.state == VoxelState.OCCUPIED,
            np.zeros(3, dtype=np.int64),
            view.shape,
            view.origin,
            view.resolution,
            inscribed,
            settings.margin,
        )
        unknown_idx = none
    return occ_idx, unknown_idx, reach
