"""The ArduSub adapter against ArduPilot's ArduSub SITL: streams, GUIDED tracking, failsafe, reconnect.

Starts its own ArduSub SITL (``../shared/ardusub``, instance ``--instance``, real time),
connects the adapter over TCP and measures:

* ``message_rates_hz``: the sensor streams merrow converts, requested vs received over
  5 s (``requested`` / ``received``).
* ``sitl_guided_tracking_rms_m``: a 20 m ruckig reference (three legs at 2 m depth,
  0.5 m/s) flown through GUIDED ``SET_POSITION_TARGET_LOCAL_NED`` targets at 10 Hz
  (position + velocity + yaw) while the navigation source is fed to ArduSub's EKF3 as
  external navigation (``VISION_POSITION_ESTIMATE`` + ``VISION_SPEED_ESTIMATE`` at
  20 Hz), GPS off. RMS of ArduSub's ``LOCAL_POSITION_NED`` minus the reference at the
  message's time; ``sitl_guided_tracking_truth_rms_m`` uses SITL's true position.
  ``--navigation ekf`` (default) feeds merrow's EKF on ArduSub's IMU / attitude /
  pressure streams, aided by a position fix (0.05 m) and a DVL (0.02 m/s) made from
  SITL's truth with seeded noise because SITL simulates neither; ``navigation_error_rms_m``
  is that estimate's error. ``--navigation truth`` feeds SITL's truth directly.
* ``sitl_failsafe_heartbeat_ok``: armed in MANUAL, no heartbeats for 7 s (the runtime
  "hangs"): ArduSub's GCS failsafe disarms.
* ``sitl_reconnect_ok``: a closed link reconnects, and after an autopilot reboot the
  adapter reopens the TCP link itself and the streams come back
  (``heartbeat_after_reboot_s``, ``imu_after_reboot_s``: from the reboot command).
* ``sitl_mission_coverage``, ``sitl_mission_collisions``: the runtime config
  ``--runtime`` (default ``sim_gravity_base``) flown for ``--mission-seconds`` (wall
  clock) with ArduSub SITL (instance ``--json-instance``) on merrow's simulator as its
  JSON physics (:func:`merrow.sitl_mission.run_sitl_mission`): the runtime's wrench
  through MANUAL_CONTROL in STABILIZE, the controller ``--mission-controller``, the
  EKF on ``--mission-sensors`` (ArduSub's IMU / ATTITUDE / pressure, or the
  simulator's), visual odometry and depth frames from the simulator; coverage and
  collisions measured by the simulator. ``sitl_mission`` holds the details (failsafes,
  estimator gating, ArduSub's yaw error). ``--mission-only`` skips the rest.

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections import Counter
from dataclasses import replace

import numpy as np

from merrow.config import default_mission_path, load_mission, load_runtime
from merrow.control.trajectory import MotionLimits, RuckigTrajectory
from merrow.control.vehicle_model import VehicleModel
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.sitl_mission import run_sitl_mission
from merrow.vehicle.ardusub import ArduSubVehicle
from merrow.vehicle.ardusub_settings import EXTERNAL_NAVIGATION_PARAMETERS, ArduSubSettings
from merrow.vehicle.sitl import HOME, ArduSubSitl, EkfNavigation, TruthNavigation, fly_reference, truth_state


def _run(v: ArduSubVehicle, seconds: float, navigation: TruthNavigation | None = None) -> list[object]:
    out: list[object] = []
    end = time.monotonic() + seconds
    while (now := time.monotonic()) < end:
        messages = v.poll(now)
        out.extend(messages)
        if navigation is not None and (estimate := navigation.step(now, messages)) is not None:
            v.send_navigation(estimate)
        time.sleep(0.002)
    return out


def _truth(v: ArduSubVehicle) -> np.ndarray:
    latest = v.latest("SIM_STATE")
    assert latest is not None
    return truth_state(latest[0], latest[1]).eta


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instance", type=int, default=12)
    parser.add_argument("--navigation", choices=("ekf", "truth"), default="ekf")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json-instance", type=int, default=20)
    parser.add_argument("--runtime", default=str(LAUNCH_CONFIGS_DIR / "runtimes" / "sim_gravity_base.yaml"))
    parser.add_argument("--mission-seconds", type=float, default=90.0)
    parser.add_argument("--mission-controller", choices=("mpc", "pd"), default="pd")
    parser.add_argument("--mission-sensors", choices=("autopilot", "simulator"), default="autopilot")
    parser.add_argument("--mission-only", action="store_true")
    args = parser.parse_args()
    if args.mission_only:
        print(json.dumps(_mission(args)))
        return
    settings = ArduSubSettings(
        pressure_message="SCALED_PRESSURE",  # SITL's water-pressure sensor is baro 1
        extra_message_rates=(("SIM_STATE", 20.0),),
        command_timeout_s=3.0,
    )
    result: dict[str, object] = {"navigation_source": args.navigation}
    with ArduSubSitl(args.instance) as sitl:
        settings = ArduSubSettings(**{**settings.__dict__, "connection": sitl.connection})
        v = ArduSubVehicle(settings)
        if not v.wait_connected(20.0):
            raise RuntimeError(f"no heartbeat from SITL: {sitl.log_tail()}")
        _run(v, 1.0)
        messages = _run(v, 5.0)
        kinds = Counter(type(m).__name__ for m in messages)
        result["message_rates_hz"] = {
            "imu": {"requested": settings.imu_rate_hz, "received": kinds["ImuSample"] / 5.0},
            "attitude": {"requested": settings.attitude_rate_hz, "received": kinds["AttitudeSample"] / 5.0},
            "pressure": {"requested": settings.pressure_rate_hz, "received": kinds["PressureDepthSample"] / 5.0},
        }

        for name, value in EXTERNAL_NAVIGATION_PARAMETERS:
            if not v.set_parameter(name, value):
                raise RuntimeError(f"ArduSub did not take {name}={value}")
        v.reboot()
        if not v.wait_connected(30.0):
            raise RuntimeError("no heartbeat after the reboot")
        _run(v, 1.0)
        truth_nav = TruthNavigation(v)
        end = time.monotonic() + 30.0
        while not v.arm(True):
            if time.monotonic() > end:
                raise RuntimeError(f"arming refused: {v.statustexts[-5:]}")
            _run(v, 1.0)
        v.set_origin(*HOME)
        started = time.monotonic()
        while not v.set_mode("GUIDED"):
            if time.monotonic() - started > 30.0:
                raise RuntimeError(f"GUIDED refused: {v.statustexts[-5:]}")
            _run(v, 0.5, truth_nav)
        result["guided_accepted_after_s"] = round(time.monotonic() - started, 2)

        _run(v, 1.0, truth_nav)
        start = _truth(v)
        navigation: TruthNavigation | EkfNavigation = truth_nav
        if args.navigation == "ekf":
            config = load_mission(default_mission_path())
            model = VehicleModel(config.scenario.vehicle, config.scenario.water.density)
            latest = v.latest("SIM_STATE")
            assert latest is not None
            navigation = EkfNavigation(v, model, truth_state(latest[0], latest[1]), seed=args.seed)
            _run(v, 3.0, navigation)  # type: ignore[arg-type]
            start = _truth(v)
        legs = np.array([[8.0, 0.0], [8.0, 6.0], [2.0, 6.0]])
        waypoints = [[*start[:3], start[5]]] + [[start[0] + n, start[1] + e, 2.0, start[5]] for n, e in legs]
        path = np.asarray(waypoints)[:, :3]
        limits = MotionLimits(
            velocity=np.array([0.5, 0.5, 0.3, 0.3]), acceleration=np.array([0.3, 0.3, 0.2, 0.3]), jerk=np.ones(4)
        )
        trajectory = RuckigTrajectory.from_waypoints(np.asarray(waypoints), limits, start_time=time.monotonic() + 0.5)
        tracking = fly_reference(v, trajectory, navigation, setpoint_rate_hz=10.0)
        result.update(
            {
                "reference_length_m": round(float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))), 2),
                "reference_duration_s": round(trajectory.duration, 2),
                "sitl_guided_tracking_rms_m": round(tracking.rms, 4),
                "sitl_guided_tracking_max_m": round(max(tracking.errors), 4),
                "sitl_guided_tracking_truth_rms_m": round(tracking.truth_rms, 4),
                "navigation_rate_hz": round(tracking.navigation_sent / tracking.duration, 2),
                "setpoint_rate_hz": round(tracking.setpoints_sent / tracking.duration, 2),
                "local_position_rate_hz": round(len(tracking.errors) / tracking.duration, 2),
            }
        )
        if isinstance(navigation, EkfNavigation):
            result["navigation_error_rms_m"] = round(float(np.sqrt(np.mean(np.square(navigation.errors)))), 4)

        ok = v.set_mode("MANUAL") and v.arm(True)
        stopped = time.monotonic()
        time.sleep(7.0)
        _run(v, 1.5)
        texts = [text for t, text in v.statustexts if t >= stopped]
        result["sitl_failsafe_heartbeat_ok"] = bool(ok and not v.status(time.monotonic()).armed)
        result["failsafe_texts"] = texts

        v.close()
        t0 = time.monotonic()
        v = ArduSubVehicle(settings)
        closed_ok = v.wait_connected(10.0)
        result["reconnect_after_close_s"] = round(time.monotonic() - t0, 3)
        t0 = time.monotonic()
        rebooted = v.reboot() and v.wait_connected(30.0)
        result["heartbeat_after_reboot_s"] = round(time.monotonic() - t0, 3)
        streaming = False
        while not streaming and time.monotonic() - t0 < 20.0:
            streaming = any(type(m).__name__ == "ImuSample" for m in _run(v, 0.1))
        result["imu_after_reboot_s"] = round(time.monotonic() - t0, 3)
        result["sitl_reconnect_ok"] = bool(closed_ok and rebooted and streaming)
        v.close()
    result.update(_mission(args))
    print(json.dumps(result))


def _mission(args: argparse.Namespace) -> dict[str, object]:
    """The short mission with ArduSub in the loop (SITL's JSON physics)."""
    config = load_runtime(args.runtime)
    config = replace(config, loops=replace(config.loops, controller=args.mission_controller))
    with tempfile.TemporaryDirectory(prefix="merrow-sitl-mission-") as out:
        m = run_sitl_mission(
            config, out, instance=args.json_instance, duration=args.mission_seconds, sensors=args.mission_sensors
        )
    failsafes = sorted({e["what"].split(" ", 1)[1] for e in m["events"] if e["what"].startswith("trigger ")})
    frames = m["truth"].get("frames")
    return {
        "sitl_mission_coverage": m["coverage_final"],
        "sitl_mission_collisions": m["collisions"],
        "sitl_mission": {
            "runtime": m["runtime"],
            "seconds": round(float(m["duration_s"]), 2),
            "controller": m["controller"],
            "sensors": m["sensors"],
            "path_length_m": m["truth"]["path_length_m"],
            "min_clearance_m": m["truth"]["min_clearance_m"],
            "control_rate_hz": m["control_rate_hz"],
            "deadline_overruns": m["deadline_overruns"],
            "failsafes_triggered": failsafes,
            "failsafe_action_at_end": m["failsafe_action"],
            "estimator_gated": m["estimator_gated"],
            "ardusub_yaw_error_rms_deg": m["ardusub_yaw_error_rms_deg"],
            "boot_and_arm_s": m["boot_and_arm_s"],
            "physics_frames": frames,
            # lock-step at 400 Hz: below it, this machine kept SITL's clock behind real time
            "physics_rate_hz": round(frames / float(m["duration_s"]), 1) if frames else None,
            "autopilot_mode_at_end": m["autopilot"]["mode"],
        },
    }


if __name__ == "__main__":
    main()
