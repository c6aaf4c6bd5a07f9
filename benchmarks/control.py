"""Control and estimation figures: MPC solve time, tracking in current, EKF cost and drift.

Closed loop in the simulator (6-DOF vehicle, IMU + stereo VO + pressure, no depth
rendering): the EKF estimates pose, velocity and the water current, the MPC tracks an
8 m circle around the monopile at 0.3 m/s (reference heading: facing the pile) from
that estimate, in a 0.5 m/s current.

Facing the pile all the way round is beyond the BlueROV2 Heavy's thrust in 0.5 m/s:
where the circle runs with the current the vehicle moves 0.8 m/s sideways through the
water, which takes about 140 N of sway against the 99 N its thrusters give. The main
keys therefore use position-priority weights (yaw weight 0.5 instead of 50), with
which the MPC turns the vehicle's strong surge axis into the flow on that part of the
circle; ``max_yaw_error_rad_current_estimated`` says how far it turned, and the
``facing_weights_*`` keys show the default weights being swept off. The ``feasible_*``
keys repeat the figures with the default weights in a 0.3 m/s current, which the
vehicle holds facing the pile; that long run (200 m) also gives the drift.

* ``tracking_rms_m_current_estimated``: RMS of the true position minus the reference
  over the run (after a settling time), MPC fed the EKF's current estimate; it
  includes the navigation drift.
* ``control_rms_m_current_estimated``: RMS of the EKF's position minus the reference,
  the error of the controller itself on the state it is given.
* ``*_current_ignored``: the same run with the MPC told no current (the EKF still runs).
* ``ekf_drift_fraction``: EKF position error at the end of the long run (0.3 m/s
  current) divided by the distance travelled (about 200 m unless ``--quick``).
* ``current_estimate_error_mps``: norm of the current estimate error, mean over the last
  60 s of the long run; ``current_nees``: the error's mean normalised estimation error
  squared over the same window, against the EKF's own current covariance (3 when the
  covariance is consistent, far above when the filter is overconfident).
* ``mpc_solve_ms_*``: CasADi's own timing of each RTI solve (linearisation + QP) in the
  long run, the first solve excluded.
* ``ekf_predict_us`` / ``ekf_update_us``: median wall time per IMU message without the
  model update, and per VO message (gating, update, re-cloning), replaying recorded
  messages (``*_mean``: the means, which carry the machine's hiccups); the model update
  and pressure update times are reported too.

The runs above fly the vehicle file exactly (``truth.mismatch: none``) without a DVL, so
the stack meets its own model. The ``*_mismatch`` keys repeat a run with the scenario's
perturbed truth (:mod:`merrow.sim.truth`: damping, added mass, buoyancy, thruster lag,
deadband and gains drawn apart from the file; the MPC and the EKF keep the file):

* ``tracking_rms_m_mismatch``: the circle of ``tracking_rms_m_current_estimated``
  (0.5 m/s current, position-priority weights), mismatch on.
* ``feasible_tracking_rms_m_mismatch``, ``ekf_drift_fraction_mismatch``,
  ``current_estimate_error_mps_mismatch``: one revolution of the feasible circle
  (0.3 m/s, default weights), mismatch on; the drift is over that revolution (about
  50 m), not the long run.
  ``current_nees_mismatch``: the NEES of that current estimate.
* ``*_mismatch_dvl``: the same with the scenario's DVL fused.
* ``truth_mismatch``: the drawn truth of those runs.

Prints one JSON object. ``--quick`` shortens the runs (for a smoke test).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace

import numpy as np

from merrow.config import ScenarioConfig, load_scenario
from merrow.control.mpc import MPCController, MPCSettings
from merrow.control.vehicle_model import VehicleModel
from merrow.estimation.ekf import NavigationEkf, ekf_at_start
from merrow.estimation.state import CURRENT as CURRENT_STATE
from merrow.frames import wrap_angle
from merrow.sim.references import Orbit
from merrow.sim.simulator import Simulator, SimulatorSettings
from merrow.types import ImuSample, PressureDepthSample, VisualOdometrySample

RADIUS = 8.0
SPEED = 0.3
DEPTH = 20.0
CURRENT = (0.5, 0.0, 0.0)
FEASIBLE_CURRENT = (0.3, 0.0, 0.0)
SETTLE = 30.0


def scenario(
    current_ned: tuple[float, float, float] = CURRENT, mismatch: bool = False, dvl: bool = False
) -> ScenarioConfig:
    """The monopile circle's scenario; the vehicle file exactly and no DVL unless asked."""
    base = load_scenario(_scenario_path())
    current = replace(base.current, velocity=current_ned)
    start = replace(base.initial_pose, position=(-RADIUS, 0.0, DEPTH), rpy_deg=(0.0, 0.0, 0.0))
    truth = replace(base.truth, mismatch="perturbed" if mismatch else "none")
    sensors = base.sensors if dvl else replace(base.sensors, dvl=None)
    return replace(base, current=current, initial_pose=start, truth=truth, sensors=sensors)


