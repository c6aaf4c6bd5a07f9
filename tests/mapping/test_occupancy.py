"""Occupancy map: cylinder insertion, mirror of the octree, bad input, save and load."""

from __future__ import annotations

import numpy as np
import pytest

from merrow.frames import Pose
from merrow.mapping.dense_view import VoxelState
from merrow.mapping.occupancy import MapFileError, MapSettings, OccupancyMap
from merrow.types import DepthFrame


def _all_centers(m: OccupancyMap) -> np.ndarray:
    return m.view.index_to_center(np.argwhere(np.ones(m.view.shape, dtype=bool)))


def test_cylinder_surface_is_occupied_and_the_space_in_front_free(
    cyl, small_settings: MapSettings, front_frame: DepthFrame
) -> None:
    m = OccupancyMap(small_settings)
    result = m.insert_depth_frame(front_frame)
    assert result.skipped is None and result.n_inserted > 10_000
    assert result.n_endpoints < result.n_inserted / 5  # many pixels per voxel at range
    hits = front_frame.points_world()
    # Every seen surface point lies in (or, on a voxel face, right next to) an occupied voxel.
    idx = m.view.index_of(hits)
    near = np.zeros(len(hits), dtype=bool)
    for off in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).T.reshape(-1, 3):
        near |= m.view.state[tuple((idx + off).T)] == VoxelState.OCCUPIED
    assert near.mean() == 1.0
    assert (m.state_at(hits) == VoxelState.OCCUPIED).mean() > 0.9
    # The water between the camera and the surface is free (stop 0.4 m short of it);
    # grazing rays are left out, they run within a voxel of the surface for long.
    origin = front_frame.camera_pose.position
    normal = (hits - cyl.center) * [1.0, 1.0, 0.0] / cyl.radius
    facing = np.einsum("ij,ij->i", normal, origin - hits) / np.linalg.norm(origin - hits, axis=1) > 0.5
    assert facing.mean() > 0.5
    dirs = hits[facing] - origin
    dist = np.linalg.norm(dirs, axis=1)
    s = np.linspace(0.0, 1.0, 9)[:, None]
    between = origin + dirs[None, :, :] * (s[..., None] * (dist - 0.4)[None, :, None] / dist[None, :, None])
    assert (m.state_at(between.reshape(-1, 3)) == VoxelState.FREE).mean() > 0.999
    # The inside of the cylinder, behind the seen surface, stays unknown.
    inside = cyl.center + np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 2.0], [1.2, -0.5, -3.0]])
    assert np.all(m.state_at(inside) == VoxelState.UNKNOWN)
    # Nothing beyond the cylinder on the far side was seen.
    assert m.state_at([[cyl.radius + 1.0, 0.0, 5.0]])[0] == VoxelState.UNKNOWN


def test_dense_view_agrees_with_the_octree_on_every_voxel(cyl, small_settings: MapSettings) -> None:
    m = OccupancyMap(small_settings)
    for angle in (np.pi, np.pi / 2 + 0.3, -0.4):
        m.insert_depth_frame(cyl.render(cyl.ring_pose(angle, distance=4.5 + 0.3 * angle, depth=4.3)))
    m.insert_point_cloud(np.array([[1.0, 1.0, 1.0], [2.0, -3.0, 7.0]]), [-5.0, 0.1, 5.2])
    labels = m.octree_labels(_all_centers(m))
    assert np.array_equal(labels, m.view.state.reshape(-1))
    counts = m.view.counts()
    assert counts[VoxelState.OCCUPIED] > 500 and counts[VoxelState.FREE] > 3000


def test_repeated_misses_clear_a_voxel_like_octomap(small_settings: MapSettings) -> None:
    m = OccupancyMap(small_settings)
    target = np.array([[2.1, 0.1, 5.1]])
    m.insert_point_cloud(target, [-3.0, 0.1, 5.1])
    assert m.state_at(target)[0] == VoxelState.OCCUPIED
    for _ in range(3):  # rays now pass through it to a farther wall
        m.insert_point_cloud(np.array([[4.1, 0.1, 5.1]]), [-3.0, 0.1, 5.1])
    assert m.state_at(target)[0] == VoxelState.FREE
    assert m.octree_labels(target)[0] == VoxelState.FREE


