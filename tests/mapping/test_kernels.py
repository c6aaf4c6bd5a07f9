"""Compiled kernels (ray walk, distinct counts, OctoMap key rays) against brute-force references."""

from __future__ import annotations

import numpy as np
import octomap
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from merrow.mapping.dense_view import DenseView, VoxelState
from merrow.mapping.kernels import octomap_ray_keys, touching_components


def _random_view(seed: int) -> DenseView:
    rng = np.random.default_rng(seed)
    view = DenseView((-1.0, -1.2, -0.8), (1.0, 1.2, 0.8), 0.2)  # 10 x 12 x 8 voxels
    view.state[...] = rng.choice(3, size=view.shape, p=[0.15, 0.75, 0.10]).astype(np.int8)
    view.frontier[...] = rng.random(view.shape) < 0.2
    return view


def _reference_walk(
    view: DenseView, origin: np.ndarray, direction: np.ndarray, max_range: float, stop_at_unknown: bool
) -> tuple[list[int], float, bool] | None:
    """Visited voxels (in order), distance and hit by testing the ray against every voxel box.

    Returns None for a ray that passes within 1e-7 m of a voxel edge or ends within
    1e-7 m of a face (there the visiting order or the last voxel is a matter of rounding).
    """
    idx = np.argwhere(np.ones(view.shape, dtype=bool))
    lo = view.origin + idx * view.resolution
    hi = lo + view.resolution
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (lo - origin) / direction
        b = (hi - origin) / direction
    inside = (origin >= lo) & (origin < hi)
    enter = np.where(direction == 0.0, np.where(inside, -np.inf, np.inf), np.minimum(a, b))
    leave = np.where(direction == 0.0, np.where(inside, np.inf, -np.inf), np.maximum(a, b))
    t_in = np.maximum(enter.max(axis=1), 0.0)
    t_out = leave.min(axis=1)
    grid_lo, grid_hi = view.bounds
    with np.errstate(divide="ignore", invalid="ignore"):
        ga, gb = (grid_lo - origin) / direction, (grid_hi - origin) / direction
    in_grid = (origin >= grid_lo) & (origin < grid_hi)
    t_exit = np.where(direction == 0.0, np.where(in_grid, np.inf, -np.inf), np.maximum(ga, gb)).min()
    t_end = min(max_range, t_exit)
    crossed = (t_out > t_in) & (t_in < t_end)
    if not crossed.any():
        return [], np.nan, False  # never in the grid (its distance is not defined)
    order = np.flatnonzero(crossed)[np.argsort(t_in[crossed], kind="stable")]
    entries = t_in[order]
    if np.any(np.diff(entries) < 1e-7) or np.any(np.abs(entries - t_end) < 1e-7) or abs(t_exit - max_range) < 1e-7:
        return None
    lin = view.linear(idx[order])
    states = view.state.reshape(-1)[lin]
    stops = (states == VoxelState.OCCUPIED) | ((states == VoxelState.UNKNOWN) if stop_at_unknown else False)
    if stops.any():
        k = int(np.argmax(stops))
        return lin[: k + 1].tolist(), float(entries[k]), True
    return lin.tolist(), t_end, False


def test_cast_walk_equals_a_per_voxel_box_test() -> None:
    rng = np.random.default_rng(3)
    checked = 0
    for seed in range(3):
        view = _random_view(seed)
        n = 150
        origins = rng.uniform([-1.5, -1.7, -1.2], [1.5, 1.7, 1.2], (n, 3))
        directions = rng.normal(size=(n, 3))
        directions[:20, 2] = 0.0  # rays in a horizontal plane (one axis never stepped)
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        ranges = rng.uniform(0.0, 3.0, n)
        for stop_at_unknown in (False, True):
            result = view.cast(origins, directions, ranges, stop_at_unknown=stop_at_unknown, record=True)
            for i in range(n):
                ref = _reference_walk(view, origins[i], directions[i], ranges[i], stop_at_unknown)
                if ref is None:
                    continue
                visited, distance, hit = ref
                mine = result.voxels[result.ray_ids == i]
                assert mine.tolist() == visited, (seed, i)
                assert result.steps[i] == len(visited)
                assert bool(result.hit[i]) == hit
                assert np.array_equal(result.states[result.ray_ids == i], view.state.reshape(-1)[visited])
                assert abs(result.distance[i] - distance) < 1e-9 or (np.isnan(distance) and result.distance[i] >= 0.0)
                if hit:
                    assert int(view.linear(result.hit_index[i : i + 1])[0]) == visited[-1]
                    assert result.hit_state[i] == view.state.reshape(-1)[visited[-1]]
                    assert result.hit_frontier[i] == view.frontier.reshape(-1)[visited[-1]]
                checked += 1
    assert checked > 850  # nearly every ray is a regular one


