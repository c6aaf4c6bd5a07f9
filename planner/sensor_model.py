"""Simulated sensor: what each candidate viewpoint would see in the current map.

The camera's frustum is sampled by a coarse grid of rays (``columns`` x ``rows``
spread over the real camera's field of view), placed at the camera mount of a vehicle
standing level at the viewpoint with its heading. All rays of all candidates go
through :meth:`merrow.mapping.dense_view.DenseView.cast` in one batch; a ray stops on
the first occupied voxel. Per viewpoint this counts the distinct frontier voxels and
occupied voxels the rays stop on, and the distance to the closest occupied voxel
in view.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from merrow import checks
from merrow.frames import OPTICAL_TO_MOUNT, FloatArray, Pose
from merrow.mapping.dense_view import DenseView, VoxelState
from merrow.types import CameraIntrinsics


@dataclass(frozen=True)
class SensorModelSettings:
    """How the simulated sensor samples the camera.

    Attributes:
        columns: Rays across the image width.
        rows: Rays across the image height.
        max_range: Range of the simulated sensor (m). Missions fill it with the one
            sensing distance (the depth camera's range), so the sensor is
            simulated as far as the camera sees; 10 m is the default camera's range.
    """

    columns: int = 10
    rows: int = 7
    max_range: float = 10.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.in_range(self, "columns", 1)
        checks.in_range(self, "rows", 1)
        checks.positive(self, "max_range")


@dataclass(frozen=True)
class ViewStats:
    """What the simulated sensor sees from each of N viewpoints.

    Attributes:
        frontier_seen: (N,) distinct frontier voxels the rays stop on.
        occupied_seen: (N,) distinct occupied voxels the rays stop on.
        closest_occupied: (N,) distance from the camera to the closest occupied voxel
            hit (m); inf when none is in view.
        voxel_steps: Voxel steps the batch took (for throughput figures).
    """

    frontier_seen: NDArray[np.int64]
    occupied_seen: NDArray[np.int64]
    closest_occupied: FloatArray
    voxel_steps: int


class SimulatedSensor:
    """Evaluates candidate viewpoints against the map's dense view.

    Args:
        intrinsics: The real camera's pinhole model (sets the field of view).
        mount: Camera pose in the body frame (its x axis is the viewing direction).
        settings: Ray sampling.
    """

    def __init__(
        self, intrinsics: CameraIntrinsics, mount: Pose, settings: SensorModelSettings = SensorModelSettings()
    ) -> None:
        self.settings = settings
        self.mount = mount
        u = np.linspace(0.0, intrinsics.width - 1.0, settings.columns)
        v = np.linspace(0.0, intrinsics.height - 1.0, settings.rows)
        uu, vv = np.meshgrid(u, v)
        optical = np.column_stack(
            [
                (uu.ravel() - intrinsics.cx) / intrinsics.fx,
                (vv.ravel() - intrinsics.cy) / intrinsics.fy,
                np.ones(uu.size),
            ]
        )
        optical /= np.linalg.norm(optical, axis=1, keepdims=True)
        # Ray directions in the body frame: optical -> mount -> body.
        self.body_directions: FloatArray = optical @ OPTICAL_TO_MOUNT.T @ mount.rotation.T
        """(R, 3) unit ray directions in the body frame."""

    @property
    def rays_per_view(self) -> int:
        """Rays cast per viewpoint."""
        return len(self.body_directions)

    def rays(self, poses: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """World ray origins and directions (N*R, 3) for viewpoints ``[x, y, z, yaw]``."""
        poses = np.asarray(poses, dtype=float).reshape(-1, 4)
        cos, sin = np.cos(poses[:, 3]), np.sin(poses[:, 3])
        yaw_rot = np.zeros((len(poses), 3, 3))
        yaw_rot[:, 0, 0], yaw_rot[:, 0, 1], yaw_rot[:, 1, 0], yaw_rot[:, 1, 1], yaw_rot[:, 2, 2] = (
            cos,
            -sin,
            sin,
            cos,
            1.0,
        )
        camera = poses[:, :3] + yaw_rot @ self.mount.position
        directions = np.einsum("nij,rj->nri", yaw_rot, self.body_directions).reshape(-1, 3)
        origins = np.repeat(camera, self.rays_per_view, axis=0)
        return origins, directions

    def evaluate(
        self, view: DenseView, poses: ArrayLike, ignore_frontier: NDArray[np.bool_] | None = None
    ) -> ViewStats:
        """Cast every viewpoint's rays through the map at once and count what they see.

        Args:
            view: The map's dense view.
            poses: (N, 4) viewpoints ``[x, y, z, yaw]``.
            ignore_frontier: Optional grid-shaped mask of frontier voxels not to count
                (e.g. ones already examined from earlier viewpoints without becoming known).
        """
        poses = np.asarray(poses, dtype=float).reshape(-1, 4)
        n = len(poses)
        if n == 0:
            empty = np.zeros(0, dtype=np.int64)
            return ViewStats(empty, empty, np.zeros(0), 0)
        origins, directions = self.rays(poses)
        result = view.cast(origins, directions, self.settings.max_range)
        if ignore_frontier is not None:
            ignored = result.hit & ignore_frontier.reshape(-1)[view.linear(np.maximum(result.hit_index, 0))]
            result = replace(result, hit_frontier=result.hit_frontier & ~ignored)
        groups = np.repeat(np.arange(n), self.rays_per_view)
        counts = view.seen_counts(result, groups, n)
        closest = np.full(n, np.inf)
        occupied_hit = result.hit & (result.hit_state == VoxelState.OCCUPIED)
        np.minimum.at(closest, groups[occupied_hit], result.distance[occupied_hit])
        return ViewStats(counts.frontier, counts.occupied, closest, result.total_steps)

    def frontier_hits(self, view: DenseView, pose: ArrayLike) -> NDArray[np.int64]:
        """Linear indices (C order) of the distinct frontier voxels one viewpoint's rays stop on."""
        origins, directions = self.rays(pose)
        result = view.cast(origins, directions, self.settings.max_range)
        hits = result.hit & result.hit_frontier
        return np.unique(view.linear(result.hit_index[hits]))

    def visible_rays(self, view: DenseView, pose: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Start and end points (R, 3) of one viewpoint's rays, for display."""
        origins, directions = self.rays(pose)
        result = view.cast(origins, directions, self.settings.max_range)
        return origins, origins + directions * result.distance[:, None]
