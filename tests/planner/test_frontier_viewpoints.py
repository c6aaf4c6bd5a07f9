"""Frontier viewpoints on maps of known geometry: along the surface's outward normal, facing the cluster."""

from dataclasses import replace

import numpy as np

from merrow.mapping.frontier import FrontierSettings
from merrow.mapping.occupancy import MapSettings, OccupancyMap
from merrow.planner.viewpoints import frontier_viewpoints

SETTINGS = MapSettings(
    bounds_min=(-10.0, -10.0, -2.0), bounds_max=(10.0, 10.0, 12.0), frontier=FrontierSettings(min_cluster_size=5)
)
STAND_OFF = 3.0


def _seen_part(points: np.ndarray, normals: np.ndarray, origin: np.ndarray, half_angle_deg: float) -> np.ndarray:
    """The surface points a sensor at ``origin`` sees: facing it and within a cone around its view of the origin."""
    to_sensor = origin - points
    distance = np.linalg.norm(to_sensor, axis=1)
    facing = np.sum(normals * to_sensor, axis=1) > 0.1 * distance
    axis = -origin / np.linalg.norm(origin[:2]) if np.linalg.norm(origin[:2]) else np.array([1.0, 0.0, 0.0])
    axis = np.array([axis[0], axis[1], 0.0])
    in_cone = np.sum(-to_sensor * axis, axis=1) > np.cos(np.radians(half_angle_deg)) * distance
    return points[facing & in_cone]


def _map_of(points: np.ndarray, origin: np.ndarray, settings: MapSettings = SETTINGS) -> OccupancyMap:
    m = OccupancyMap(settings)
    m.insert_point_cloud(points, origin)
    return m


def _check_viewpoints(m: OccupancyMap, outward_at) -> np.ndarray:
    """Every cluster's viewpoint: ``STAND_OFF`` from its centre along the outward normal, facing the centre."""
    clusters = m.frontier_clusters()
    assert clusters
    centres = np.array([c.center for c in clusters])
    normals = np.array([c.normal for c in clusters])
    views = frontier_viewpoints(centres, normals, STAND_OFF)
    for cluster, pose in zip(clusters, views.poses, strict=True):
        anchor = cluster.points[np.argmin(np.linalg.norm(cluster.points - cluster.center, axis=1))]
        outward = outward_at(anchor)
        assert np.dot(cluster.normal, outward) > 0.95  # the surface normal, outwards
        # A level camera puts the centre on its optical axis: the stand-off is along the
        # normal's horizontal part (the surfaces here are vertical).
        offset = pose[:3] - cluster.center
        level = cluster.normal * [1.0, 1.0, 0.0]
        np.testing.assert_allclose(offset, STAND_OFF * level / np.linalg.norm(level), atol=1e-9)
        heading = np.array([np.cos(pose[3]), np.sin(pose[3])])
        towards = -offset[:2] / np.linalg.norm(offset[:2])
        assert np.dot(heading, towards) > 1.0 - 1e-9  # facing the cluster centre
    return views.poses


def test_on_a_plane_the_viewpoint_stands_off_along_the_wall_normal() -> None:
    # A wall x = 4, seen from the origin over a cone: the frontier rings the seen patch.
    y, z = np.meshgrid(np.arange(-9.0, 9.0, 0.04), np.arange(-1.5, 11.5, 0.04))
    wall = np.column_stack([np.full(y.size, 4.0), y.ravel(), z.ravel()])
    origin = np.array([0.0, 0.0, 5.0])
    seen = _seen_part(wall, np.tile([-1.0, 0.0, 0.0], (len(wall), 1)), origin, 35.0)
    poses = _check_viewpoints(_map_of(seen, origin), lambda p: np.array([-1.0, 0.0, 0.0]))
    np.testing.assert_allclose(poses[:, 0], 4.0 - STAND_OFF, atol=0.15)  # on the seen side of the wall


def test_on_a_cylinder_the_viewpoint_stands_off_along_the_radius() -> None:
    radius, centre = 2.0, np.array([0.0, 0.0, 5.0])
    a, z = np.meshgrid(np.arange(0.0, 2 * np.pi, 0.01), np.arange(1.0, 9.0, 0.04))
    radial = np.column_stack([np.cos(a).ravel(), np.sin(a).ravel(), np.zeros(a.size)])
    points = centre * [1, 1, 0] + radius * radial + np.column_stack([np.zeros((a.size, 2)), z.ravel()])
    origin = np.array([-6.0, 0.0, 5.0])
    seen = _seen_part(points, radial, origin, 25.0)

    def outward(p: np.ndarray) -> np.ndarray:
        r = np.array([p[0] - centre[0], p[1] - centre[1], 0.0])
        return r / np.linalg.norm(r)

    poses = _check_viewpoints(_map_of(seen, origin), outward)
    assert np.all(np.linalg.norm(poses[:, :2] - centre[:2], axis=1) > radius + 0.8 * STAND_OFF)
    assert np.all(poses[:, 0] < centre[0])  # on the seen side


def test_classic_clusters_keep_the_unknown_direction() -> None:
    y, z = np.meshgrid(np.arange(-9.0, 9.0, 0.04), np.arange(-1.5, 11.5, 0.04))
    wall = np.column_stack([np.full(y.size, 4.0), y.ravel(), z.ravel()])
    origin = np.array([0.0, 0.0, 5.0])
    seen = _seen_part(wall, np.tile([-1.0, 0.0, 0.0], (len(wall), 1)), origin, 35.0)
    frontier = FrontierSettings(rule="classic", min_cluster_size=5)
    clusters = _map_of(seen, origin, replace(SETTINGS, frontier=frontier)).frontier_clusters()
    assert clusters
    for cluster in clusters:
        np.testing.assert_allclose(cluster.normal, cluster.unknown_direction)