def _scenario_path() -> str:
    from importlib.resources import files

    return str(files("merrow.launch_configs") / "scenarios" / "monopile.yaml")


POSITION_PRIORITY = MPCSettings(position_weight=(200.0, 200.0, 200.0, 0.5), velocity_weight=(10.0, 10.0, 10.0, 0.2))
"""Weights that let the heading go where the thrust is needed (surge is the strongest axis)."""


def closed_loop(
    sc: ScenarioConfig, duration: float, compensate: bool, record: bool = False, base: MPCSettings | None = None
) -> dict[str, object]:
    model = VehicleModel(sc.vehicle, sc.water.density)  # the file: the simulator flies its own truth
    orbit = Orbit(
        [0.0, 0.0],
        RADIUS,
        DEPTH,
        SPEED,
        start_angle=math.pi,
        revolutions=duration * SPEED / (2 * math.pi * RADIUS) + 1.0,
    )
    settings = replace(base or sc.vehicle.mpc, compensate_current=compensate)
    mpc = MPCController(model, settings, trajectory=orbit)
    ekf = ekf_at_start(sc.initial_pose.pose, model, sc.vehicle.estimator)
    sim = Simulator(
        sc,
        mpc,
        ekf,
        seed=7,
        settings=SimulatorSettings(controller_rate=1.0 / settings.dt, depth_camera=False, scene=False, contact=False),
    )
    sim.setup()
    messages: list[object] = []
    taus: list[tuple[float, np.ndarray]] = []
    track, control, current_err, current_nees, yaw_err = [], [], [], [], []
    distance = 0.0
    previous = None
    n = int(round(duration / sim.dt))
    for _ in range(n):
        r = sim.step(orbit)
        if record and r.t < 60.0:
            messages.extend(r.messages)
            taus.append((r.t, model.thruster_matrix @ r.thrust))
        if previous is not None:
            distance += float(np.linalg.norm(r.eta[:3] - previous))
        previous = r.eta[:3].copy()
        if r.t >= SETTLE:
            ref = orbit.sample(r.t).position[:3]
            track.append(np.linalg.norm(r.eta[:3] - ref))
            control.append(np.linalg.norm(r.estimate.eta[:3] - ref))
            yaw_err.append(abs(float(wrap_angle(r.eta[5] - orbit.sample(r.t).position[3]))))
        if r.t >= duration - 60.0:
            error = ekf.estimate(r.t).current_ned - r.current
            current_err.append(np.linalg.norm(error))
            current_nees.append(float(error @ np.linalg.solve(ekf.P[CURRENT_STATE, CURRENT_STATE], error)))
    final = sim.state
    est = ekf.estimate(sim.t)
    times = np.array(list(mpc.status.solve_times)[1:]) * 1e3
    return {
        "tracking_rms": float(np.sqrt(np.mean(np.square(track)))),
        "control_rms": float(np.sqrt(np.mean(np.square(control)))),
        "max_yaw_error": float(np.max(yaw_err)),
        "distance": distance,
        "drift": float(np.linalg.norm(est.eta[:3] - final.eta[:3])),
        "current_error": float(np.mean(current_err)),
        "current_nees": float(np.mean(current_nees)),
        "solve_ms": times,
        "mpc_status": mpc.status,
        "ekf_status": ekf.status,
        "messages": messages,
        "taus": taus,
        "model": model,
        "truth": sim.truth.summary(),
    }


