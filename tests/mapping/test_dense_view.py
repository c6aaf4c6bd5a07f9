"""Dense view ray casting against a brute-force march, and per-viewpoint counts."""

from __future__ import annotations

import numpy as np
import pytest

from merrow.mapping.dense_view import DenseView, VoxelState


def _view_with_blocks(seed: int = 0) -> DenseView:
    rng = np.random.default_rng(seed)
    view = DenseView((-4.0, -4.0, -2.0), (4.0, 4.0, 2.0), 0.2)
    view.state[...] = VoxelState.FREE
    view.state[rng.random(view.shape) < 0.02] = VoxelState.OCCUPIED
    view.state[rng.random(view.shape) < 0.05] = VoxelState.UNKNOWN
    view.state[30:32, :, :] = VoxelState.OCCUPIED  # a wall at x in [2.0, 2.4)
    return view


def _march(view: DenseView, origin: np.ndarray, direction: np.ndarray, max_range: float) -> tuple[int, float]:
    """First occupied voxel (linear index, -1 for none) by fine uniform sampling."""
    t = np.arange(0.0, max_range, 0.0005)
    p = origin + t[:, None] * direction
    idx = view.index_of(p)
    inside = view.contains_index(idx)
    occ = np.zeros(len(p), dtype=bool)
    occ[inside] = view.state[tuple(idx[inside].T)] == VoxelState.OCCUPIED
    if not occ.any():
        return -1, max_range
    k = int(np.argmax(occ))
    return int(view.linear(idx[k : k + 1])[0]), float(t[k])


@pytest.mark.slow
def test_cast_finds_the_same_first_occupied_voxel_as_a_fine_march() -> None:
    view = _view_with_blocks()
    rng = np.random.default_rng(1)
    n = 300
    origins = rng.uniform([-3.9, -3.9, -1.9], [3.9, 3.9, 1.9], (n, 3))
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    result = view.cast(origins, dirs, 5.0)
    agree = 0
    for i in range(n):
        lin, dist = _march(view, origins[i], dirs[i], 5.0)
        ours = int(view.linear(result.hit_index[i : i + 1])[0]) if result.hit[i] else -1
        if ours == lin:
            agree += 1
            if lin >= 0:
                assert abs(result.distance[i] - dist) < 2e-3
    assert agree >= n - 2  # a march can step over a voxel corner the exact traversal clips
    assert result.hit.sum() > n // 3


def test_rays_from_outside_enter_the_grid_and_report_their_path() -> None:
    view = _view_with_blocks()
    origins = np.array([[-10.0, 0.1, 0.1], [-10.0, 0.1, 0.1], [0.0, 0.0, 10.0]])
    dirs = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    result = view.cast(origins, dirs, 30.0, record=True)
    assert not result.hit[1] and result.steps[1] == 0  # pointing away from the grid
    assert not result.hit[2] and result.steps[2] == 0
    if result.hit[0]:
        assert result.distance[0] >= 6.0 - 1e-9  # entered at x = -4 (10 m minus the 4 m half width)
    rays = result.ray_ids == 0
    # Visited voxels before the stop are not occupied, the stop voxel is.
    states = result.states[rays]
    assert np.all(states[:-1] != VoxelState.OCCUPIED) and states[-1] == VoxelState.OCCUPIED
    assert result.distance[0] <= 12.0 + 1e-9  # the wall at x = 2 stops it at the latest


@pytest.mark.slow
def test_stop_at_unknown_and_max_range() -> None:
    view = DenseView((0.0, 0.0, 0.0), (4.0, 1.0, 1.0), 0.5)
    view.state[...] = VoxelState.FREE
    view.state[4, :, :] = VoxelState.UNKNOWN  # x in [2.0, 2.5)
    view.state[6, :, :] = VoxelState.OCCUPIED  # x in [3.0, 3.5)
    o, d = np.array([[0.1, 0.5, 0.5]]), np.array([[1.0, 0.0, 0.0]])
    assert view.cast(o, d, 10.0).distance[0] == pytest.approx(2.9)
    unknown = view.cast(o, d, 10.0, stop_at_unknown=True)
    assert unknown.hit_state[0] == VoxelState.UNKNOWN and unknown.distance[0] == pytest.approx(1.9)
    short = view.cast(o, d, 1.0)
    assert not short.hit[0] and short.distance[0] == pytest.approx(1.0) and short.steps[0] == 3


def test_seen_counts_per_viewpoint() -> None:
    view = DenseView((0.0, -2.0, -2.0), (6.0, 2.0, 2.0), 0.2)
    view.state[...] = VoxelState.FREE
    view.state[25, :, :] = VoxelState.OCCUPIED  # a wall at x = 5.0 .. 5.2
    view.frontier[25, :10, :] = True
    view.state[5:8, :, :] = VoxelState.UNKNOWN
    rng = np.random.default_rng(0)
    d = rng.normal([1.0, 0.0, 0.0], 0.1, (400, 3))
    groups = np.repeat([0, 1], 200)
    d[groups == 1] *= -1.0  # the second viewpoint looks away from the wall
    origins = np.where(groups[:, None] == 0, [[2.0, 0.0, 0.0]], [[0.5, 0.0, 0.0]])
    result = view.cast(origins, d, 10.0, record=True)
    counts = view.seen_counts(result, groups, 2)
    assert counts.occupied[0] > 20 and counts.occupied[1] == 0
    assert 0 < counts.frontier[0] < counts.occupied[0] and counts.frontier[1] == 0
    assert counts.unknown[0] == 0 and counts.unknown[1] == 0  # group 0 starts past the unknown slab
    unrecorded = view.seen_counts(view.cast(origins, d, 10.0), groups, 2)
    assert np.array_equal(unrecorded.frontier, counts.frontier) and np.array_equal(unrecorded.occupied, counts.occupied)
    # Free frontier voxels (classic rule) count when the visited voxels are recorded.
    view.frontier[15, :, :] = True  # a free slab at x = 3.0 .. 3.2 in front of the wall
    classic = view.seen_counts(view.cast(origins, d, 10.0, record=True), groups, 2)
    assert classic.frontier[0] > counts.frontier[0] + 5 and classic.frontier[1] == 0
    view.frontier[15, :, :] = False
    back = view.cast(np.tile([[0.1, 0.0, 0.0]], (5, 1)), np.tile([[1.0, 0.0, 0.0]], (5, 1)), 10.0, record=True)
    assert view.seen_counts(back, np.zeros(5, dtype=int), 1).unknown[0] == 3
    with pytest.raises(ValueError, match="groups"):
        view.seen_counts(result, groups[:10], 2)


def test_cast_rejects_bad_rays() -> None:
    view = DenseView((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), 0.5)
    with pytest.raises(ValueError, match="non-zero"):
        view.cast([[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]], 1.0)
    with pytest.raises(ValueError, match="max_range"):
        view.cast([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]], -1.0)
