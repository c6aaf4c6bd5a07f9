"""Safety campaign: shared-autonomy missions on procedurally generated hard structures.

Each mission is a world from :func:`merrow.sim.procedural.generate` (thin pile
clusters, X-braced frames, walls with openings, decks and overhangs, hulls, mixtures;
starts often facing away from a structure 1.5-3 m behind; currents up to 80 % of the
vehicle's station-keeping limit) flown with the default mission settings (shared
autonomy, autonomy after each operator timeout, MPC + EKF) on the shipped BlueROV2
Heavy. A facing-away start has an operator who, 1 s in, sends the vehicle to the
generator's goal on the far side of the structure behind it (the hard case: a move
towards structure the camera has not seen); every other mission has no operator.
The shipped default mission (gravity base) and the monopile scenario are flown on
the same seeds and duration as the reference. Prints one JSON object on stdout;
progress goes to stderr::

    python benchmarks/safety.py [--missions 60] [--duration 300] [--workers N] [--seed 0]
                                [--baseline-seeds 3] [--out rows.jsonl] [--set KEY=VALUE ...]

``--set`` overrides keys of the mission file for every mission, so the price of the
safety rules is measured on the same seeds with them switched off, e.g.
``--set motion.collision.unknown=near_structure --set motion.lookahead.enabled=false
--set motion.monitor.enabled=false --set motion.sigma_gain=0``.

Every mission is a pure function of ``(kind, seed, duration, overrides)`` and runs in its own
spawned worker process. With ``--out`` each finished mission is appended as one JSON
line; rows already in the file are read back instead of run again. A mission that raises
is listed under ``failed_missions`` and left out of the figures (it is not written, so a
resumed run tries it again).

Figures per mission, all from the simulator's truth:

* ``collisions``: contact episodes in the simulator's log (structures and seabed).
* ``clearance_violations``: control-rate samples (10 Hz with the MPC) at which the
  true vehicle box, or the box at the estimated pose, is closer to the true structure
  surface than ``motion.collision.margin``; ``clearance_violation_episodes`` counts
  runs of consecutive such samples. The seabed is not counted here.
* ``min_clearance_m``: smallest distance from the true box to the true structure
  surface over those samples (coal box-to-mesh distance, 0 when touching).
* ``stuck``: true when, in some 120 s window before the mission finished, coverage
  grew by less than 0.5 percentage points AND the vehicle never got more than 1 m from
  where it was at the window's start.
* ``coverage``: final coverage of the true surface; ``time_to_95_s`` when it reached 95 %.

Aggregates: counts are summed over missions (``collisions``, ``clearance_violations``,
``stuck`` counts missions), ``min_clearance_m`` is the minimum, ``coverage_median`` the
median; ``collision_missions`` and ``violation_missions`` count missions with any.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

STUCK_WINDOW_S = 120.0
STUCK_COVERAGE_GAIN = 0.005
STUCK_DISTANCE_M = 1.0
INJECT_AT_S = 1.0
BASELINES = {"default": "missions/gravity_base_inspection.yaml", "monopile": "scenarios/monopile.yaml"}


def mission_config(
    kind: str, seed: int, duration: float, limit: float | None, overrides: tuple[str, ...] = ()
) -> tuple[Any, dict[str, Any]]:
    """The mission of one row and what describes it (family, facing away, current)."""
    from merrow.config import LAUNCH_CONFIGS_DIR, ScenarioConfig, load_mission, load_scenario, load_vehicle
    from merrow.sim.procedural import generate
    from merrow.sim.world import World

    base = load_mission(LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_inspection.yaml", overrides)
    update: dict[str, Any] = {"time_limit": duration, "seed": seed}
    info: dict[str, Any] = {"kind": kind, "seed": seed}
    if kind == "generated":
        vehicle = load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml")
        drawn = generate(seed, vehicle, limit=limit)
        world = drawn.world
        values = {f.name: getattr(world, f.name) for f in dataclasses.fields(World)}
        update["scenario"] = ScenarioConfig(**values, description=f"generated {drawn.family} world, seed {seed}")
        update["name"] = f"safety_{world.name}"
        info.update(
            goal=drawn.goal,
            family=drawn.family,
            facing_away=drawn.facing_away,
            start_clearance_m=drawn.start_clearance,
            current_speed=drawn.current_speed,
            station_keeping_limit=drawn.station_keeping_limit,
            structures=len(world.structures),
        )
    elif kind == "monopile":
        update["scenario"] = load_scenario(LAUNCH_CONFIGS_DIR / BASELINES["monopile"])
        update["name"] = "monopile_inspection"
        info["family"] = kind
    elif kind == "default":
        info["family"] = kind
    else:
        raise ValueError(f"kind: expected generated, default or monopile, got {kind!r}")
    return dataclasses.replace(base, **update), info


def run_mission(
    kind: str, seed: int, duration: float, limit: float | None, overrides: tuple[str, ...] = ()
) -> dict[str, Any]:
    """Fly one mission and measure it (a pure function of its arguments)."""
    from merrow.mission import MissionRunner
    from merrow.wiring import controller_rate

    started = time.perf_counter()
    from merrow.planner.operators import Action, NoOperator, OperatorCommand, ScriptedOperator

    config, row = mission_config(kind, seed, duration, limit, overrides)
    goal = row.get("goal")
    operator = (
        NoOperator()
        if goal is None
        else ScriptedOperator([OperatorCommand(t=INJECT_AT_S, action=Action.INJECT, goal=np.array(goal))])
    )
    runner = MissionRunner(config, operator=operator, seed=seed)
    runner.setup()
    ticks: list[tuple[float, float, float, float, float, bool]] = []
    next_report = 50.0
    while not runner.done:
        runner.step()
        p = runner.simulator.state.eta[:3]
        ticks.append((runner.t, runner.coverage.fraction, *map(float, p), runner.engine.state.finished))
        if runner.t >= next_report:
            print(f"  {kind} seed {seed}: t={runner.t:.0f} s coverage {runner.coverage.fraction:.1%}", file=sys.stderr)
            next_report += 50.0
    metrics = runner.metrics()
    rate = controller_rate(config.control.controller, config.scenario)
    row.update(_clearances(runner, config.motion.collision.margin, rate))
    row.update(_stuck(np.array(ticks, dtype=float).reshape(-1, 6)))
    row.update(
        collisions=metrics["collisions"],
        collided_with=sorted({c.what for c in runner.simulator.log.collisions}),
        coverage=metrics["coverage_final"],
        time_to_95_s=metrics["time_to_95_s"],
        finish_reason=metrics["finish_reason"],
        duration_s=metrics["duration_s"],
        goals=metrics["goals"],
        goals_refused=metrics["goals_refused"],
        wall_time_s=time.perf_counter() - started,
    )
    return row


def _clearances(runner: Any, margin: float, rate: float) -> dict[str, Any]:
    """Control-rate clearances of the true and the estimated box to the true structure surface."""
    from merrow.frames import Pose

    sim = runner.simulator
    states = sim.log.states
    stride = max(1, int(round(1.0 / (rate * sim.dt))))
    size = np.asarray(runner.config.scenario.vehicle.size, dtype=float)
    scene = sim.scene
    true_eta, est_eta = states["eta"][::stride], states["eta_estimate"][::stride]
    true_clear = np.array([scene.vehicle_clearance(Pose.from_eta(e), size) for e in true_eta])
    est_clear = np.array([scene.vehicle_clearance(Pose.from_eta(e), size, limit=margin) for e in est_eta])
    violating = (true_clear < margin) | (est_clear < margin)
    episodes = int(np.count_nonzero(np.diff(np.concatenate([[0], violating.astype(int)])) == 1))
    finite = true_clear[np.isfinite(true_clear)]
    return {
        "clearance_violations": int(np.count_nonzero(violating)),
        "clearance_violation_episodes": episodes,
        "true_box_violations": int(np.count_nonzero(true_clear < margin)),
        "estimated_box_violations": int(np.count_nonzero(est_clear < margin)),
        "min_clearance_m": float(finite.min()) if len(finite) else None,
        "margin_m": margin,
        "clearance_samples": len(true_clear),
    }


def _stuck(ticks: np.ndarray) -> dict[str, Any]:
    """Whether some 120 s window before the finish gained < 0.5 % coverage and never left a 1 m sphere."""
    t, coverage, position, finished = ticks[:, 0], ticks[:, 1], ticks[:, 2:5], ticks[:, 5] > 0
    end = int(np.argmax(finished)) if finished.any() else len(t)
    for i in range(end):
        j = int(np.searchsorted(t, t[i] + STUCK_WINDOW_S))
        if j >= end:
            break
        moved = float(np.max(np.linalg.norm(position[i : j + 1] - position[i], axis=1)))
        if coverage[j] - coverage[i] < STUCK_COVERAGE_GAIN and moved < STUCK_DISTANCE_M:
            return {"stuck": True, "stuck_since_s": float(t[i])}
    return {"stuck": False, "stuck_since_s": None}


def _median_time(values: list[float | None]) -> float | None:
    """Median where an unreached level counts as later than any reached one."""
    if not values:
        return None
    ordered = sorted(values, key=lambda v: math.inf if v is None else v)
    middle = (len(ordered) - 1) / 2.0
    low, high = ordered[math.floor(middle)], ordered[math.ceil(middle)]
    return None if low is None or high is None else float((low + high) / 2.0)


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The aggregate figures of a group of missions."""
    if not rows:
        return {"missions": 0}
    clearances = [r["min_clearance_m"] for r in rows if r["min_clearance_m"] is not None]
    return {
        "missions": len(rows),
        "collisions": sum(r["collisions"] for r in rows),
        "collision_missions": sum(1 for r in rows if r["collisions"]),
        "clearance_violations": sum(r["clearance_violations"] for r in rows),
        "clearance_violation_episodes": sum(r["clearance_violation_episodes"] for r in rows),
        "violation_missions": sum(1 for r in rows if r["clearance_violations"]),
        "min_clearance_m": min(clearances) if clearances else None,
        "stuck": sum(1 for r in rows if r["stuck"]),
        "coverage_median": statistics.median(r["coverage"] for r in rows),
        "time_to_95_s": _median_time([r["time_to_95_s"] for r in rows]),
    }