def test_seen_counts_equal_sets_per_group() -> None:
    view = _random_view(7)
    rng = np.random.default_rng(8)
    n, n_groups = 400, 9
    origins = rng.uniform(-0.9, 0.9, (n, 3))
    directions = rng.normal(size=(n, 3))
    groups = rng.integers(0, n_groups, n)
    flat_state, flat_frontier = view.state.reshape(-1), view.frontier.reshape(-1)
    for record in (False, True):
        result = view.cast(origins, directions, 2.5, record=record)
        counts = view.seen_counts(result, groups, n_groups)
        again = view.seen_counts(result, groups, n_groups)  # the scratch stamps are reused
        assert np.array_equal(again.frontier, counts.frontier) and np.array_equal(again.unknown, counts.unknown)
        hit_lin = view.linear(np.maximum(result.hit_index, 0))
        for g in range(n_groups):
            rays = np.flatnonzero(groups == g)
            occupied = {int(hit_lin[i]) for i in rays if result.hit[i] and result.hit_state[i] == VoxelState.OCCUPIED}
            assert counts.occupied[g] == len(occupied)
            if record:
                visited = {int(v) for i in rays for v in result.voxels[result.ray_ids == i]}
                assert counts.frontier[g] == sum(bool(flat_frontier[v]) for v in visited)
                assert counts.unknown[g] == sum(flat_state[v] == VoxelState.UNKNOWN for v in visited)
            else:
                assert counts.frontier[g] == len(
                    {int(hit_lin[i]) for i in rays if result.hit[i] and result.hit_frontier[i]}
                )
                assert counts.unknown[g] == 0
    assert counts.unknown.sum() > 0 and counts.frontier.sum() > 0


def _octomap_free_keys(origin: np.ndarray, end: np.ndarray, resolution: float) -> set[tuple[int, int, int]]:
    tree = octomap.OcTree(resolution)
    tree.insertPointCloud(end.reshape(1, 3).astype(float), origin.astype(float), maxrange=-1.0)
    offset = 1 << (tree.getTreeDepth() - 1)
    free = set()
    for leaf in tree.begin_leafs():
        assert leaf.getDepth() == tree.getTreeDepth()  # one ray: nothing pruned
        if not tree.isNodeOccupied(leaf):
            key = leaf.getKey()
            free.add((key[0] - offset, key[1] - offset, key[2] - offset))
    return free


def test_octomap_ray_keys_equal_octomaps_own_rays() -> None:
    rng = np.random.default_rng(11)
    key_min = np.array([-120, -120, -120])
    shape = (240, 240, 240)
    for trial in range(120):
        resolution = (0.2, 0.1, 0.25)[trial % 3]
        origin = rng.uniform(-2.0, 2.0, 3).astype(np.float32)
        if trial % 4 == 0:  # origins on voxel faces
            origin = (np.round(origin / resolution) * resolution).astype(np.float32)
        end = (origin + rng.normal(size=3) * rng.uniform(0.1, 3.0)).astype(np.float32)
        if trial % 5 == 0:  # a ray along a grid plane
            end[trial % 3] = origin[trial % 3]
        keys = octomap_ray_keys(origin, end.reshape(1, 3), resolution, key_min, shape)
        mine = {tuple(int(v) for v in k) for k in np.stack(np.unravel_index(keys, shape), axis=1) + key_min}
        expected = _octomap_free_keys(origin, end, resolution)
        assert mine == expected, trial


def test_touching_components_equal_a_graph_of_all_touching_pairs() -> None:
    rng = np.random.default_rng(5)
    shape = (9, 7, 6)
    for density in (0.05, 0.2, 0.45):
        idx = np.argwhere(rng.random(shape) < density).astype(np.int64)
        lin = idx @ np.array([shape[1] * shape[2], shape[2], 1])
        labels = touching_components(lin, np.ascontiguousarray(idx), np.asarray(shape, dtype=np.int64))
        # Reference: every pair of distinct voxels whose indices differ by at most 1 per axis.
        diff = np.abs(idx[:, None, :] - idx[None, :, :]).max(axis=2)
        a, b = np.nonzero(np.triu(diff <= 1, k=1))
        n = len(idx)
        _, expected = connected_components(coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n)), directed=False)
        assert np.array_equal(labels, expected), density
