"""Real-time factor of the simulator on the default scenario.

Vehicle dynamics (RK4 at the scenario's dt) plus every sensor at its configured rate
(IMU 100 Hz, pressure 10 Hz, visual odometry 5 Hz, depth camera 160x120 at 5 Hz),
contact checks at 20 Hz and the PD controller at 20 Hz following the default orbit
(the `merrow sim` default reference); no autonomy. Prints one JSON object;
``realtime_factor`` (simulated over wall-clock time) is the headline (target >= 50).

``realtime_factor_cpu`` divides by the process's CPU time instead, close to what the
wall-clock figure is on an idle machine; the load average is printed because other
processes on a shared machine lower the wall-clock figure. Three variants, each with
one part switched off, show where the time goes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

from merrow.config import default_scenario_path, load_scenario
from merrow.control.pd import PdController
from merrow.sim.references import default_orbit
from merrow.sim.simulator import Simulator, SimulatorSettings


def measure(
    duration: float, controller: bool = True, depth_camera: bool = True, contact: bool = True
) -> dict[str, float]:
    """Run the default scenario for ``duration`` simulated seconds and time it."""
    scenario = load_scenario(default_scenario_path())
    simulator = Simulator(scenario, settings=SimulatorSettings(depth_camera=depth_camera, contact=contact))
    if controller:
        simulator.controller = PdController(simulator.model)
    simulator.setup()
    start, cpu_start = time.perf_counter(), time.process_time()
    log = simulator.run(duration, default_orbit(scenario))
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu_start
    valid = log.depth["valid_fraction"]
    return {
        "realtime_factor": duration / wall,
        "realtime_factor_cpu": duration / cpu,
        "step_us": 1e6 * wall / log.states.size,
        "depth_frames": int(log.depth.size),
        "imu_samples": int(log.imu.size),
        "mean_valid_pixel_fraction": float(valid.mean()) if valid.size else 0.0,
    }


def main() -> None:
    """Measure and print the JSON object."""
    parser = argparse.ArgumentParser(description="Real-time factor of the simulator on the default scenario.")
    parser.add_argument("--duration", type=float, default=120.0, help="simulated seconds per measurement")
    args = parser.parse_args()
    load_before = os.getloadavg()[0]
    headline = measure(args.duration)
    no_controller = measure(args.duration, controller=False)
    no_camera = measure(args.duration, depth_camera=False)
    no_contact = measure(args.duration, contact=False)
    print(
        json.dumps(
            {
                "benchmark": "sim_speed",
                "scenario": "gravity_base (default)",
                "simulated_s": args.duration,
                "realtime_factor": headline["realtime_factor"],
                "realtime_factor_cpu": headline["realtime_factor_cpu"],
                "target_realtime_factor": 50.0,
                "step_us": headline["step_us"],
                "depth_frames": headline["depth_frames"],
                "imu_samples": headline["imu_samples"],
                "mean_valid_pixel_fraction": headline["mean_valid_pixel_fraction"],
                "realtime_factor_cpu_without_controller": no_controller["realtime_factor_cpu"],
                "realtime_factor_cpu_without_depth_camera": no_camera["realtime_factor_cpu"],
                "realtime_factor_cpu_without_contact": no_contact["realtime_factor_cpu"],
                "load_average_1min_before": load_before,
                "load_average_1min_after": os.getloadavg()[0],
                "cpu_count": os.cpu_count(),
                "machine": platform.machine(),
                "python": platform.python_version(),
            }
        )
    )


if __name__ == "__main__":
    main()
