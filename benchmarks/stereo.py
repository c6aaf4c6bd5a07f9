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
* ``ekf_drift_fraction_stereo_vo``: the closed loop along the same wall (``sensing:
  stereo``: every pair rendered, OpenCV depth and odometry, the EKF fusing IMU, the
  OpenCV odometry with its own covariance, pressure depth and the AHRS; the MPC
  tracking a 0.5 m/s weave on the EKF's estimate in a 0.15 m/s current along the wall),
  on a perturbed vehicle (``truth.mismatch: perturbed``; the EKF assumes the vehicle
  file's 0.08 s thruster lag): the EKF's position error at the end over the distance flown.
  ``ekf_final_error_m_stereo_vo`` is that error, ``ekf_vo_fused_fraction_stereo_vo``
  the fraction of pairs whose odometry the EKF fused.
* ``ekf_drift_fraction_stereo_vo_dvl``: the same with the scenario's DVL fused too.

Prints one JSON object. ``--quick`` runs 10 m (for a smoke test).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace

import cv2
import numpy as np

from merrow.config import ScenarioConfig, load_scenario
from merrow.control.mpc import MPCController
from merrow.control.vehicle_model import VehicleModel
from merrow.estimation.ekf import ekf_at_start
from merrow.frames import Pose
from merrow.provenance import source_revision
from merrow.sim.scene import Scene
from merrow.sim.sensor_settings import StereoRenderSettings
from merrow.sim.simulator import Simulator, SimulatorSettings
from merrow.sim.stereo_render import StereoRenderer
from merrow.sim.structures import HarbourWall, seabed_mesh, structure_mesh
from merrow.types import Bounds, PoseSettings, ReferenceSample
from merrow.vision.camera import StereoCameraSettings
from merrow.vision.frontend import StereoFrontEnd, StereoFrontEndSettings
from merrow.wiring import estimator_settings

WATER_DEPTH = 14.0
STANDOFF = 3.0
PLANE_PAIRS = 5


def wall(length: float) -> HarbourWall:
    """The wall: its face is the plane x = 0, facing -x (south), from y = -10 m; the seabed at 14 m."""
    position = (0.0, 0.5 * length - 10.0, WATER_DEPTH)
    return HarbourWall(position=position, yaw_deg=180.0, length=length, height=WATER_DEPTH, thickness=2.0)


def wall_bounds(length: float) -> Bounds:
    return Bounds(min=(-40.0, -20.0, 0.0), max=(0.0, length, WATER_DEPTH))


def wall_scene(length: float) -> Scene:
    return Scene({"wall": structure_mesh(wall(length))}, WATER_DEPTH, seabed_mesh(WATER_DEPTH, wall_bounds(length)))


class WallWeave:
    """The weave of :func:`trajectory` as a reference the MPC tracks (position, velocity, acceleration)."""

    def __init__(self, speed: float, duration: float) -> None:
        self.speed = speed
        self._duration = duration

    @property
    def start_time(self) -> float:
        return 0.0

    @property
    def duration(self) -> float:
        return self._duration

    def sample(self, t: float) -> ReferenceSample:
        t = min(max(t, 0.0), self._duration)
        # (amplitude, angular frequency) of x, z and yaw about -STANDOFF, 8 m and 0
        weave = ((0.3, 0.21), (1.0, 0.13), (0.15, 0.17))
        (ax, wx), (az, wz), (ay, wy) = weave
        position = np.array(
            [-STANDOFF + ax * math.sin(wx * t), self.speed * t, 8.0 + az * math.sin(wz * t), ay * math.sin(wy * t)]
        )
        velocity = np.array(
            [ax * wx * math.cos(wx * t), self.speed, az * wz * math.cos(wz * t), ay * wy * math.cos(wy * t)]
        )
        acceleration = np.array(
            [-ax * wx * wx * math.sin(wx * t), 0.0, -az * wz * wz * math.sin(wz * t), -ay * wy * wy * math.sin(wy * t)]
        )
        return ReferenceSample(t=t, position=position, velocity=velocity, acceleration=acceleration)


def wall_scenario(length: float, dvl: bool) -> ScenarioConfig:
    """The harbour-wall scenario on the benchmark's wall, ``sensing: stereo``, a perturbed vehicle."""
    from importlib.resources import files

    base = load_scenario(str(files("merrow.launch_configs") / "scenarios" / "harbour_wall.yaml"))
    sensors = replace(base.sensors, sensing="stereo", dvl=base.sensors.dvl if dvl else None)
    return replace(
        base,
        water=replace(base.water, depth=WATER_DEPTH),
        bounds=wall_bounds(length),
        structures=(wall(length),),
        initial_pose=PoseSettings(position=(-STANDOFF, 0.0, 8.0), rpy_deg=(0.0, 0.0, 0.0)),
        sensors=sensors,
        truth=replace(base.truth, mismatch="perturbed"),
    )


def run_ekf(scene: Scene, distance: float, speed: float, dvl: bool, seed: int) -> dict[str, float]:
    """The closed loop along the wall with stereo sensing; the EKF's drift over the distance flown."""
    sc = wall_scenario(distance + 40.0, dvl)
    model = VehicleModel(sc.vehicle, sc.water.density)  # the file: the simulator flies its own truth
    weave = WallWeave(speed, distance / speed)
    mpc = MPCController(model, sc.vehicle.mpc, trajectory=weave)
    ekf = ekf_at_start(sc.initial_pose.pose, model, estimator_settings(sc))
    sim = Simulator(sc, mpc, ekf, seed=seed, settings=SimulatorSettings(controller_rate=1.0 / sc.vehicle.mpc.dt))
    sim.setup(scene)
    travelled = 0.0
    previous = sim.state.eta[:3].copy()
    for _ in range(int(round(weave.duration / sim.dt))):
        r = sim.step(weave)
        travelled += float(np.linalg.norm(r.eta[:3] - previous))
        previous = r.eta[:3].copy()
    error = float(np.linalg.norm(ekf.estimate(sim.t).eta[:3] - sim.state.eta[:3]))
    pairs = sim.log.visual_odometry.size
    fused = ekf.status.accepted.get("visual_odometry", 0)
    return {
        "drift_fraction": error / travelled,
        "final_error_m": error,
        "distance_m": travelled,
        "fused": fused / max(1, pairs),
    }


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
    ekf = run_ekf(scene, distance, args.speed, dvl=False, seed=args.seed)
    ekf_dvl = run_ekf(scene, distance, args.speed, dvl=True, seed=args.seed)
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
                "ekf_drift_fraction_stereo_vo": ekf["drift_fraction"],
                "ekf_final_error_m_stereo_vo": ekf["final_error_m"],
                "ekf_distance_m_stereo_vo": ekf["distance_m"],
                "ekf_vo_fused_fraction_stereo_vo": ekf["fused"],
                "ekf_drift_fraction_stereo_vo_dvl": ekf_dvl["drift_fraction"],
                "ekf_final_error_m_stereo_vo_dvl": ekf_dvl["final_error_m"],
                "benchmark_wall_s": time.perf_counter() - started,
                "source": source_revision().as_dict(),
                "command": " ".join(["python", *sys.argv]),
            }
        )
    )


if __name__ == "__main__":
    main()
