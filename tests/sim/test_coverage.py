"""Coverage ground truth: full and half orbits of a monopile, occlusion, incidence, FOV."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from merrow.frames import Pose
from merrow.sim.coverage import CoverageTracker, SurfaceSamples
from merrow.sim.scene import Scene
from merrow.sim.sensor_settings import DepthCameraSettings
from merrow.sim.structures import HarbourWall, Monopile, seabed_mesh, structure_mesh
from merrow.types import Bounds, CameraIntrinsics

RADIUS = 3.0
STANDOFF = 6.0  # camera distance from the pile axis (m)
MAX_INCIDENCE = 70.0
# Only the plain pile between 12 m and 28 m depth counts (the transition piece ends at 10 m).
BOUNDS = Bounds(min=(-12.0, -12.0, 12.0), max=(12.0, 12.0, 28.0))
INTRINSICS = CameraIntrinsics.from_fov(64, 48, math.radians(90.0))


def _monopile_scene(extra: dict | None = None) -> Scene:
    pile = Monopile(
        position=(0.0, 0.0, 30.0), pile_radius=RADIUS, transition_piece_radius=3.4, transition_piece_bottom_depth=10.0
    )
    structures = {"monopile": structure_mesh(pile)}
    structures.update(extra or {})
    return Scene(structures, 30.0, seabed_mesh(30.0, BOUNDS))


@pytest.fixture(scope="module")
def scene() -> Scene:
    return _monopile_scene()


@pytest.fixture(scope="module")
def samples(scene: Scene) -> SurfaceSamples:
    return scene.surface_samples(0.25, BOUNDS, seed=1)


def _looking_at_axis(azimuth: float, depth: float, standoff: float = STANDOFF) -> Pose:
    """Camera at ``azimuth`` (rad from north) around the pile, level, facing the axis."""
    position = [standoff * math.cos(azimuth), standoff * math.sin(azimuth), depth]
    return Pose(position, [0.0, 0.0, azimuth + math.pi])


def _orbit(tracker: CoverageTracker, azimuths: np.ndarray) -> None:
    t = 0.0
    for depth in np.arange(12.0, 28.01, 0.5):
        for azimuth in azimuths:
            tracker.observe(t, _looking_at_axis(azimuth, depth))
            t += 0.2


def _half_width_of_view() -> float:
    """Largest angle (rad) around the pile, from the camera's azimuth, seen within MAX_INCIDENCE."""

    def excess(alpha: float) -> float:
        to_camera = np.array([STANDOFF - RADIUS * math.cos(alpha), -RADIUS * math.sin(alpha)])
        normal = np.array([math.cos(alpha), math.sin(alpha)])
        return normal @ to_camera / np.linalg.norm(to_camera) - math.cos(math.radians(MAX_INCIDENCE))

    return brentq(excess, 0.0, math.acos(RADIUS / STANDOFF))


def test_samples_cover_the_pile_inside_the_bounds_only(samples: SurfaceSamples) -> None:
    area = 2 * math.pi * RADIUS * 16.0
    assert samples.total_area == pytest.approx(area, rel=0.03)
    assert len(samples) == pytest.approx(area / 0.25**2, rel=0.03)
    assert (samples.points[:, 2] >= 12.0).all() and (samples.points[:, 2] <= 28.0).all()
    radial = np.hypot(samples.points[:, 0], samples.points[:, 1])
    np.testing.assert_allclose(radial, RADIUS, atol=0.01)
    # Normals point out of the pile, horizontally.
    outward = samples.points[:, :2] / radial[:, None]
    assert np.all(np.einsum("ij,ij->i", samples.normals[:, :2], outward) > 0.99)


def test_full_orbit_sees_the_whole_pile(scene: Scene, samples: SurfaceSamples) -> None:
    tracker = CoverageTracker(samples, scene, INTRINSICS, max_range=8.0, max_incidence_deg=MAX_INCIDENCE)
    _orbit(tracker, np.radians(np.arange(0.0, 360.0, 10.0)))
    assert tracker.fraction > 0.99
    fractions = [f for _, f in tracker.history]
    assert len(fractions) == 33 * 36 and np.all(np.diff(fractions) >= 0)
    assert tracker.history[-1][0] == pytest.approx(0.2 * (33 * 36 - 1))


