"""The simulated sensor sees what is in front of the camera, batched over viewpoints."""

import numpy as np

from merrow.frames import Pose
from merrow.mapping.dense_view import DenseView, VoxelState
from merrow.planner.sensor_model import SensorModelSettings, SimulatedSensor
from merrow.types import CameraIntrinsics


def _wall_view() -> DenseView:
    """A wall of occupied voxels at x in [5.0, 5.2) m, the upper half (z < 25) frontier."""
    view = DenseView([-10.0, -10.0, 20.0], [10.0, 10.0, 30.0], 0.2)
    view.state[:] = VoxelState.FREE
    ix = view.index_of([[5.1, 0.0, 25.0]])[0, 0]
    view.state[ix, :, :] = VoxelState.OCCUPIED
    view.state[ix + 1 :, :, :] = VoxelState.UNKNOWN
    iz = view.index_of([[0.0, 0.0, 25.0]])[0, 2]
    view.frontier[ix, :, :iz] = True
    return view


def test_facing_the_wall_sees_it_at_the_right_distance() -> None:
    sensor = SimulatedSensor(
        CameraIntrinsics.from_fov(160, 120, np.radians(80)), Pose([0.2, 0.0, 0.0]), SensorModelSettings(16, 12, 8.0)
    )
    poses = np.array(
        [
            [1.8, 0.0, 25.0, 0.0],  # 3 m in front of the wall, facing it
            [1.8, 0.0, 25.0, np.pi],  # same place, facing away
            [1.8, 0.0, 22.0, 0.0],  # facing it, higher up: looks at the frontier half
            [-6.0, 0.0, 25.0, 0.0],  # wall beyond the sensor's range
        ]
    )
    stats = sensor.evaluate(_wall_view(), poses)
    assert stats.occupied_seen[0] > 100 and stats.occupied_seen[1] == 0 and stats.occupied_seen[3] == 0
    assert abs(stats.closest_occupied[0] - 3.0) < 0.2 and np.isinf(stats.closest_occupied[1])
    assert stats.frontier_seen[2] > stats.frontier_seen[0] > 0 and stats.frontier_seen[1] == 0
    assert stats.voxel_steps > 0


def test_batch_equals_one_by_one() -> None:
    rng = np.random.default_rng(5)
    view = _wall_view()
    sensor = SimulatedSensor(
        CameraIntrinsics.from_fov(160, 120, np.radians(80)),
        Pose([0.2, 0.0, 0.1], [0.0, -0.3, 0.0]),
        SensorModelSettings(16, 12, 8.0),
    )
    poses = np.column_stack([rng.uniform(-4, 4, (20, 2)), rng.uniform(21, 29, 20), rng.uniform(-np.pi, np.pi, 20)])
    batch = sensor.evaluate(view, poses)
    for k, pose in enumerate(poses):
        single = sensor.evaluate(view, pose[None])
        assert single.frontier_seen[0] == batch.frontier_seen[k] and single.occupied_seen[0] == batch.occupied_seen[k]
        assert single.closest_occupied[0] == batch.closest_occupied[k]
