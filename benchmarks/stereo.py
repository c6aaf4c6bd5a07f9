"""Stereo vision figures: rendered pairs through OpenCV SGBM depth and stereo visual odometry.

The scene is a 160 m harbour wall in 14 m of water over a textured seabed. The vehicle
runs along the wall's face at a 3 m stand-off (the camera looking at the wall, 15 deg
down, so the seabed is in view too), at ``--speed`` m/s with pairs at ``--rate`` Hz,
weaving in depth, stand-off and heading, for ``--distance`` metres.

* ``vo_drift_fraction``: the VO deltas composed from the true start pose; the
  translation error at the end divided by the distance travelled, clear water
  (visibility 12 m). A failed pair contributes no motion (it is lost), as it would be.
* ``vo_drift_fraction_turbid``: the same run at visibility 4 m.
* ``vo_valid_fraction*``: fraction of pairs with a valid VO sample; ``vo_mean_nees*``:
  mean NEES (6 DOF) of the valid samples against the true deltas (6 if consistent).
* ``sgbm_depth_rmse_m_at_3m``: depth RMSE of SGBM on a textured plane facing the camera
  at 3 m (clear water), over ``PLANE_PAIRS`` pairs; ``sgbm_valid_fraction_at_3m``: the
  fraction of pixels with a depth (the left band SGBM cannot search is invalid).
* ``stereo_pipeline_hz``: depth + VO per pair at 320x240 with ``cv2.setNumThreads(1)``,
  from the process CPU time of the clear-water run (rendering excluded);
  ``stereo_pipeline_hz_wall`` from wall time (it carries the machine's load).
* ``render_s_per_pair``: wall time to render one pair (both images), clear-water run.

Prints one JSON object. ``--quick`` runs 10 m (for a smoke test).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import cv2
import numpy as np

from merrow.frames import Pose
from merrow.sim.scene import Scene
from merrow.sim.stereo_render import StereoRenderer, StereoRenderSettings
from merrow.sim.structures import HarbourWall, seabed_mesh, structure_mesh
from merrow.types import Bounds, PoseSettings
from merrow.vision.camera import StereoCameraSettings
from merrow.vision.frontend import StereoFrontEnd, StereoFrontEndSettings

WATER_DEPTH = 14.0
STANDOFF = 3.0
PLANE_PAIRS = 5


def wall_scene(length: float) -> Scene:
    # The wall's face is the plane x = 0, facing -x (south); the seabed at 14 m.
    wall = HarbourWall(
        position=(0.0, 0.5 * length - 10.0, WATER_DEPTH),
        yaw_deg=180.0,
        length=length,
        height=WATER_DEPTH,
        thickness=2.0,
    )
    bounds = Bounds(min=(-40.0, -20.0, 0.0), max=(0.0, length, WATER_DEPTH))
    return Scene({"wall": structure_mesh(wall)}, WATER_DEPTH, seabed_mesh(WATER_DEPTH, bounds))


def trajectory(distance: float, speed: float, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Times and true poses (eta) along the wall: y grows, with weaves in x, z and yaw."""
    n = int(round(distance / speed * rate)) + 1
    t = np.arange(n) / rate
    eta = np.zeros((n, 6))
    eta[:, 0] = -STANDOFF + 0.3 * np.sin(0.21 * t)
    eta[:, 1] = speed * t
    eta[:, 2] = 8.0 + 1.0 * np.sin(0.13 * t)
    eta[:, 3] = 0.03 * np.sin(0.9 * t)
    eta[:, 4] = 0.03 * np.sin(0.7 * t)
    eta[:, 5] = 0.15 * np.sin(0.17 * t)
    return t, eta