def test_a_return_beyond_the_box_clears_its_ray_inside_it(small_settings: MapSettings) -> None:
    # The seabed 2 m under the map's floor: the water down to the floor was seen clear,
    # a phantom hit there is cleared, and nothing outside the box becomes a hit.
    m = OccupancyMap(small_settings)
    floor = small_settings.bounds_max[2]
    origin = np.array([0.1, 0.1, floor - 4.0])
    phantom = np.array([[0.1, 0.1, floor - 0.3]])
    m.insert_point_cloud(phantom, origin)
    assert m.state_at(phantom)[0] == VoxelState.OCCUPIED
    seabed = np.array([[0.1, 0.1, floor + 2.0]])
    for _ in range(3):
        result = m.insert_point_cloud(seabed, origin)
        assert result.n_out_of_bounds == 1 and result.n_inserted == 0
    column = np.array([[0.1, 0.1, z] for z in np.arange(floor - 3.5, floor - 0.05, 0.2)])
    assert np.all(m.state_at(column) == VoxelState.FREE)
    assert m.octree_labels(phantom)[0] == VoxelState.FREE


def test_bad_points_are_dropped_and_counted(small_settings: MapSettings) -> None:
    m = OccupancyMap(small_settings)
    origin = np.array([-5.0, 0.0, 5.0])
    good = np.array([[-1.0, 0.0, 5.0], [-1.0, 0.5, 5.0]])
    bad = np.array([[np.nan, 0.0, 5.0], [np.inf, 1.0, 2.0], [50.0, 0.0, 5.0], [6.0, 0.0, 5.0]])
    result = m.insert_point_cloud(np.vstack([good, bad]), origin)
    assert result.n_invalid == 2
    assert result.n_out_of_range == 2  # 55 m and 11 m away, max range 10 m
    assert result.n_inserted == 2
    assert m.warnings["invalid_points"] == 2 and m.warnings["out_of_range"] == 2
    assert np.all(m.state_at(good) == VoxelState.OCCUPIED)
    assert m.state_at([[6.0, 0.0, 5.0]])[0] == VoxelState.UNKNOWN


def test_nan_pose_and_empty_cloud_leave_the_map_unchanged(small_settings: MapSettings, front_frame: DepthFrame) -> None:
    m = OccupancyMap(small_settings)
    m.insert_depth_frame(front_frame)
    state, size = m.view.state.copy(), m.octree.size()
    bad_pose = DepthFrame(
        1.0, Pose([np.nan, 0.0, 5.0], [0.0, 0.0, 0.0]), front_frame.intrinsics, front_frame.depth, 10.0
    )
    assert m.insert_depth_frame(bad_pose).skipped == "invalid_origin"
    assert m.insert_point_cloud(np.zeros((0, 3)), [-5.0, 0.0, 5.0]).skipped == "empty_cloud"
    all_nan = np.full((5, 3), np.nan)
    assert m.insert_point_cloud(all_nan, [-5.0, 0.0, 5.0]).skipped == "empty_cloud"
    assert m.insert_point_cloud(np.ones((3, 3)), [100.0, 0.0, 5.0]).skipped == "invalid_origin"
    assert np.array_equal(m.view.state, state) and m.octree.size() == size
    assert m.warnings["invalid_origin"] == 2 and m.warnings["empty_cloud"] == 2
    with pytest.raises(ValueError, match="shape"):
        m.insert_point_cloud(np.ones((3, 2)), [0.0, 0.0, 5.0])


@pytest.mark.parametrize("suffix", [".bt", ".ot"])
def test_saved_and_reloaded_map_gives_identical_queries(
    tmp_path, cyl, small_settings: MapSettings, suffix: str
) -> None:
    m = OccupancyMap(small_settings)
    for angle in (np.pi, 2.0):
        m.insert_depth_frame(cyl.render(cyl.ring_pose(angle)))
    probe = np.array([-1.9, 0.1, 5.1])
    before = m.octree.search(probe).getLogOdds()
    path = tmp_path / f"map{suffix}"
    m.save(path)
    assert m.octree.search(probe).getLogOdds() == before  # saving leaves the map as it was
    loaded = OccupancyMap.from_file(path, small_settings)
    assert np.array_equal(loaded.view.state, m.view.state)
    assert np.array_equal(loaded.view.frontier, m.view.frontier)
    assert loaded.frontier_count == m.frontier_count
    rng = np.random.default_rng(3)
    pts = rng.uniform([-8, -8, -1], [8, 8, 11], (5000, 3))
    assert np.array_equal(loaded.octree_labels(pts), m.octree_labels(pts))
    assert np.array_equal(loaded.state_at(pts), m.state_at(pts))
    # The reloaded map keeps mapping: the same new frame changes both alike.
    frame = cyl.render(cyl.ring_pose(-1.0))
    m.insert_depth_frame(frame)
    loaded.insert_depth_frame(frame)
    assert np.array_equal(loaded.view.state, m.view.state)
    assert np.array_equal(loaded.octree_labels(pts), loaded.state_at(pts))


