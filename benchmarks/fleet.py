"""Fleet benchmark on the gravity-base scenario: 1, 2 and 3 vehicles, and the console rate.

Prints one JSON object: time to 90 % and 95 % surface coverage for 1, 2 and 3 vehicles
(null where a level is not reached within the time limit), collisions (structure and
vehicle-vehicle), the smallest gap between two vehicles and the separation margin, and
the console's update rate (snapshots drawn per wall second while a two-vehicle mission
runs paced to real time with the full map shown; no browser attached).

Usage: python benchmarks/fleet.py [--time-limit S]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
import time

from merrow.config import FleetConfig, FleetVehicleConfig, PoseConfig, default_mission_path, load_mission
from merrow.fleet import FleetRunner

# Start poses around the foundation (slab radius 8 m, shaft 2.5 m), 32 m deep, facing it.
STARTS = [((-8.0, 0.0, 32.0), 0.0), ((8.0, 0.0, 32.0), 180.0), ((0.0, 8.0, 32.0), -90.0)]
SEPARATION_MARGIN = 1.0


def mission(vehicles: int, time_limit: float):
    config = load_mission(default_mission_path())
    fleet = FleetConfig(
        vehicles=[FleetVehicleConfig(name=f"rov{i + 1}", initial_pose=PoseConfig(position=p, rpy_deg=(0.0, 0.0, yaw))) for i, (p, yaw) in enumerate(STARTS[:vehicles])],
        shared_map=True,
        separation_margin=SEPARATION_MARGIN,
    )
    return config.model_copy(update={"fleet": fleet, "time_limit": time_limit})


def console_rate(seconds: float) -> dict[str, float | None]:
    """Snapshots drawn per wall second while a two-vehicle mission runs paced to real
    time with the console (full map shown, no browser attached), and the draw time."""
    from merrow.console import OperatorConsole
    from merrow.fleet import run_live
    from merrow.planner.operators import QueueOperator

    config = mission(2, 10_000.0)
    operators = {f"rov{i + 1}": QueueOperator(f"rov{i + 1}") for i in range(2)}
    runner = FleetRunner(config, operators)
    runner.setup()
    # viser prints its banner on stdout, which must carry only the JSON result.
    with contextlib.redirect_stdout(sys.stderr), OperatorConsole(operators, port=0) as console:
        started = time.perf_counter()
        t0 = runner.t
        run_live(runner, console, speed=1.0, should_stop=lambda: time.perf_counter() - started >= seconds)
        elapsed = time.perf_counter() - started
        frames = console.frames_rendered
        render = sorted(console.render_seconds)
    return {
        "console_update_hz": frames / elapsed if elapsed > 0 else None,
        "console_render_ms_median": 1e3 * render[len(render) // 2] if render else None,
        "console_run_realtime_factor": (runner.t - t0) / elapsed if elapsed > 0 else None,
        "console_occupied_voxels": float(len(runner.snapshot().occupied)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--time-limit", type=float, default=60.0, help="simulated seconds per mission (60 keeps the run near 3 min; the coverage levels need 1000 or more)")
    parser.add_argument("--console-seconds", type=float, default=20.0, help="wall seconds of the console rate measurement")
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    t90, t95, coverage, wall, collisions, contacts = {}, {}, {}, {}, 0, 0
    min_separation = None
    for n in (1, 2, 3):
        runner = FleetRunner(mission(n, args.time_limit))
        metrics = runner.run()
        key = str(n)
        t90[key], t95[key] = metrics["time_to_90_s"], metrics["time_to_95_s"]
        coverage[key] = round(metrics["coverage_final"], 4)
        wall[key] = round(metrics["wall_time_s"], 1)
        collisions += metrics["collisions"]  # structure contacts and vehicle-vehicle contacts
        contacts += metrics["vehicle_contacts"]
        # Progress on stderr (stdout carries only the final JSON object).
        print(json.dumps({"vehicles": n, "time_to_90_s": t90[key], "time_to_95_s": t95[key], "coverage_final": coverage[key], "wall_time_s": wall[key], "collisions": metrics["collisions"], "min_separation_m": metrics["min_separation_m"]}), file=sys.stderr, flush=True)
        if metrics["min_separation_m"] is not None:
            min_separation = metrics["min_separation_m"] if min_separation is None else min(min_separation, metrics["min_separation_m"])
    result = {
        "scenario": "gravity_base",
        "time_limit_s": args.time_limit,
        "time_to_95_s_by_vehicles": t95,
        "time_to_90_s_by_vehicles": t90,
        "coverage_final_by_vehicles": coverage,
        "wall_time_s_by_vehicles": wall,
        "collisions": collisions,
        "vehicle_contacts": contacts,
        "min_separation_m": min_separation,
        "separation_margin_m": SEPARATION_MARGIN,
        **console_rate(args.console_seconds),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