@pytest.mark.slow
def test_orbiting_the_north_side_sees_the_north_half(scene: Scene, samples: SurfaceSamples) -> None:
    # Each view covers +-alpha around its azimuth, so views over [-(90-alpha), 90-alpha]
    # deg cover exactly the north half of the pile.
    alpha = _half_width_of_view()
    assert math.radians(30.0) < alpha < math.radians(60.0)  # the incidence limit matters
    limit = math.pi / 2 - alpha
    tracker = CoverageTracker(samples, scene, INTRINSICS, max_range=8.0, max_incidence_deg=MAX_INCIDENCE)
    new = 0
    t = 0.0
    for depth in np.arange(12.0, 28.01, 0.5):
        for azimuth in np.linspace(-limit, limit, 40):
            new += tracker.observe(t, _looking_at_axis(azimuth, depth))
            t += 0.2
    assert tracker.fraction == pytest.approx(0.5, abs=0.05)
    assert new == tracker.seen.sum()
    # What was seen is the north-facing part, and nearly all of it.
    seen_normals = samples.normals[tracker.seen]
    assert np.all(seen_normals[:, 0] > -0.05)
    north = samples.normals[:, 0] > 0.05
    assert tracker.seen[north].mean() > 0.97
    # Views over the whole north semicircle see alpha beyond it on both sides.
    wider = CoverageTracker(samples, scene, INTRINSICS, max_range=8.0, max_incidence_deg=MAX_INCIDENCE)
    for depth in np.arange(12.0, 28.01, 0.5):
        for azimuth in np.linspace(-math.pi / 2, math.pi / 2, 40):
            wider.observe(0.0, _looking_at_axis(azimuth, depth))
    assert wider.fraction == pytest.approx((math.pi + 2 * alpha) / (2 * math.pi), abs=0.02)


def test_occluded_samples_are_not_seen() -> None:
    # A wall between the camera and the pile hides it completely.
    wall = HarbourWall(position=(4.5, 0.0, 30.0), yaw_deg=0.0, length=20.0, height=30.0, thickness=0.3)
    blocked = _monopile_scene({"wall": structure_mesh(wall)})
    pile_only = blocked.surface_samples(0.25, BOUNDS, seed=1)
    pile_only = pile_only.subset(pile_only.structure == blocked.names.index("monopile"))
    assert len(pile_only) > 1000
    tracker = CoverageTracker(pile_only, blocked, INTRINSICS, max_range=8.0)
    for depth in np.arange(12.0, 28.01, 1.0):
        tracker.observe(0.0, _looking_at_axis(0.0, depth))
    assert tracker.fraction == 0.0
    # Without the wall the same views see the north face of the pile.
    open_scene = _monopile_scene()
    tracker = CoverageTracker(open_scene.surface_samples(0.25, BOUNDS, seed=1), open_scene, INTRINSICS, max_range=8.0)
    for depth in np.arange(12.0, 28.01, 1.0):
        tracker.observe(0.0, _looking_at_axis(0.0, depth))
    assert 0.1 < tracker.fraction < 0.3


def test_visibility_on_a_plane_matches_fov_range_and_incidence() -> None:
    # The face of a wall (plane x = 0, facing south) seen obliquely: no occluders, so
    # visibility is exactly FOV and depth range and incidence.
    wall = HarbourWall(position=(0.0, 0.0, 40.0), yaw_deg=180.0, length=60.0, height=40.0, thickness=1.0)
    bounds = Bounds(min=(-1.0, -29.0, 1.0), max=(0.5, 29.0, 39.0))
    scene = Scene({"wall": structure_mesh(wall)})
    samples = scene.surface_samples(0.3, bounds, seed=2)
    assert np.allclose(samples.normals, [-1.0, 0.0, 0.0])
    k = CameraIntrinsics.from_fov(80, 60, math.radians(70.0))
    # Close and oblique, the incidence limit cuts inside the image; farther and
    # straighter, the range limit does.
    close = Pose([-3.0, 1.0, 20.0], np.radians([0.0, 10.0, 50.0]))
    far = Pose([-5.0, 1.0, 20.0], np.radians([0.0, 10.0, 30.0]))
    for camera, cut in ((close, "incidence"), (far, "range")):
        tracker = CoverageTracker(samples, scene, k, max_range=7.0, max_incidence_deg=60.0, min_range=0.5)
        assert tracker.observe(3.0, camera) == tracker.seen.sum() > 50
        # Independent reference: optical axes from the rotation's columns.
        forward, right, down = camera.rotation.T
        offset = samples.points - camera.position
        z = offset @ forward
        u = k.fx * (offset @ right) / z + k.cx
        v = k.fy * (offset @ down) / z + k.cy
        incidence = np.degrees(np.arccos(-(samples.normals * offset).sum(axis=1) / np.linalg.norm(offset, axis=1)))
        in_image = (z > 0) & (u >= -0.5) & (u <= k.width - 0.5) & (v >= -0.5) & (v <= k.height - 0.5)
        expected = in_image & (z > 0.5) & (z <= 7.0) & (incidence < 60.0)
        assert np.array_equal(tracker.seen, expected)
        if cut == "incidence":
            assert np.sum(in_image & (incidence >= 60.0) & (z <= 7.0)) > 50
        else:
            assert np.sum(in_image & (z > 7.0) & (incidence < 60.0)) > 50
        assert tracker.observe(3.2, camera) == 0  # nothing new from the same pose


