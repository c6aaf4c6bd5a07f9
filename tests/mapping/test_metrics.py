"""Map metrics and coverage of a known surface."""

from __future__ import annotations

import numpy as np

from merrow.mapping.metrics import map_metrics, surface_coverage
from merrow.mapping.occupancy import MapSettings, OccupancyMap


def _cylinder_samples(cyl, n: int = 4000) -> np.ndarray:
    rng = np.random.default_rng(0)
    th = rng.uniform(0.0, 2.0 * np.pi, n)
    z = rng.uniform(cyl.center[2] - 1.5, cyl.center[2] + 1.5, n)  # within the views
    return np.stack([cyl.radius * np.cos(th), cyl.radius * np.sin(th), z], axis=1)


def test_coverage_grows_with_views_and_metrics_add_up(cyl, small_settings: MapSettings) -> None:
    m = OccupancyMap(small_settings)
    samples = _cylinder_samples(cyl)
    zero = map_metrics(m, samples)
    assert zero.coverage == 0.0 and zero.known_volume == 0.0 and zero.frontier_count == 0
    m.insert_depth_frame(cyl.render(cyl.ring_pose(np.pi)))
    one = map_metrics(m, samples)
    # One view sees a bit less than half the pile's side (the rest faces away).
    assert 0.2 < one.coverage < 0.5
    for angle in (np.pi / 2, 0.0, -np.pi / 2):
        m.insert_depth_frame(cyl.render(cyl.ring_pose(angle)))
    four = map_metrics(m, samples)
    assert four.coverage > 0.95
    assert four.known_volume > one.known_volume
    assert abs(four.known_volume - (four.free_volume + four.occupied_volume)) < 1e-9
    assert four.occupied_surface_voxels > 0.8 * four.occupied_volume / m.resolution**3
    assert four.frontier_count == m.frontier_count
    # Weights: counting only the seen side gives full coverage.
    weights = (samples[:, 0] < -1.0).astype(float)
    assert surface_coverage(OccupancyMap(small_settings).view, samples, weights) == 0.0
    assert map_metrics(m, samples, weights).coverage == 1.0


def test_coverage_of_the_simulated_monopile_from_its_own_camera() -> None:
    from merrow.config import load_scenario
    from merrow.frames import Pose
    from merrow.launch_configs import LAUNCH_CONFIGS_DIR
    from merrow.mapping.dense_view import VoxelState
    from merrow.sim.depth_camera import DepthCamera
    from merrow.sim.scene import Scene

    scenario = load_scenario(LAUNCH_CONFIGS_DIR / "scenarios" / "monopile.yaml")
    scene = Scene.from_scenario(scenario)
    camera = DepthCamera(scenario.sensors.depth_camera, scene, seed=0)
    samples = scene.surface_samples(0.25, scenario.bounds, seed=0)
    m = OccupancyMap(MapSettings.from_bounds(scenario.bounds))
    coverage = [0.0]
    for k, angle in enumerate((np.pi, np.pi / 2, 0.0)):
        body = Pose([6.5 * np.cos(angle), 6.5 * np.sin(angle), 20.0], [0.0, 0.0, angle + np.pi])
        frame = camera.capture(0.2 * k, body)
        result = m.insert_depth_frame(frame)
        assert result.n_inserted > 5000
        # The camera's (noisy) returns land on occupied voxels.
        assert (m.state_at(frame.points_world()) == VoxelState.OCCUPIED).mean() > 0.85
        coverage.append(map_metrics(m, samples.points, samples.area).coverage)
    assert coverage[1] > 0.05 and np.all(np.diff(coverage) > 0.02)
