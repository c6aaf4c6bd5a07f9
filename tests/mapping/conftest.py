"""Shared fixtures: depth frames of a known cylinder rendered with trimesh ray casting."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from merrow.frames import OPTICAL_TO_MOUNT, Pose
from merrow.mapping.frontier import FrontierSettings
from merrow.mapping.occupancy import MapSettings
from merrow.types import CameraIntrinsics, DepthFrame

# A vertical cylinder (axis along z, NED), radius 2 m, from depth 1 m to 9 m.
CYL_CENTER = np.array([0.0, 0.0, 5.0])
CYL_RADIUS = 2.0
CYL_HEIGHT = 8.0
INTRINSICS = CameraIntrinsics.from_fov(160, 120, np.radians(80.0))


def cylinder_mesh() -> trimesh.Trimesh:
    mesh = trimesh.creation.cylinder(radius=CYL_RADIUS, height=CYL_HEIGHT, sections=96)
    mesh.apply_translation(CYL_CENTER)
    return mesh


def render(
    mesh: trimesh.Trimesh, pose: Pose, max_range: float = 10.0, intrinsics: CameraIntrinsics = INTRINSICS
) -> DepthFrame:
    """Noise-free depth image of ``mesh`` from a camera mount at ``pose`` (x = view axis)."""
    optical = intrinsics.ray_directions()
    world = optical @ OPTICAL_TO_MOUNT.T @ pose.rotation.T
    origins = np.tile(pose.position, (len(world), 1))
    locations, ray_idx, _ = mesh.ray.intersects_location(origins, world, multiple_hits=False)
    rng = np.full(len(world), np.inf)
    np.minimum.at(rng, ray_idx, np.linalg.norm(locations - pose.position, axis=1))
    depth = rng * optical[:, 2]
    depth[~(rng <= max_range)] = np.inf  # no return within range (the DepthFrame convention)
    return DepthFrame(0.0, pose, intrinsics, depth.reshape(intrinsics.height, intrinsics.width), max_range)


def ring_pose(angle: float, distance: float = 5.0, depth: float = 5.0) -> Pose:
    """A camera on a circle around the cylinder, looking at its axis."""
    position = CYL_CENTER[:2] + distance * np.array([np.cos(angle), np.sin(angle)])
    return Pose([position[0], position[1], depth], [0.0, 0.0, angle + np.pi])


@pytest.fixture(scope="session")
def cylinder() -> trimesh.Trimesh:
    return cylinder_mesh()


@pytest.fixture(scope="session")
def small_settings() -> MapSettings:
    return MapSettings(
        bounds_min=(-8.0, -8.0, -1.0), bounds_max=(8.0, 8.0, 11.0), frontier=FrontierSettings(min_cluster_size=1)
    )


@pytest.fixture(scope="session")
def front_frame(cylinder: trimesh.Trimesh) -> DepthFrame:
    return render(cylinder, ring_pose(np.pi))


class CylinderTools:
    """The cylinder's geometry and renderers, handed to tests as one fixture."""

    center = CYL_CENTER
    radius = CYL_RADIUS
    height = CYL_HEIGHT
    intrinsics = INTRINSICS

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        self.mesh = mesh

    def render(self, pose: Pose, max_range: float = 10.0) -> DepthFrame:
        return render(self.mesh, pose, max_range)

    @staticmethod
    def ring_pose(angle: float, distance: float = 5.0, depth: float = 5.0) -> Pose:
        return ring_pose(angle, distance, depth)


@pytest.fixture(scope="session")
def cyl(cylinder: trimesh.Trimesh) -> CylinderTools:
    return CylinderTools(cylinder)