def ekf_timing(
    sc: ScenarioConfig, model: VehicleModel, messages: list[object], taus: list[tuple[float, np.ndarray]]
) -> dict[str, float]:
    out: dict[str, float] = {}
    for use_model in (False, True):
        ekf = NavigationEkf(
            model,
            replace(sc.vehicle.estimator, use_model=use_model),
            initial_eta=ekf_at_start(sc.initial_pose.pose, model).x[:6],
        )
        costs: dict[str, list[float]] = {"imu": [], "vo": [], "pressure": []}
        tau_iter = iter(taus)
        pending = next(tau_iter, None)
        for m in messages:
            while pending is not None and pending[0] < m.t - 1e-9:  # type: ignore[attr-defined]
                ekf.control_input(*pending)
                pending = next(tau_iter, None)
            kind = (
                "imu"
                if isinstance(m, ImuSample)
                else "vo"
                if isinstance(m, VisualOdometrySample)
                else "pressure"
                if isinstance(m, PressureDepthSample)
                else None
            )
            t0 = time.perf_counter()
            ekf.process(m)  # type: ignore[arg-type]
            elapsed = time.perf_counter() - t0
            if kind is not None:
                costs[kind].append(elapsed)
        if use_model:
            out["ekf_predict_with_model_update_us_mean"] = 1e6 * float(np.mean(costs["imu"]))
        else:
            out["ekf_predict_us"] = 1e6 * float(np.median(costs["imu"]))
            out["ekf_predict_us_mean"] = 1e6 * float(np.mean(costs["imu"]))
            out["ekf_update_us"] = 1e6 * float(np.median(costs["vo"]))
            out["ekf_update_us_mean"] = 1e6 * float(np.mean(costs["vo"]))
            out["ekf_pressure_update_us"] = 1e6 * float(np.median(costs["pressure"]))
    # the model update alone, at its 20 Hz rate: the extra mean cost of the IMU samples that carry it
    out["ekf_model_update_us_mean"] = (out["ekf_predict_with_model_update_us_mean"] - out["ekf_predict_us_mean"]) * 5.0
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    args = parser.parse_args()
    long_duration = 120.0 if args.quick else 200.0 / SPEED + SETTLE
    revolution = 60.0 if args.quick else 2.0 * math.pi * RADIUS / SPEED + SETTLE
    wall = time.perf_counter()
    # the circle as specified: 0.5 m/s current
    spec = scenario(CURRENT)
    spec_estimated = closed_loop(spec, revolution, compensate=True, base=POSITION_PRIORITY)
    spec_ignored = closed_loop(spec, revolution, compensate=False, base=POSITION_PRIORITY)
    facing_estimated = closed_loop(spec, revolution, compensate=True)
    # the strongest current this vehicle can hold on that circle facing the pile (its sway
    # thrust, about 99 N, must beat the drag of 0.3 + current m/s sideways); the long run
    # (200 m) gives the drift, the current estimate and the solve times
    sc = scenario(FEASIBLE_CURRENT)
    estimated = closed_loop(sc, long_duration, compensate=True, record=True)
    ignored = closed_loop(sc, revolution, compensate=False)
    spec_mismatch = closed_loop(scenario(CURRENT, mismatch=True), revolution, compensate=True, base=POSITION_PRIORITY)
    feasible_mismatch = closed_loop(scenario(FEASIBLE_CURRENT, mismatch=True), revolution, compensate=True)
    feasible_mismatch_dvl = closed_loop(
        scenario(FEASIBLE_CURRENT, mismatch=True, dvl=True), revolution, compensate=True
    )
    timing = ekf_timing(sc, estimated["model"], estimated["messages"], estimated["taus"])  # type: ignore[arg-type]
    solve = estimated["solve_ms"]
    mpc_status = estimated["mpc_status"]
    ekf_status = estimated["ekf_status"]
    result = {
        "mpc_solve_ms_median": float(np.median(solve)),
        "mpc_solve_ms_p99": float(np.percentile(solve, 99)),
        "mpc_solve_ms_max": float(np.max(solve)),
        "mpc_solves_over_5ms_fraction": float(np.mean(solve > 5.0)),
        "tracking_rms_m_current_estimated": spec_estimated["tracking_rms"],
        "tracking_rms_m_current_ignored": spec_ignored["tracking_rms"],
        "control_rms_m_current_estimated": spec_estimated["control_rms"],
        "control_rms_m_current_ignored": spec_ignored["control_rms"],
        "max_yaw_error_rad_current_estimated": spec_estimated["max_yaw_error"],
        "tracking_rms_m_mismatch": spec_mismatch["tracking_rms"],
        "control_rms_m_mismatch": spec_mismatch["control_rms"],
        "feasible_tracking_rms_m_mismatch": feasible_mismatch["tracking_rms"],
        "feasible_control_rms_m_mismatch": feasible_mismatch["control_rms"],
        "ekf_drift_fraction_mismatch": feasible_mismatch["drift"] / feasible_mismatch["distance"],  # type: ignore[operator]
        "current_estimate_error_mps_mismatch": feasible_mismatch["current_error"],
        "current_nees_mismatch": feasible_mismatch["current_nees"],
        "feasible_tracking_rms_m_mismatch_dvl": feasible_mismatch_dvl["tracking_rms"],
        "ekf_drift_fraction_mismatch_dvl": feasible_mismatch_dvl["drift"] / feasible_mismatch_dvl["distance"],  # type: ignore[operator]
        "current_estimate_error_mps_mismatch_dvl": feasible_mismatch_dvl["current_error"],
        "current_nees_mismatch_dvl": feasible_mismatch_dvl["current_nees"],
        "truth_mismatch": feasible_mismatch["truth"],
        "facing_weights_tracking_rms_m_current_estimated": facing_estimated["tracking_rms"],
        "facing_weights_max_yaw_error_rad": facing_estimated["max_yaw_error"],
        "feasible_current_mps": FEASIBLE_CURRENT[0],
        "feasible_tracking_rms_m_current_estimated": estimated["tracking_rms"],
        "feasible_tracking_rms_m_current_ignored": ignored["tracking_rms"],
        "feasible_control_rms_m_current_estimated": estimated["control_rms"],
        "feasible_control_rms_m_current_ignored": ignored["control_rms"],
        **timing,
        "ekf_drift_fraction": estimated["drift"] / estimated["distance"],  # type: ignore[operator]
        "ekf_final_position_error_m": estimated["drift"],
        "distance_travelled_m": estimated["distance"],
        "current_estimate_error_mps": estimated["current_error"],
        "current_nees": estimated["current_nees"],
        "mpc_failures": mpc_status.failures,  # type: ignore[attr-defined]
        "mpc_inexact": mpc_status.inexact,  # type: ignore[attr-defined]
        "spec_mpc_failures": spec_estimated["mpc_status"].failures,  # type: ignore[attr-defined]
        "mpc_overruns": mpc_status.overruns,  # type: ignore[attr-defined]
        "ekf_vo_accepted": ekf_status.accepted.get("visual_odometry", 0),  # type: ignore[attr-defined]
        "ekf_vo_gated": ekf_status.gated.get("visual_odometry", 0),  # type: ignore[attr-defined]
        "settings": {
            "horizon": MPCSettings().horizon,
            "dt": MPCSettings().dt,
            "radius_m": RADIUS,
            "speed_mps": SPEED,
            "current_mps": list(CURRENT),
            "quick": args.quick,
        },
        "wall_time_s": time.perf_counter() - wall,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