def run_vo(scene: Scene, visibility: float, t: np.ndarray, eta: np.ndarray, seed: int) -> dict[str, float]:
    camera = StereoCameraSettings(mount=PoseSettings(position=(0.2, 0.0, 0.0), rpy_deg=(0.0, -15.0, 0.0)))
    renderer = StereoRenderer(scene, StereoRenderSettings(visibility=visibility), camera, seed=seed)
    front = StereoFrontEnd(StereoFrontEndSettings(camera=camera))
    estimate = Pose.from_eta(eta[0]).matrix()
    render_wall = cpu = wall = 0.0
    valid = 0
    nees = []
    for k in range(len(t)):
        start = time.perf_counter()
        left, right = renderer.render_body(Pose.from_eta(eta[k]))
        render_wall += time.perf_counter() - start
        start_cpu, start = time.process_time(), time.perf_counter()
        _, sample = front.process(float(t[k]), left, right)
        cpu += time.process_time() - start_cpu
        wall += time.perf_counter() - start
        if sample is None or not sample.valid:
            continue
        valid += 1
        estimate = estimate @ sample.delta.matrix()
        truth = Pose.from_eta(eta[k - 1]).inverse().compose(Pose.from_eta(eta[k]))
        error = np.concatenate([sample.delta.position - truth.position, sample.delta.rpy - truth.rpy])
        error[3:] = (error[3:] + math.pi) % (2 * math.pi) - math.pi
        nees.append(float(error @ np.linalg.solve(sample.covariance, error)))
    travelled = float(np.sum(np.linalg.norm(np.diff(eta[:, :3], axis=0), axis=1)))
    final_error = float(np.linalg.norm(estimate[:3, 3] - eta[-1, :3]))
    return {
        "drift_fraction": final_error / travelled,
        "final_error_m": final_error,
        "distance_m": travelled,
        "valid_fraction": valid / max(1, len(t) - 1),
        "mean_nees": float(np.mean(nees)) if nees else math.nan,
        "pipeline_hz": len(t) / cpu,
        "pipeline_hz_wall": len(t) / wall,
        "render_s_per_pair": render_wall / len(t),
    }


def sgbm_at_3m(scene: Scene) -> tuple[float, float]:
    camera = StereoCameraSettings()
    renderer = StereoRenderer(scene, StereoRenderSettings(), camera, seed=3)
    front = StereoFrontEnd(StereoFrontEndSettings(camera=camera))
    errors, pixels = [], 0
    for i in range(PLANE_PAIRS):
        # Looking north at the wall (x = 0) from x = -3 m: every pixel sees the wall at 3 m.
        left, right = renderer.render(Pose([-STANDOFF, 3.1 * i, 6.0 + 0.37 * i], [0.0, 0.0, 0.0]))
        frame, _, _ = front.depth.compute(0.0, left, right)
        valid = np.isfinite(frame.depth)
        errors.append(frame.depth[valid] - STANDOFF)
        pixels += frame.depth.size
    e = np.concatenate(errors)
    return float(np.sqrt(np.mean(e**2))), len(e) / pixels


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10 m instead of --distance")
    parser.add_argument("--distance", type=float, default=100.0, help="trajectory length (m)")
    parser.add_argument("--speed", type=float, default=0.5, help="vehicle speed along the wall (m/s)")
    parser.add_argument("--rate", type=float, default=2.5, help="stereo pair rate (Hz)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    distance = 10.0 if args.quick else args.distance
    scene = wall_scene(distance + 40.0)
    t, eta = trajectory(distance, args.speed, args.rate)
    started = time.perf_counter()
    clear = run_vo(scene, 12.0, t, eta, args.seed)
    turbid = run_vo(scene, 4.0, t, eta, args.seed + 1)
    rmse, valid = sgbm_at_3m(scene)
    print(
        json.dumps(
            {
                "vo_drift_fraction": clear["drift_fraction"],
                "vo_drift_fraction_turbid": turbid["drift_fraction"],
                "vo_final_error_m": clear["final_error_m"],
                "vo_final_error_m_turbid": turbid["final_error_m"],
                "vo_distance_m": clear["distance_m"],
                "vo_pairs": len(t),
                "vo_step_m": args.speed / args.rate,
                "vo_valid_fraction": clear["valid_fraction"],
                "vo_valid_fraction_turbid": turbid["valid_fraction"],
                "vo_mean_nees": clear["mean_nees"],
                "vo_mean_nees_turbid": turbid["mean_nees"],
                "sgbm_depth_rmse_m_at_3m": rmse,
                "sgbm_valid_fraction_at_3m": valid,
                "stereo_pipeline_hz": clear["pipeline_hz"],
                "stereo_pipeline_hz_wall": clear["pipeline_hz_wall"],
                "render_s_per_pair": clear["render_s_per_pair"],
                "benchmark_wall_s": time.perf_counter() - started,
            }
        )
    )


if __name__ == "__main__":
    main()