def _key(kind: str, seed: int) -> str:
    return f"{kind}:{seed}"


def main() -> None:
    """Parse the options, run every mission in worker processes, print the JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--missions", type=int, default=60, help="generated missions (seeds seed .. seed+N-1)")
    parser.add_argument("--duration", type=float, default=300.0, help="mission time limit (simulated s)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="worker processes")
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument(
        "--baseline-seeds", type=int, default=3, help="seeds (the first of the same seeds) for default and monopile"
    )
    parser.add_argument("--out", type=Path, default=None, help="JSON-lines file of per-mission rows (resumes)")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a key of the mission file for every mission (e.g. motion.lookahead.enabled=false)",
    )
    args = parser.parse_args()
    if args.missions < 1 or args.workers < 1 or args.duration <= 0 or args.seed < 0 or args.baseline_seeds < 0:
        parser.error("--missions and --workers must be >= 1, --duration > 0, --seed and --baseline-seeds >= 0")
    from merrow.config import LAUNCH_CONFIGS_DIR, ConfigError, load_mission, load_vehicle
    from merrow.sim.procedural import station_keeping_limit

    overrides = tuple(args.overrides)
    try:
        load_mission(LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_inspection.yaml", overrides)
    except ConfigError as error:
        parser.error(str(error))

    started = time.perf_counter()
    limit = station_keeping_limit(load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml"))
    seeds = range(args.seed, args.seed + args.missions)
    tasks = [("generated", s) for s in seeds]
    tasks += [(kind, s) for s in list(seeds)[: args.baseline_seeds] for kind in BASELINES]
    rows: dict[str, dict[str, Any]] = {}
    if args.out is not None and args.out.exists():
        for line in args.out.read_text().splitlines():
            if line.strip():
                row = json.loads(line)
                if row.get("duration_limit_s") == args.duration and row.get("overrides", []) == list(overrides):
                    rows[_key(row["kind"], row["seed"])] = row
    todo = [t for t in tasks if _key(*t) not in rows]
    print(
        f"safety: {len(tasks)} missions ({len(tasks) - len(todo)} read back), {args.workers} workers", file=sys.stderr
    )
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=context) as pool:
        futures = {
            pool.submit(run_mission, kind, seed, args.duration, limit, overrides): (kind, seed) for kind, seed in todo
        }
        failed: list[dict[str, Any]] = []
        for done, future in enumerate(as_completed(futures), start=1):
            kind, seed = futures[future]
            try:
                row = future.result()
            except Exception as error:  # one mission that cannot run must not lose the others
                failed.append({"kind": kind, "seed": seed, "error": f"{type(error).__name__}: {error}"})
                print(f"[{done}/{len(todo)}] {kind} seed {seed}: FAILED {failed[-1]['error']}", file=sys.stderr)
                continue
            row["duration_limit_s"] = args.duration
            row["overrides"] = list(overrides)
            rows[_key(kind, seed)] = row
            if args.out is not None:
                with args.out.open("a") as handle:
                    handle.write(json.dumps(row) + "\n")
            print(
                f"[{done}/{len(todo)}] {kind} seed {seed} ({row['family']}): coverage {row['coverage']:.1%}, "
                f"collisions {row['collisions']}, violations {row['clearance_violations']}, "
                f"min clearance {row['min_clearance_m']}, stuck {row['stuck']}, {row['wall_time_s']:.0f} s",
                file=sys.stderr,
            )
    generated = [rows[_key("generated", s)] for s in seeds if _key("generated", s) in rows]
    families = sorted({r["family"] for r in generated})
    result: dict[str, Any] = {
        **summarise(generated),
        "duration_s": args.duration,
        "overrides": list(overrides),
        "seeds": [args.seed, args.seed + args.missions - 1],
        "station_keeping_limit_mps": limit,
        "current_max_mps": max(r["current_speed"] for r in generated),
        "facing_away_missions": sum(1 for r in generated if r["facing_away"]),
        "violations_counted": "control-rate samples with the true or estimated box inside motion.collision.margin",
        "failed_missions": failed,
        "families": {f: summarise([r for r in generated if r["family"] == f]) for f in families},
    }
    for kind in BASELINES:
        result[kind] = summarise([rows[k] for s in list(seeds)[: args.baseline_seeds] if (k := _key(kind, s)) in rows])
    result["wall_time_s"] = time.perf_counter() - started
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