def test_corrupt_or_foreign_map_files_raise_and_change_nothing(
    tmp_path, small_settings: MapSettings, front_frame: DepthFrame
) -> None:
    m = OccupancyMap(small_settings)
    m.insert_depth_frame(front_frame)
    state = m.view.state.copy()
    good = tmp_path / "good.bt"
    m.save(good)
    blob = good.read_bytes()
    truncated = tmp_path / "truncated.bt"
    truncated.write_bytes(blob[: len(blob) // 2])
    full = tmp_path / "good.ot"
    m.save(full)
    cut_tail = tmp_path / "cut.ot"
    cut_tail.write_bytes(full.read_bytes()[:-10])  # still parses, values of the last nodes lost
    garbage = tmp_path / "garbage.bt"
    garbage.write_bytes(b"not an octomap\n" + bytes(100))
    other = OccupancyMap(MapSettings(resolution=0.1, bounds_min=(-8.0, -8.0, -1.0), bounds_max=(8.0, 8.0, 11.0)))
    other.insert_point_cloud(np.array([[1.0, 1.0, 1.0]]), [0.0, 0.0, 0.0])
    other_res = tmp_path / "other.bt"
    other.save(other_res)
    for path, message in (
        (truncated, "corrupt|cannot parse"),
        (cut_tail, "corrupt"),
        (garbage, "not an OctoMap"),
        (other_res, "resolution"),
        (tmp_path / "missing.bt", "cannot read"),
    ):
        with pytest.raises(MapFileError, match=message):
            m.load(path)
        assert np.array_equal(m.view.state, state)
    assert good.read_bytes() == blob
    with pytest.raises(ValueError, match=r"\.bt or \.ot"):
        m.save(tmp_path / "map.txt")


def test_mark_free_box_clears_unknown_voxels(small_settings: MapSettings) -> None:
    m = OccupancyMap(small_settings)
    changed = m.mark_free_box([0.0, 0.0, 5.0], [0.5, 0.4, 0.3])
    assert changed == 6 * 5 * 4  # x: 6 voxels, y: 5, z: 4
    probe = np.array([[0.1, 0.1, 5.1], [-0.45, 0.35, 4.75]])
    assert np.all(m.state_at(probe) == VoxelState.FREE)
    assert np.all(m.octree_labels(probe) == VoxelState.FREE)
    assert m.state_at([[0.0, 0.0, 6.0]])[0] == VoxelState.UNKNOWN


def test_settings_reject_bad_values() -> None:
    with pytest.raises(ValueError, match="resolution"):
        MapSettings(resolution=0.0)
    with pytest.raises(ValueError, match="prob_hit"):
        MapSettings(prob_hit=0.4)
    with pytest.raises(ValueError, match="bounds"):
        MapSettings(bounds_min=(0.0, 0.0, 0.0), bounds_max=(1.0, -1.0, 1.0))


def test_insertion_matches_octomaps_own_ray_casting(cyl, small_settings: MapSettings) -> None:
    import octomap

    m = OccupancyMap(small_settings)
    plain = octomap.OcTree(small_settings.resolution)
    for angle, depth in ((np.pi, 5.0), (2.2, 4.1), (-0.7, 6.3)):
        frame = cyl.render(cyl.ring_pose(angle, distance=5.3, depth=depth))
        m.insert_depth_frame(frame)
        # OctoMap on the same voxel-centre end points, with its own ray traversal.
        idx = np.unique(m.view.index_of(frame.points_world()), axis=0)
        centers = m.view.index_to_center(idx).astype(np.float32).astype(float)
        plain.insertPointCloud(centers, frame.camera_pose.position.astype(np.float32).astype(float), maxrange=-1.0)
    everywhere = _all_centers(m)
    assert np.array_equal(m.octree_labels(everywhere), np.asarray(plain.getLabels(everywhere)) + 1)


def test_mark_free_box_can_leave_known_voxels_alone() -> None:
    settings = MapSettings(resolution=0.2, bounds_min=(-5.0, -5.0, 0.0), bounds_max=(5.0, 5.0, 10.0))
    occupancy = OccupancyMap(settings)
    occupancy.insert_point_cloud(np.array([[1.0, 0.0, 5.0]]), [-3.0, 0.0, 5.0])
    before = occupancy.state_at([[1.0, 0.0, 5.0], [0.0, 0.0, 5.0]])
    assert list(before) == [VoxelState.OCCUPIED, VoxelState.FREE]
    changed = occupancy.mark_free_box([1.0, 0.0, 5.0], [0.5, 0.5, 0.5], only_unknown=True)
    assert changed > 0
    after = occupancy.state_at([[1.0, 0.0, 5.0], [1.0, 0.4, 5.0]])
    assert list(after) == [VoxelState.OCCUPIED, VoxelState.FREE]  # the wall stays, the unknown water is freed


def test_no_return_pixels_clear_up_to_the_clearing_range_and_nan_never(cyl, small_settings: MapSettings) -> None:
    # Looking away from the cylinder into open water: the whole image has no return.
    pose = Pose([-3.0, 0.0, 5.0], [0.0, 0.0, np.pi])
    frame = cyl.render(pose, max_range=6.0)
    assert np.isposinf(frame.depth).all()
    ignored = OccupancyMap(small_settings)
    assert ignored.insert_depth_frame(frame).skipped == "empty_cloud"  # no clearing asked for
    m = OccupancyMap(small_settings)
    result = m.insert_depth_frame(frame, clearing_range=3.0)
    assert result.skipped is None and result.n_inserted == 0 and len(result.changed) > 0
    ahead = pose.position + np.array([-1.0, 0.0, 0.0]) * np.array([[0.5], [1.5], [2.6]])
    assert np.all(m.state_at(ahead) == VoxelState.FREE)
    assert m.state_at(pose.position + [-3.5, 0.0, 0.0])[0] == VoxelState.UNKNOWN  # beyond the clearing range
    assert m.view.counts()[VoxelState.OCCUPIED] == 0
    # The frame's range bounds the clearing too (e.g. a visibility of 2 m).
    murky = DepthFrame(frame.t, frame.camera_pose, frame.intrinsics, frame.depth, 2.0)
    short = OccupancyMap(small_settings)
    short.insert_depth_frame(murky, clearing_range=3.0)
    assert short.state_at(pose.position + [-1.5, 0.0, 0.0])[0] == VoxelState.FREE
    assert short.state_at(pose.position + [-2.6, 0.0, 0.0])[0] == VoxelState.UNKNOWN
    # Invalid pixels (nan: no measurement) clear nothing.
    invalid = DepthFrame(frame.t, frame.camera_pose, frame.intrinsics, np.full_like(frame.depth, np.nan), 6.0)
    untouched = OccupancyMap(small_settings)
    assert untouched.insert_depth_frame(invalid, clearing_range=3.0).skipped == "empty_cloud"
    assert untouched.view.counts()[VoxelState.FREE] == 0


def test_a_voxel_hit_in_a_frame_is_not_cleared_by_the_same_frame(small_settings: MapSettings) -> None:
    origin = np.array([-3.0, 0.1, 5.1])
    target = np.array([[2.1, 0.1, 5.1]])
    m = OccupancyMap(small_settings)
    # One ray hits the voxel; another passes through it with no return (as beside a thin pile).
    m.insert_point_cloud(target, origin, clear_points=np.array([[4.1, 0.1, 5.1]]))
    assert m.state_at(target)[0] == VoxelState.OCCUPIED
    assert m.state_at([[0.1, 0.1, 5.1], [3.1, 0.1, 5.1]]).tolist() == [VoxelState.FREE, VoxelState.FREE]
    # In a later frame a no-return ray through it counts as a miss, like OctoMap's rays.
    m.insert_point_cloud(np.zeros((0, 3)), origin, clear_points=np.array([[4.1, 0.1, 5.1]]))
    assert m.octree_labels(target)[0] == m.state_at(target)[0]
    assert np.array_equal(m.octree_labels(_all_centers(m)), m.view.state.reshape(-1))
