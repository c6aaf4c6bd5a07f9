"""Exploration benchmark: shared autonomy against the classic-frontier and greedy-NBV baselines.

Runs the default gravity-base mission and a monopile mission for several seeds with
each strategy, in the same simulator with the same sensors, map, motion layer and
limits (the strategy is the only difference), and measures the suggestion-cycle time
and the whole-mission real-time factor. Prints one JSON object::

    python benchmarks/exploration.py [--seeds 3] [--time-limit 1800] [--control mpc --estimator ekf]

Baseline parameters are the ones their authors use: classic frontier (Yamauchi 1997)
flies to the nearest reachable frontier region (free/unknown boundary, regions of at
most 2 m), facing into the unknown; greedy NBV (Bircher et al. 2016) flies the sampled
view with the best ``gain * exp(-0.1 * distance)``, gain = unknown voxels in view,
sampling the same local box and global boundary as shared autonomy.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from typing import Any

from merrow.config import LAUNCH_CONFIGS_DIR, MissionConfig, load_mission, load_scenario
from merrow.mission import MissionRunner

STRATEGIES = ("shared_autonomy", "classic_frontier", "greedy_nbv")


def _median(values: list[float | None]) -> float | None:
    """Median of the reached values; None when any run never reached it (a median over
    seeds that did not all reach 95 % is not a time to 95 %)."""
    if not values or any(v is None for v in values):
        return None
    return float(statistics.median(v for v in values if v is not None))


def _missions(time_limit: float, controller: str, estimator: str) -> dict[str, MissionConfig]:
    base = load_mission(LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_inspection.yaml")
    control = base.control.model_copy(update={"controller": controller, "estimator": estimator})
    monopile = load_scenario(LAUNCH_CONFIGS_DIR / "scenarios" / "monopile.yaml")
    return {
        "gravity_base": base.model_copy(update={"time_limit": time_limit, "control": control}),
        "monopile": base.model_copy(update={"name": "monopile_inspection", "scenario": monopile, "time_limit": time_limit, "control": control}),
    }


def run(seeds: int, time_limit: float, controller: str, estimator: str) -> dict[str, Any]:
    """Every scenario x strategy x seed; returns the benchmark's JSON object."""
    cycle_ms: list[float] = []
    factors: list[float] = []
    scenarios: dict[str, Any] = {}
    runs: list[dict[str, Any]] = []
    for name, mission in _missions(time_limit, controller, estimator).items():
        per_strategy: dict[str, list[dict[str, Any]]] = {s: [] for s in STRATEGIES}
        for strategy in STRATEGIES:
            for seed in range(seeds):
                config = mission.model_copy(update={"seed": seed, "autonomy": mission.autonomy.model_copy(update={"strategy": strategy})})
                started = time.perf_counter()
                metrics = MissionRunner(config, seed=seed).run()
                metrics["wall_s"] = time.perf_counter() - started
                per_strategy[strategy].append(metrics)
                runs.append({k: metrics[k] for k in ("scenario", "strategy", "seed", "coverage_final", "time_to_90_s", "time_to_95_s", "path_length_m", "collisions", "finish_reason", "duration_s", "realtime_factor", "suggestion_cycle_ms_median")})
                if strategy == "shared_autonomy":
                    if metrics["suggestion_cycle_ms_median"] is not None:
                        cycle_ms.append(metrics["suggestion_cycle_ms_median"])
                    if metrics["realtime_factor"] is not None:
                        factors.append(metrics["realtime_factor"])
        ours = per_strategy["shared_autonomy"]
        scenarios[name] = {
            "coverage_final": statistics.median(m["coverage_final"] for m in ours),
            "time_to_90_s": _median([m["time_to_90_s"] for m in ours]),
            "time_to_95_s": _median([m["time_to_95_s"] for m in ours]),
            "path_length_m": statistics.median(m["path_length_m"] for m in ours),
            "collisions": sum(m["collisions"] for m in ours),
            "classic_frontier_coverage_final": statistics.median(m["coverage_final"] for m in per_strategy["classic_frontier"]),
            "classic_frontier_time_to_95_s": _median([m["time_to_95_s"] for m in per_strategy["classic_frontier"]]),
            "classic_frontier_collisions": sum(m["collisions"] for m in per_strategy["classic_frontier"]),
            "greedy_nbv_coverage_final": statistics.median(m["coverage_final"] for m in per_strategy["greedy_nbv"]),
            "greedy_nbv_time_to_95_s": _median([m["time_to_95_s"] for m in per_strategy["greedy_nbv"]]),
            "greedy_nbv_collisions": sum(m["collisions"] for m in per_strategy["greedy_nbv"]),
        }
    return {
        "benchmark": "exploration",
        "seeds": seeds,
        "time_limit_s": time_limit,
        "controller": controller,
        "estimator": estimator,
        "suggestion_cycle_ms_median": statistics.median(cycle_ms) if cycle_ms else None,
        "realtime_factor": statistics.median(factors) if factors else None,
        "scenarios": scenarios,
        "runs": runs,
        "machine": platform.machine(),
        "python": platform.python_version(),
    }


def main() -> None:
    """Parse the options, run, print the JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="seeds per scenario and strategy")
    parser.add_argument("--time-limit", type=float, default=1800.0, help="mission time limit (simulated s)")
    parser.add_argument("--controller", default="mpc", help="controller of every run (mpc or pd)")
    parser.add_argument("--estimator", default="ekf", help="estimator of every run (ekf or truth)")
    args = parser.parse_args()
    print(json.dumps(run(args.seeds, args.time_limit, args.controller, args.estimator)))


if __name__ == "__main__":
    main()
