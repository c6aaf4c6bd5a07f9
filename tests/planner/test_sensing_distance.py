"""One sensing distance: the camera's range sets the global dilation, the simulated sensor and the range score."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from merrow.config import LAUNCH_CONFIGS_DIR, load_mission
from merrow.frames import Pose
from merrow.mapping.occupancy import MapSettings, OccupancyMap
from merrow.planner.viewpoints import CameraGeometry, global_viewpoints
from merrow.wiring import mission_autonomy


@pytest.fixture(scope="module")
def mission():
    return load_mission(LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_inspection.yaml")


def _fields(autonomy) -> tuple[float, float, float]:
    return autonomy.global_distance, autonomy.sensor.max_range, autonomy.utility.sensing_range


def test_the_camera_range_fills_every_sensing_distance(mission) -> None:
    camera = mission.scenario.sensors.depth_camera
    assert mission.sensing_distance == camera.max_range
    assert _fields(mission_autonomy(mission)) == (camera.max_range,) * 3
    # A mission file may give the distance itself, but no other value (it would not be flown).
    same = replace(mission.autonomy, global_distance=camera.max_range)
    assert _fields(mission_autonomy(replace(mission, autonomy=same))) == (camera.max_range,) * 3
    sensor = replace(mission.autonomy.sensor, max_range=5.0)
    for key, custom in (
        ("autonomy.global_distance", replace(mission.autonomy, global_distance=4.0)),
        ("autonomy.sensor.max_range", replace(mission.autonomy, sensor=sensor)),
    ):
        with pytest.raises(ValueError, match=rf"{key}: expected {camera.max_range:g} m or no value"):
            replace(mission, autonomy=custom)


def test_turbid_water_and_the_map_range_shorten_the_sensing_distance(mission) -> None:
    scenario = mission.scenario
    turbid = replace(scenario, water=replace(scenario.water, visibility=6.5))
    assert _fields(mission_autonomy(replace(mission, scenario=turbid))) == (6.5,) * 3
    short_map = replace(mission.mapping, max_range=7.0)
    assert _fields(mission_autonomy(replace(mission, mapping=short_map))) == (7.0,) * 3


def test_an_optimal_range_beyond_the_sensing_distance_is_refused(mission) -> None:
    scenario = mission.scenario
    murky = replace(scenario, water=replace(scenario.water, visibility=2.5))
    with pytest.raises(ValueError, match="optimal_range: expected a range below sensing_range"):
        mission_autonomy(replace(mission, scenario=murky))


def _wall_map() -> OccupancyMap:
    """A map of a seen wall: the plane x = 6 m, y in [-4, 4], depth in [2, 10] m, seen from x = 0."""
    m = OccupancyMap(MapSettings(bounds_min=(-16.0, -16.0, -6.0), bounds_max=(16.0, 16.0, 18.0)))
    y, z = np.meshgrid(np.arange(-4.0, 4.0, 0.05), np.arange(2.0, 10.0, 0.05))
    wall = np.column_stack([np.full(y.size, 6.0), y.ravel(), z.ravel()])
    for origin in ([0.0, -2.0, 6.0], [0.0, 2.0, 6.0]):
        m.insert_point_cloud(wall, origin)
    return m


@pytest.mark.parametrize("pitch_deg", [0.0, -25.0])
def test_global_viewpoints_lie_at_the_sensing_distance_from_the_map_and_face_it(mission, pitch_deg: float) -> None:
    distance = mission_autonomy(mission).global_distance
    m = _wall_map()
    occupied = m.view.index_to_center(m.view.indices_with_state_occupied())
    assert np.all(np.abs(occupied[:, 0] - 6.0) < 0.15)  # the wall's voxels, nothing else
    camera = CameraGeometry.from_mount(Pose([0.2, 0.0, 0.05], np.radians([0.0, pitch_deg, 0.0])))
    views = global_viewpoints(np.random.default_rng(3), occupied, distance, 80, m.resolution, camera)
    assert len(views) >= 80  # one side at least of every sampled voxel (both, where nothing else is near)
    yaw = views.poses[:, 3]
    c, s = np.cos(yaw), np.sin(yaw)
    rotate = np.zeros((len(yaw), 3, 3))  # yaw rotations
    rotate[:, 0, 0], rotate[:, 0, 1], rotate[:, 1, 0], rotate[:, 1, 1], rotate[:, 2, 2] = c, -s, s, c, 1.0
    lens = views.poses[:, :3] + rotate @ camera.offset
    axis = rotate @ camera.axis
    # The target (an occupied voxel) sits on the optical axis, the stated distance away.
    np.testing.assert_allclose(views.targets - lens, distance * axis, atol=1e-9)
    assert np.all(np.abs(views.targets[:, 0] - 6.0) < 0.15)
    # The camera is on the boundary of the map dilated by that distance: the nearest
    # occupied voxel is the target, or (a tilted camera looks down at a slant) within the
    # generator's 15 % tolerance of it.
    nearest, _ = cKDTree(occupied).query(lens)
    assert np.all((nearest <= distance + 1e-9) & (nearest >= 0.85 * distance))
    if pitch_deg == 0.0:
        np.testing.assert_allclose(nearest, distance, atol=0.05)
    # Facing the wall: looking along -x from in front of it, along +x from behind it.
    np.testing.assert_allclose(np.abs(c), 1.0, atol=1e-9)
    assert np.all(np.sign(c) == np.sign(6.0 - lens[:, 0]))
