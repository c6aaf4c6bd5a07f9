"""Fleet benchmark on the gravity base or the monopile: 1, 2 and 3 vehicles, and the console rate.

One run measures, for fleets of 1, 2 and 3 vehicles (shared map, default mission
controller and estimator, MPC + EKF; the default mission's scenario replaced by
``--scenario``), the time to 90 % and 95 % surface coverage (null where a level is not
reached within the time limit). Each fleet runs until its mission ends, the time limit,
or ``--stop-at`` coverage (default 0.95: the figures asked for are known then, and the
rest would only cost wall time). ``--work-shares on`` divides the remaining frontier
among the vehicles (``fleet.work_shares``; off, the default, each vehicle is offered
viewpoints anywhere).

Keys: ``time_to_95_s_by_vehicles`` and ``time_to_90_s_by_vehicles`` ({"1", "2", "3"}),
``tail_s_by_vehicles`` (from 90 % to 95 %), ``ratio_3_to_1`` and ``ratio_2_to_1`` (time
to 95 % of three or two vehicles over one; null unless both reached it),
``collisions`` (structure and vehicle-vehicle contact episodes, all fleets),
``vehicle_contacts``, ``min_separation_m`` (smallest gap between two vehicles' true
boxes over all simulator steps of the multi-vehicle runs) and ``separation_margin_m``,
``realtime_factor_by_vehicles`` (simulated s per wall s of each fleet run),
``console_update_hz`` (snapshots drawn per wall second while a two-vehicle mission runs
paced to real time with the full map shown; no browser attached); ``source`` (the git
commit measured, and whether the checkout had local changes) and ``command``. With
``--out DIR`` each fleet size writes ``DIR/vehicles<n>/metrics.json`` and the resolved
mission beside it (``config.resolved.yaml``, whose header names the commit).

Usage: python benchmarks/fleet.py [--scenario gravity_base|monopile] [--work-shares on|off]
       [--time-limit S] [--stop-at FRACTION] [--sizes 1,2,3] [--out DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import sys
import time
from pathlib import Path

from merrow import __version__
from merrow.config import FleetConfig, FleetVehicleConfig, default_mission_path, load_mission, load_scenario
from merrow.config.overrides import write_resolved
from merrow.fleet import FleetRunner
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.planner.work_shares import WorkShareSettings
from merrow.provenance import source_revision
from merrow.sim.recording import atomic_write_text
from merrow.types import PoseSettings

# Start poses around each structure, facing it: the gravity base's slab (radius 8 m,
# shaft 2.5 m) at 32 m, the monopile (radius 3 m, scour protection 6 m) at 20 m.
STARTS = {
    "gravity_base": [((-8.0, 0.0, 32.0), 0.0), ((8.0, 0.0, 32.0), 180.0), ((0.0, 8.0, 32.0), -90.0)],
    "monopile": [((-10.0, 0.0, 20.0), 0.0), ((10.0, 0.0, 20.0), 180.0), ((0.0, 10.0, 20.0), -90.0)],
}
SEPARATION_MARGIN = 1.0


def mission(vehicles: int, time_limit: float, scenario: str = "gravity_base", work_shares: bool = False):
    config = load_mission(default_mission_path())
    if config.scenario.name != scenario:
        config = dataclasses.replace(
            config, scenario=load_scenario(LAUNCH_CONFIGS_DIR / "scenarios" / f"{scenario}.yaml")
        )
    fleet = FleetConfig(
        vehicles=tuple(
            FleetVehicleConfig(name=f"rov{i + 1}", initial_pose=PoseSettings(position=p, rpy_deg=(0.0, 0.0, yaw)))
            for i, (p, yaw) in enumerate(STARTS[scenario][:vehicles])
        ),
        shared_map=True,
        separation_margin=SEPARATION_MARGIN,
        work_shares=WorkShareSettings(enabled=work_shares),
    )
    return dataclasses.replace(config, fleet=fleet, time_limit=time_limit)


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
    parser.add_argument(
        "--time-limit",
        type=float,
        default=1500.0,
        help="simulated seconds per mission (one vehicle needs about 800-1200 s for 95 %%)",
    )
    parser.add_argument(
        "--stop-at",
        type=float,
        default=0.95,
        help="end a fleet's run once its coverage reaches this fraction (1 runs to the mission's end)",
    )
    parser.add_argument("--sizes", default="1,2,3", help="fleet sizes to run, comma-separated")
    parser.add_argument("--scenario", choices=sorted(STARTS), default="gravity_base", help="structure to inspect")
    parser.add_argument(
        "--work-shares",
        choices=["on", "off"],
        default="off",
        help="divide the remaining frontier among the vehicles (off: each is offered viewpoints anywhere)",
    )
    parser.add_argument(
        "--console-seconds", type=float, default=20.0, help="wall seconds of the console rate measurement"
    )
    parser.add_argument(
        "--out", default=None, help="folder for each fleet size's metrics.json and config.resolved.yaml"
    )
    args = parser.parse_args()
    sizes = [int(n) for n in args.sizes.split(",")]
    if not sizes or any(n not in (1, 2, 3) for n in sizes):
        parser.error(f"--sizes: expected some of 1,2,3, got {args.sizes!r}")
    logging.basicConfig(level=logging.ERROR)
    t90, t95, coverage, wall, realtime, duration, collisions, contacts = {}, {}, {}, {}, {}, {}, 0, 0
    min_separation = None
    for n in sizes:
        runner = FleetRunner(mission(n, args.time_limit, args.scenario, args.work_shares == "on"))
        runner.setup()
        while not runner.done and runner.coverage.fraction < args.stop_at:
            runner.step()
        metrics = runner.metrics()
        if args.out:
            folder = Path(args.out) / f"vehicles{n}"
            write_resolved(runner.config, folder, __version__)
            atomic_write_text(folder / "metrics.json", json.dumps(metrics, indent=2, default=float) + "\n")
        key = str(n)
        t90[key], t95[key] = metrics["time_to_90_s"], metrics["time_to_95_s"]
        coverage[key] = round(metrics["coverage_final"], 4)
        wall[key] = round(metrics["wall_time_s"], 1)
        duration[key] = round(metrics["duration_s"], 1)
        realtime[key] = round(metrics["duration_s"] / metrics["wall_time_s"], 3) if metrics["wall_time_s"] > 0 else None
        collisions += metrics["collisions"]  # structure contacts and vehicle-vehicle contacts
        contacts += metrics["vehicle_contacts"]
        # Progress on stderr (stdout carries only the final JSON object).
        print(
            json.dumps(
                {
                    "vehicles": n,
                    "time_to_90_s": t90[key],
                    "time_to_95_s": t95[key],
                    "coverage_final": coverage[key],
                    "duration_s": duration[key],
                    "wall_time_s": wall[key],
                    "collisions": metrics["collisions"],
                    "min_separation_m": metrics["min_separation_m"],
                }
            ),
            file=sys.stderr,
            flush=True,
        )
        if metrics["min_separation_m"] is not None:
            min_separation = (
                metrics["min_separation_m"]
                if min_separation is None
                else min(min_separation, metrics["min_separation_m"])
            )
    one = t95.get("1")

    def ratio(key: str) -> float | None:
        many = t95.get(key)
        return round(many / one, 3) if one and many else None

    result = {
        "source": source_revision().as_dict(),
        "command": " ".join(["python", *sys.argv]),
        "scenario": args.scenario,
        "work_shares": args.work_shares,
        "time_limit_s": args.time_limit,
        "stop_at_coverage": args.stop_at,
        "time_to_95_s_by_vehicles": t95,
        "time_to_90_s_by_vehicles": t90,
        "tail_s_by_vehicles": {
            k: round(t95[k] - t90[k], 1) if t95[k] is not None and t90[k] is not None else None for k in t95
        },
        "ratio_3_to_1": ratio("3"),
        "ratio_2_to_1": ratio("2"),
        "coverage_final_by_vehicles": coverage,
        "duration_s_by_vehicles": duration,
        "wall_time_s_by_vehicles": wall,
        "realtime_factor_by_vehicles": realtime,
        "collisions": collisions,
        "vehicle_contacts": contacts,
        "min_separation_m": min_separation,
        "separation_margin_m": SEPARATION_MARGIN,
        **console_rate(args.console_seconds),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
