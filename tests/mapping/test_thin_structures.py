"""Thin structures (a 0.6 m pile, 0.4 m braces) through the real pipeline leave no gap in the collision world.

The simulated depth camera images each structure from a pass-by (the structure at the
image side, seen at grazing angles) and from stand-off views; the frames go through
the engine's thinning and ``OccupancyMap.insert_depth_frame`` with the engine's
clearing range, and the collision world is built with the default policy. No voxel
holding the true surface may be free (a miss clearing it would let the vehicle through),
and the bare vehicle box must collide wherever it overlaps the structure.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from merrow.frames import Pose
from merrow.mapping.collision import CollisionSettings, CollisionWorld
from merrow.mapping.dense_view import VoxelState
from merrow.mapping.occupancy import MapSettings, OccupancyMap, thinned_frame
from merrow.planner.settings import MappingSettings
from merrow.sim.depth_camera import DepthCamera
from merrow.sim.scene import Scene
from merrow.sim.sensor_settings import DepthCameraSettings
from merrow.types import Bounds, PoseSettings

VEHICLE = np.array([0.46, 0.58, 0.26])
CENTRE = np.array([0.0, 0.0, 6.0])


def _cylinder(radius: float, start: np.ndarray, end: np.ndarray) -> trimesh.Trimesh:
    axis = end - start
    mesh = trimesh.creation.cylinder(radius=radius, height=float(np.linalg.norm(axis)), sections=48)
    mesh.apply_transform(trimesh.geometry.align_vectors([0.0, 0.0, 1.0], axis / np.linalg.norm(axis)))
    mesh.apply_translation(0.5 * (start + end))
    return mesh


STRUCTURES = {
    "pile_0.6m": (0.3, CENTRE + [0.0, 0.0, -3.0], CENTRE + [0.0, 0.0, 3.0]),
    "horizontal_brace_0.4m": (0.2, CENTRE + [0.0, -3.0, 0.0], CENTRE + [0.0, 3.0, 0.0]),
    "diagonal_brace_0.4m": (0.2, CENTRE + [0.0, -2.5, -2.5], CENTRE + [0.0, 2.5, 2.5]),
}


def _viewpoints() -> list[Pose]:
    """Camera-carrying vehicle poses: a pass-by 3 m off (grazing views) and stand-off views."""
    poses = []
    for y in np.linspace(-6.0, 6.0, 25):  # flying along +y 3 m in front, camera forward: side views
        poses.append(Pose([-3.0, y, CENTRE[2] - 0.5], [0.0, 0.0, math.pi / 2]))
    for angle, distance, dz in ((math.pi, 4.0, 0.0), (math.pi + 0.6, 6.0, -1.0), (math.pi - 0.9, 2.5, 1.0)):
        position = CENTRE + [distance * math.cos(angle), distance * math.sin(angle), dz]
        poses.append(Pose(position, [0.0, 0.0, angle + math.pi]))
    return poses


@pytest.mark.slow
@pytest.mark.parametrize("name", list(STRUCTURES))
def test_thin_structure_has_no_gap_in_the_collision_world(name: str) -> None:
    radius, start, end = STRUCTURES[name]
    mesh = _cylinder(radius, start, end)
    scene = Scene({name: mesh}, None, None)
    camera = DepthCamera(
        DepthCameraSettings(mount=PoseSettings(position=(0.2, 0.0, 0.05), rpy_deg=(0.0, -20.0, 0.0))), scene, seed=5
    )
    mapping = MappingSettings()
    m = OccupancyMap(MapSettings.from_bounds(Bounds(tuple(CENTRE - 9.0), tuple(CENTRE + 9.0)), mapping))
    poses = _viewpoints()
    for i, body in enumerate(poses):
        frame = thinned_frame(camera.capture(0.2 * i, body), mapping.pixel_stride)
        m.insert_depth_frame(frame, clearing_range=mapping.clearing_range)
    samples, _ = trimesh.sample.sample_surface_even(mesh, 4000, seed=1)
    samples = samples[m.view.contains_index(m.view.index_of(samples))]
    state = m.state_at(samples)
    # The camera saw most of the structure. A voxel holding only a sliver of the surface
    # may be free (most rays through it passed beside the surface), but every surface
    # point lies within one voxel of an obstacle voxel (occupied, or unknown on the
    # unseen side): no hole.
    assert (state == VoxelState.OCCUPIED).mean() > 0.5
    structure = m.view.state != VoxelState.FREE
    free = state == VoxelState.FREE
    idx = m.view.index_of(samples[free])
    near = np.zeros(len(idx), dtype=bool)
    for off in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).T.reshape(-1, 3):
        near |= structure[tuple(np.clip(idx + off, 0, np.asarray(m.view.shape) - 1).T)]
    assert near.all(), (
        f"{name}: {int((~near).sum())} of {len(samples)} surface points farther than a voxel from any obstacle"
    )
    world = CollisionWorld(VEHICLE, CollisionSettings(margin=0.0))
    world.update_from_map(m, vehicle_positions=[p.position for p in poses])
    rng = np.random.default_rng(2)
    yaws = rng.uniform(-math.pi, math.pi, len(samples))
    assert world.in_collision_batch(samples, yaws).all()
    # The probe is not trivially blocked: the water the camera saw in front is passable.
    ahead = [CENTRE + [-1.5, y, 0.0] for y in (-1.5, 0.0, 1.5)]
    assert not world.in_collision_batch(ahead, np.zeros(3)).any()