def test_tracker_for_a_depth_camera_uses_its_image_and_ranges(scene: Scene, samples: SurfaceSamples) -> None:
    camera = DepthCameraSettings(width=80, height=60, horizontal_fov_deg=70.0, min_range=0.4, max_range=6.5)
    tracker = CoverageTracker.for_camera(samples, scene, camera, max_incidence_deg=65.0)
    assert (tracker.intrinsics.width, tracker.intrinsics.height) == (80, 60)
    assert tracker.intrinsics.fx == pytest.approx(40.0 / math.tan(math.radians(35.0)))
    assert (tracker.min_range, tracker.max_range, tracker.max_incidence_deg) == (0.4, 6.5, 65.0)


def test_tracker_rejects_bad_settings(scene: Scene, samples: SurfaceSamples) -> None:
    with pytest.raises(ValueError, match="max_incidence_deg"):
        CoverageTracker(samples, scene, INTRINSICS, max_range=8.0, max_incidence_deg=120.0)
    with pytest.raises(ValueError, match="min_range"):
        CoverageTracker(samples, scene, INTRINSICS, max_range=8.0, min_range=9.0)
    empty = scene.surface_samples(0.25, Bounds(min=(20.0, 20.0, 1.0), max=(21.0, 21.0, 2.0)))
    with pytest.raises(ValueError, match="at least one"):
        CoverageTracker(empty, scene, INTRINSICS, max_range=8.0)


def test_sampling_drops_hidden_surfaces_and_is_seeded() -> None:
    scene = _monopile_scene()
    everything = scene.surface_samples(0.5, seed=3)
    # No samples on the underside resting on the seabed, nor above the water surface.
    on_seabed_facing_down = (everything.points[:, 2] > 29.99) & (everything.normals[:, 2] > 0.5)
    assert not on_seabed_facing_down.any()
    assert (everything.points[:, 2] >= 0.0).all()
    # The underside of the transition piece (normal down, 3 m < r < 3.4 m) is sampled.
    underside = everything.normals[:, 2] > 0.99
    assert underside.any() and np.allclose(everything.points[underside, 2], 10.0)
    again = scene.surface_samples(0.5, seed=3)
    assert np.array_equal(everything.points, again.points)
    assert not np.array_equal(everything.points, scene.surface_samples(0.5, seed=4).points)
    with_seabed = scene.surface_samples(0.5, BOUNDS, seed=3, include_seabed=False)
    assert "seabed" not in {scene.names[i] for i in with_seabed.structure}
    seabed_bounds = Bounds(min=(-12.0, -12.0, 12.0), max=(12.0, 12.0, 30.0))
    seabed = scene.surface_samples(0.5, seabed_bounds, seed=3, include_seabed=True)
    on_bed = seabed.structure == scene.names.index("seabed")
    # Seabed samples cover the box floor except the pile's footprint (buried under it).
    footprint = np.hypot(seabed.points[on_bed, 0], seabed.points[on_bed, 1]) < RADIUS - 0.05
    assert not footprint.any()
    expected = (24.0 * 24.0 - math.pi * RADIUS**2) / 0.25
    assert on_bed.sum() == pytest.approx(expected, rel=0.05)
