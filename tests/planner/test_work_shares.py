"""Dividing the remaining frontier among a fleet's vehicles."""

from __future__ import annotations

import numpy as np
import pytest

from merrow.config import ConfigError
from merrow.planner.work_shares import WorkShareSettings, divide_work


def _ring(count: int, radius: float, seed: int) -> np.ndarray:
    """Frontier voxels on a ring around a pile (NED, m), at depths 5-15 m."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0.0, 2.0 * np.pi, count)
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle), rng.uniform(5.0, 15.0, count)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_each_vehicle_takes_the_work_nearest_it_and_no_vehicle_more_than_its_part(seed: int) -> None:
    frontier = _ring(600, 6.0, seed)
    positions = np.array([[-12.0, 0.0, 10.0], [12.0, 0.0, 10.0], [0.0, 12.0, 10.0]])
    shares = divide_work(frontier, positions, cell=2.0)
    cells = np.unique(np.floor(frontier / 2.0), axis=0, return_inverse=True)[1].reshape(-1)
    for cell in np.unique(cells):  # a cell is one unit: never split
        assert len(np.unique(shares.owner[cells == cell])) == 1
    units = [len(np.unique(cells[shares.owner == v])) for v in range(3)]
    assert max(units) <= int(np.ceil(len(np.unique(cells)) / 3)) and min(units) > 0
    # The west vehicle owns the far west of the ring, the east one the far east.
    assert shares.owners(np.array([[-6.0, 0.0, 10.0]]))[0] == 0
    assert shares.owners(np.array([[6.0, 0.0, 10.0]]))[0] == 1
    # Balanced units, and nearer on average than the other vehicles' voxels.
    for v in range(3):
        own = frontier[shares.owner == v]
        others = frontier[shares.owner != v]
        distance = np.linalg.norm
        assert distance(own - positions[v], axis=1).mean() < distance(others - positions[v], axis=1).mean()


def test_a_viewpoint_belongs_where_it_looks_and_a_local_one_where_it_is() -> None:
    frontier = np.array([[-5.0, 0.0, 10.0], [5.0, 0.0, 10.0]])
    shares = divide_work(frontier, np.array([[-9.0, 0.0, 10.0], [9.0, 0.0, 10.0]]), cell=2.0)
    assert shares.share_sizes() == [1, 1]
    poses = np.array([[-8.0, 0.0, 10.0, 0.0], [-8.0, 0.0, 10.0, 0.0], [4.0, 0.0, 10.0, 0.0]])
    targets = np.array([[-5.0, 0.0, 10.0], [5.0, 0.0, 10.0], [np.nan] * 3])
    # Vehicle 0: its own target, the east target (not its own), a local viewpoint in the east.
    assert shares.outside(0, poses, targets).tolist() == [False, True, True]
    assert shares.outside(1, poses, targets).tolist() == [True, False, False]


def test_one_vehicle_or_no_frontier_leaves_nothing_outside() -> None:
    frontier = _ring(50, 6.0, 0)
    alone = divide_work(frontier, np.array([[0.0, -10.0, 10.0]]), cell=2.0)
    assert (alone.owner == 0).all()
    empty = divide_work(np.zeros((0, 3)), np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]]), cell=2.0)
    poses = np.zeros((3, 4))
    assert not empty.outside(1, poses, np.full((3, 3), np.nan)).any()
    with pytest.raises(ValueError, match="at least one vehicle"):
        divide_work(frontier, np.zeros((0, 3)), cell=2.0)


@pytest.mark.parametrize("field", ["cell", "period"])
def test_settings_are_checked(field: str) -> None:
    with pytest.raises((ConfigError, ValueError), match=field):
        WorkShareSettings(**{field: 0.0})
