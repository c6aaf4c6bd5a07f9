"""Dividing the remaining frontier of a shared map among the vehicles of a fleet.

The frontier voxels (where the seen surface continues into the unknown: the work left)
are binned into cubic cells of ``cell`` metres; every cell is one unit of work. The
units are assigned to the vehicles by :func:`scipy.optimize.linear_sum_assignment` on
the straight-line distance from each vehicle to each unit, with every vehicle taking at
most ``ceil(units / vehicles)`` of them: the nearest work goes to each vehicle while
the work stays balanced (a capacity-constrained Voronoi partition). A viewpoint belongs
to the share of the vehicle that owns the frontier voxel nearest the point it looks at
(its own position for a local viewpoint, which looks at nothing in particular).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from merrow import checks
from merrow.frames import FloatArray

__all__ = ["WorkShareSettings", "WorkShares", "divide_work"]


@dataclass(frozen=True)
class WorkShareSettings:
    """How a fleet divides the remaining frontier (see the module docstring).

    Attributes:
        enabled: Divide the work; when False (the default until a campaign shows that
            the division helps: one gravity-base run of three vehicles each way gave
            72.6 % with it and 75.8 % without at 600 s) every vehicle is offered
            viewpoints anywhere (only other vehicles' active goals are claimed).
        cell: Edge of the cubic cells a unit of work is made of (m).
        period: Shortest time between two divisions (s); the work is divided again
            after this when the map has changed.
    """

    enabled: bool = False
    cell: float = 2.0
    period: float = 5.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "cell")
        checks.positive(self, "period")


@dataclass(frozen=True)
class WorkShares:
    """The frontier voxels and the vehicle each belongs to.

    Attributes:
        points: (F, 3) frontier voxel centres, NED (m).
        owner: (F,) index of the vehicle whose share each voxel is in.
        vehicles: Number of vehicles the work was divided among.
    """

    points: FloatArray
    owner: NDArray[np.intp]
    vehicles: int
    _tree: cKDTree | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_tree", cKDTree(self.points) if len(self.points) else None)

    def owners(self, points: FloatArray) -> NDArray[np.intp]:
        """The vehicle owning the frontier voxel nearest each point (N, 3); -1 with no frontier."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        if self._tree is None or len(points) == 0:
            return np.full(len(points), -1, dtype=np.intp)
        _, nearest = self._tree.query(points)
        return self.owner[np.asarray(nearest, dtype=np.intp)]

    def outside(self, vehicle: int, poses: FloatArray, targets: FloatArray) -> NDArray[np.bool_]:
        """Which viewpoints (poses (N, 4), targets (N, 3), nan for none) lie in another vehicle's share."""
        poses = np.asarray(poses, dtype=float).reshape(-1, 4)
        targets = np.asarray(targets, dtype=float).reshape(-1, 3)
        looked_at = np.where(np.all(np.isfinite(targets), axis=1)[:, None], targets, poses[:, :3])
        owners = self.owners(looked_at)
        return (owners >= 0) & (owners != vehicle)

    def share_sizes(self) -> list[int]:
        """Frontier voxels in each vehicle's share."""
        return [int(n) for n in np.bincount(self.owner, minlength=self.vehicles)]


def divide_work(frontier: FloatArray, positions: FloatArray, cell: float) -> WorkShares:
    """Divide the frontier voxels (F, 3) among vehicles at ``positions`` (V, 3), NED (m).

    Returns:
        The shares; every voxel of one cell goes to the same vehicle.
    """
    frontier = np.asarray(frontier, dtype=float).reshape(-1, 3)
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    vehicles = len(positions)
    if vehicles == 0:
        raise ValueError("divide_work: expected at least one vehicle position")
    if len(frontier) == 0 or vehicles == 1:
        return WorkShares(frontier, np.zeros(len(frontier), dtype=np.intp), vehicles)
    cells, unit_of_voxel = np.unique(np.floor(frontier / cell).astype(np.int64), axis=0, return_inverse=True)
    unit_of_voxel = unit_of_voxel.reshape(-1)
    counts = np.bincount(unit_of_voxel, minlength=len(cells)).astype(float)
    centres = np.zeros((len(cells), 3))
    np.add.at(centres, unit_of_voxel, frontier)
    centres /= counts[:, None]
    capacity = math.ceil(len(cells) / vehicles)
    cost = np.linalg.norm(centres[:, None, :] - positions[None, :, :], axis=2)  # (units, vehicles)
    slots = np.repeat(np.arange(vehicles), capacity)  # every vehicle `capacity` times
    rows, cols = linear_sum_assignment(cost[:, slots])
    unit_owner = np.empty(len(cells), dtype=np.intp)
    unit_owner[rows] = slots[cols]
    return WorkShares(frontier, unit_owner[unit_of_voxel], vehicles)
