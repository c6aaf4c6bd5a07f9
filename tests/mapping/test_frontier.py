"""Frontiers: voxel rules, incremental upkeep, clusters and their normals."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from merrow.mapping.dense_view import VoxelState
from merrow.mapping.frontier import FrontierSettings, recompute_frontiers
from merrow.mapping.occupancy import MapSettings, OccupancyMap

FACE = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])


def _face_states(m: OccupancyMap, idx: np.ndarray) -> np.ndarray:
    nb = idx[:, None, :] + FACE[None]
    inside = np.all((nb >= 0) & (nb < np.asarray(m.view.shape)), axis=2)
    nb = np.clip(nb, 0, np.asarray(m.view.shape) - 1)
    return np.where(inside, m.view.state[nb[..., 0], nb[..., 1], nb[..., 2]], -1)


@pytest.mark.parametrize("rule", ["surface", "classic"])
def test_frontier_voxels_lie_on_the_known_unknown_border_only(cyl, small_settings: MapSettings, rule: str) -> None:
    m = OccupancyMap(replace(small_settings, frontier=FrontierSettings(rule=rule, min_cluster_size=1)))
    for angle in (np.pi, np.pi - 0.8):
        m.insert_depth_frame(cyl.render(cyl.ring_pose(angle)))
    idx = m.view.frontier_indices()
    assert len(idx) > 50 and len(idx) == m.frontier_count
    own = m.view.state[tuple(idx.T)]
    assert np.all(own == (VoxelState.OCCUPIED if rule == "surface" else VoxelState.FREE))
    assert np.all(np.any(_face_states(m, idx) == VoxelState.UNKNOWN, axis=1))
    # Known voxels with no unknown face neighbour are never frontier voxels.
    known = np.argwhere(m.view.state != VoxelState.UNKNOWN)
    interior = known[~np.any(_face_states(m, known) == VoxelState.UNKNOWN, axis=1)]
    assert len(interior) > 0 and not m.view.frontier[tuple(interior.T)].any()


def test_surface_frontier_excludes_the_unseen_inside_of_the_structure(
    cyl, small_settings: MapSettings, front_frame
) -> None:
    m = OccupancyMap(small_settings)
    m.insert_depth_frame(front_frame)
    occupied = m.view.indices_with_state_occupied()
    # Every seen surface voxel borders the unknown inside; only the patch's rim is frontier.
    assert m.frontier_count < 0.5 * len(occupied)
    centre_hit = cyl.center - [cyl.radius - 0.05, 0.0, 0.0]  # where the optical axis meets the surface
    assert m.state_at([centre_hit])[0] == VoxelState.OCCUPIED
    assert not m.view.frontier[tuple(m.view.index_of([centre_hit])[0])]


@pytest.mark.parametrize("rule", ["surface", "classic"])
def test_incremental_frontiers_match_a_full_recompute(cyl, small_settings: MapSettings, rule: str) -> None:
    m = OccupancyMap(replace(small_settings, frontier=FrontierSettings(rule=rule, min_cluster_size=1)))
    for angle in (np.pi, np.pi / 2, 0.3, -2.0):
        m.insert_depth_frame(cyl.render(cyl.ring_pose(angle, distance=5.5)))
        full = copy.deepcopy(m.view)
        recompute_frontiers(full, m.settings.frontier)
        assert np.array_equal(full.frontier, m.view.frontier)
        assert m.frontier_count == int(full.frontier.sum())


def test_cluster_unknown_directions_point_to_the_unknown_side(cyl, small_settings: MapSettings, front_frame) -> None:
    m = OccupancyMap(replace(small_settings, frontier=FrontierSettings(min_cluster_size=5)))
    m.insert_depth_frame(front_frame)
    clusters = m.frontier_clusters()
    assert clusters and all(c.size >= 5 for c in clusters)
    assert sum(c.size for c in clusters) <= m.frontier_count
    seen_centre = cyl.center - [cyl.radius, 0.0, 0.0]
    for c in clusters:
        assert abs(np.linalg.norm(c.unknown_direction) - 1.0) < 1e-9
        # From a cluster on the rim of the seen patch, the unknown lies away from the patch.
        assert np.dot(c.unknown_direction, c.center - seen_centre) > 0.0
        ahead = m.state_at(c.points + 2 * m.resolution * c.unknown_direction)
        back = m.state_at(c.points - 2 * m.resolution * c.unknown_direction)
        assert (ahead == VoxelState.UNKNOWN).mean() > (back == VoxelState.UNKNOWN).mean()


def test_cluster_normals_are_the_outward_surface_normal(cyl, small_settings: MapSettings, front_frame) -> None:
    m = OccupancyMap(replace(small_settings, frontier=FrontierSettings(min_cluster_size=5)))
    m.insert_depth_frame(front_frame)
    clusters = m.frontier_clusters()
    assert clusters
    for c in clusters:
        anchor = c.points[np.argmin(np.linalg.norm(c.points - c.center, axis=1))]
        radial = (anchor - cyl.center) * [1.0, 1.0, 0.0]
        assert np.dot(c.normal, radial / np.linalg.norm(radial)) > 0.95
        # Against it lies the structure's unseen inside.
        assert m.state_at([anchor - 3 * m.resolution * c.normal])[0] == VoxelState.UNKNOWN


def test_classic_cluster_normals_point_into_unknown_space(cyl, small_settings: MapSettings, front_frame) -> None:
    m = OccupancyMap(replace(small_settings, frontier=FrontierSettings(rule="classic", min_cluster_size=5)))
    m.insert_depth_frame(front_frame)
    clusters = m.frontier_clusters()
    assert clusters
    for c in clusters:
        ahead = m.state_at(c.points + m.resolution * c.normal)
        back = m.state_at(c.points - m.resolution * c.normal)
        assert (ahead == VoxelState.UNKNOWN).mean() > 0.5 > (back == VoxelState.UNKNOWN).mean()


def test_frontier_settings_reject_bad_values() -> None:
    with pytest.raises(ValueError, match="rule"):
        FrontierSettings(rule="edge", min_cluster_size=1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="min_cluster_size"):
        FrontierSettings(min_cluster_size=0)
    with pytest.raises(ValueError, match="normal_radius"):
        FrontierSettings(normal_radius=0.0)


@pytest.mark.parametrize("rule", ["surface", "classic"])
def test_incremental_frontiers_at_the_bounds_match_a_full_recompute(rule: str) -> None:
    m = OccupancyMap(
        MapSettings(
            bounds_min=(0.0, 0.0, 0.0),
            bounds_max=(3.0, 3.0, 2.0),
            frontier=FrontierSettings(rule=rule, min_cluster_size=1),
        )
    )
    rng = np.random.default_rng(5)
    for origin in ([1.5, 1.5, 1.0], [0.1, 0.1, 0.1], [2.9, 2.9, 1.9]):
        # End points on and near every face of the bounds.
        m.insert_point_cloud(
            rng.uniform([0.0, 0.0, 0.0], [3.0, 3.0, 2.0], (300, 3)) * rng.choice([1.0, 0.999], (300, 3)), origin
        )
        full = copy.deepcopy(m.view)
        recompute_frontiers(full, m.settings.frontier)
        assert np.array_equal(full.frontier, m.view.frontier)
    assert m.frontier_count == int(m.view.frontier.sum()) > 0
