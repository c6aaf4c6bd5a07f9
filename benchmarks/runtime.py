"""Timing of the vehicle runtime in real time with the autonomy running, and the failsafe drills.

A real-time software-in-the-loop run of the shipped ``sim_gravity_base`` runtime (the
simulated vehicle paced in its own process, the control loop with EKF and MPC in the main
process, the autonomy's map insertion and planning in a third) for ``--duration``
seconds; then every failsafe drill of :mod:`merrow.vehicle.drills` on the simulator's
clock. Prints one JSON object: ``control_rate_hz`` (achieved) and
``control_rate_hz_configured``, ``control_period_jitter_ms_p99``, ``deadline_overruns``,
``sensor_to_command_latency_ms_p99`` (the newest IMU/pressure/VO stamp used to the
command sent), ``failsafes_tested`` and ``failsafes_passed``; with ``--inline SECONDS``
also the same figures with the autonomy inline in the control process (the
architecture this replaces). The load average is printed: other processes on a shared
machine compete for the two cores.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import tempfile
import time
from typing import Any

from merrow.config import load_runtime
from merrow.control.vehicle_model import VehicleModel
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.vehicle.drills import DRILLS, run_drill
from merrow.vehicle_run import run_vehicle
from merrow.wiring import make_controller

RUNTIME = LAUNCH_CONFIGS_DIR / "runtimes" / "sim_gravity_base.yaml"
_KEYS = (
    "control_rate_hz",
    "control_rate_hz_configured",
    "control_period_jitter_ms_p99",
    "deadline_overruns",
    "sensor_to_command_latency_ms_p99",
)


def realtime_run(duration: float, processes: bool) -> dict[str, Any]:
    """A real-time run of the shipped runtime; its timing figures."""
    config = load_runtime(RUNTIME, [f"duration={duration!r}", f"loops.processes={str(processes).lower()}"])
    with tempfile.TemporaryDirectory() as out:
        metrics = run_vehicle(config, out)
    figures = {key: metrics[key] for key in _KEYS}
    control = metrics["control"]
    figures.update(
        {
            "control_ticks": control["ticks"],
            "control_skipped_periods": control["skipped_periods"],
            "control_period_jitter_ms_max": control["period_jitter_ms_max"],
            "control_work_ms_p99": control["work_ms_p99"],
            "sensor_to_command_latency_ms_p50": metrics["sensor_to_command_latency_ms_p50"],
            "suggestion_cycles": metrics["autonomy"].get("suggestion_cycles"),
            "suggestion_cycle_ms_median": metrics["autonomy"].get("suggestion_cycle_ms_median"),
            "goals": metrics["autonomy"].get("goals"),
            "frames_inserted_offered": metrics["autonomy"].get("frames_offered"),
            "coverage_final": metrics["coverage_final"],
            "failsafe_events": metrics["failsafe_events"],
            "scheduling": metrics["events"][0]["detail"].rsplit(", ", 1)[-1],
        }
    )
    return figures


def drills() -> tuple[int, int, dict[str, str]]:
    """Run every failsafe drill; (tested, passed, problems by drill)."""
    mission = load_runtime(RUNTIME).mission
    scenario = mission.scenario
    model = VehicleModel(scenario.vehicle, scenario.water.density)
    passed, problems = 0, {}
    for drill in DRILLS:
        outcome = run_drill(
            drill, scenario, lambda name: make_controller(name, scenario, model), estimator=scenario.vehicle.estimator
        )
        if outcome.problem is None:
            passed += 1
        else:
            problems[drill.name] = outcome.problem
    return len(DRILLS), passed, problems


def main() -> None:
    """Parse the arguments, measure, print one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=180.0, help="Seconds of the real-time run.")
    parser.add_argument("--inline", type=float, default=0.0, help="Seconds of a comparison run, autonomy inline.")
    parser.add_argument("--no-drills", action="store_true", help="Skip the failsafe drills.")
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    load_before = os.getloadavg()[0]
    started = time.perf_counter()
    result: dict[str, Any] = {"duration_s": args.duration, **realtime_run(args.duration, processes=True)}
    if args.inline > 0:
        inline = realtime_run(args.inline, processes=False)
        result["inline_autonomy"] = {"duration_s": args.inline, **inline}
    if not args.no_drills:
        tested, passed, problems = drills()
        result.update({"failsafes_tested": tested, "failsafes_passed": passed, "failsafe_problems": problems})
    result["load_average_1min_before_after"] = [load_before, os.getloadavg()[0]]
    result["cpus"] = os.cpu_count()
    result["wall_s"] = time.perf_counter() - started
    print(json.dumps(result))


if __name__ == "__main__":
    main()
