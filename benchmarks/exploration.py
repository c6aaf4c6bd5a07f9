"""Exploration benchmark: shared autonomy against the classic-frontier and greedy-NBV baselines.

Runs the default gravity-base mission and a monopile mission for several seeds with
each strategy, in the same simulator with the same sensors, map, motion layer, limits
and the full stack (MPC + EKF unless told otherwise): the strategy is the only
difference. Prints one JSON object on stdout; progress goes to stderr::

    python benchmarks/exploration.py [--seeds 3] [--time-limit 1200] [--jobs 2] [--out DIR]

With ``--out`` every run writes its mission outputs (metrics.json, config.resolved.yaml,
coverage.png, trajectory.png, map.png, map.bt, states.npz) to ``DIR/<scenario>/<strategy>/seed<k>``,
a run whose metrics.json is already there is read back instead of run again (so an
interrupted benchmark resumes where it stopped), and ``DIR/coverage_comparison.png``
shows every run's coverage against time.

Baseline parameters are the ones their authors use: classic frontier (Yamauchi 1997)
flies to the nearest reachable frontier region (free/unknown boundary, regions of at
most 2 m), facing into the unknown; greedy NBV (Bircher et al. 2016) flies the sampled
view with the best ``gain * exp(-0.1 * distance)``, gain = unknown voxels in view,
sampling the same local box and global boundary as shared autonomy.

Every run reports ``goal_sources``, the share of its flown goals that came from each
viewpoint set (``local``, ``global``, ``frontier``; ``other`` for goals not from a
suggestion); the per-scenario entries average them over seeds.

``source`` names the git commit measured (and whether the checkout had local changes),
``command`` the command line.

``suggestion_cycle_ms_median`` and ``realtime_factor`` are medians over the shared-
autonomy runs (wall-clock figures: they move with the machine's load, unlike the
coverage figures, which are deterministic for a seed).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from merrow import __version__
from merrow.config import LAUNCH_CONFIGS_DIR, MissionConfig, load_mission, load_scenario
from merrow.config.overrides import write_resolved
from merrow.mission import MissionRunner, mission_metrics, write_outputs
from merrow.planner.viewpoints import SOURCES
from merrow.provenance import source_revision

STRATEGIES = ("shared_autonomy", "classic_frontier", "greedy_nbv")
SCENARIOS = ("gravity_base", "monopile")
RUN_KEYS = (
    "scenario",
    "strategy",
    "seed",
    "coverage_final",
    "time_to_90_s",
    "time_to_95_s",
    "path_length_m",
    "path_length_to_95_m",
    "collisions",
    "min_clearance_m",
    "finish_reason",
    "duration_s",
    "goals",
    "realtime_factor",
    "suggestion_cycle_ms_median",
    "suggestion_cycle_candidates_median",
    "goal_sources",
)


def _median(values: list[float | None]) -> float | None:
    """Median over seeds of a time that some runs may never have reached: an unreached
    level counts as later than any reached one, so the median is None only when half
    or more of the runs never got there."""
    if not values:
        return None
    ordered = sorted(values, key=lambda v: math.inf if v is None else v)
    middle = (len(ordered) - 1) / 2.0
    low, high = ordered[math.floor(middle)], ordered[math.ceil(middle)]
    if low is None or high is None:
        return None
    return float((low + high) / 2.0)


def mission_for(
    scenario: str, strategy: str, seed: int, time_limit: float, controller: str, estimator: str
) -> MissionConfig:
    """The default inspection mission on ``scenario`` with one strategy and seed."""
    base = load_mission(LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_inspection.yaml")
    update: dict[str, Any] = {
        "time_limit": time_limit,
        "seed": seed,
        "control": dataclasses.replace(base.control, controller=controller, estimator=estimator),
        "autonomy": dataclasses.replace(base.autonomy, strategy=strategy),
    }
    if scenario != base.scenario.name:
        update["scenario"] = load_scenario(LAUNCH_CONFIGS_DIR / "scenarios" / f"{scenario}.yaml")
        update["name"] = f"{scenario}_inspection"
    return dataclasses.replace(base, **update)


def goal_sources(events: list[dict[str, Any]]) -> dict[str, float]:
    """Share of the flown goals that came from each viewpoint set (``local``, ``global``,
    ``frontier``; ``other`` for goals not from a suggestion), from a run's logged events."""
    counts = dict.fromkeys((*SOURCES, "other"), 0)
    for event in events:
        if event["what"] == "goal":
            label = event["detail"].split(": ", 1)[-1].split(" -> ", 1)[0]
            parts = label.split("-")
            counts[parts[1] if len(parts) == 3 and parts[1] in SOURCES else "other"] += 1
    total = sum(counts.values())
    return {name: (count / total if total else 0.0) for name, count in counts.items()}


def run_one(
    scenario: str, strategy: str, seed: int, time_limit: float, controller: str, estimator: str, out: str | None
) -> dict[str, Any]:
    """One mission; its figures (and its outputs under ``out`` when given)."""
    folder = Path(out) / scenario / strategy / f"seed{seed}" if out else None
    if folder is not None and (folder / "metrics.json").exists():
        metrics = json.loads((folder / "metrics.json").read_text())
    else:
        runner = MissionRunner(mission_for(scenario, strategy, seed, time_limit, controller, estimator), seed=seed)
        runner.run()
        if folder is not None:
            write_resolved(runner.config, folder, __version__)
        metrics = write_outputs(runner, folder) if folder is not None else mission_metrics(runner)
    metrics["goal_sources"] = goal_sources(metrics["events"])
    return {k: metrics[k] for k in RUN_KEYS}


def summarise(runs: list[dict[str, Any]], scenarios: list[str]) -> dict[str, Any]:
    """Medians over seeds per scenario and strategy, in the issue's key layout."""

    def of(scenario: str, strategy: str) -> list[dict[str, Any]]:
        return [r for r in runs if r["scenario"] == scenario and r["strategy"] == strategy]

    out: dict[str, Any] = {}
    for name in scenarios:
        entry: dict[str, Any] = {}
        for strategy in STRATEGIES:
            chosen = of(name, strategy)
            if not chosen:
                continue
            prefix = "" if strategy == "shared_autonomy" else f"{strategy}_"
            entry[f"{prefix}coverage_final"] = statistics.median(r["coverage_final"] for r in chosen)
            entry[f"{prefix}time_to_90_s"] = _median([r["time_to_90_s"] for r in chosen])
            entry[f"{prefix}time_to_95_s"] = _median([r["time_to_95_s"] for r in chosen])
            entry[f"{prefix}path_length_m"] = statistics.median(r["path_length_m"] for r in chosen)
            entry[f"{prefix}collisions"] = sum(r["collisions"] for r in chosen)
            entry[f"{prefix}goal_sources"] = {
                name: statistics.mean(r["goal_sources"][name] for r in chosen) for name in chosen[0]["goal_sources"]
            }
        ours, classic, greedy = (
            entry.get("time_to_95_s"),
            entry.get("classic_frontier_time_to_95_s"),
            entry.get("greedy_nbv_time_to_95_s"),
        )
        entry["ratio_to_classic_frontier"] = None if ours is None or classic is None else ours / classic
        entry["ratio_to_greedy_nbv"] = None if ours is None or greedy is None else ours / greedy
        out[name] = entry
    return out


def plot_comparison(out: Path, scenarios: list[str]) -> Path:
    """``out/coverage_comparison.png``: coverage against time of every run under ``out``,
    one panel per scenario, one colour per strategy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = dict(zip(STRATEGIES, ("tab:blue", "tab:orange", "tab:green"), strict=True))
    fig, axes = plt.subplots(1, len(scenarios), figsize=(6 * len(scenarios), 4.2), squeeze=False)
    for ax, scenario in zip(axes[0], scenarios, strict=True):
        for strategy in STRATEGIES:
            for k, path in enumerate(sorted((out / scenario / strategy).glob("seed*/metrics.json"))):
                history = json.loads(path.read_text())["coverage_history"]
                if history:
                    t, c = zip(*history, strict=True)
                    ax.plot(
                        t,
                        [100 * v for v in c],
                        color=colours[strategy],
                        linewidth=1,
                        label=strategy.replace("_", " ") if k == 0 else None,
                    )
        ax.axhline(95, color="grey", linestyle=":")
        ax.set_title(scenario.replace("_", " "))
        ax.set_xlabel("mission time (s)")
        ax.set_ylabel("surface coverage (%)")
        ax.set_ylim(0, 100)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    target = out / "coverage_comparison.png"
    fig.savefig(target, dpi=110)
    plt.close(fig)
    return target


def main() -> None:
    """Parse the options, run every scenario x strategy x seed, print the JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="seeds per scenario and strategy (0, 1, ...)")
    parser.add_argument("--time-limit", type=float, default=1200.0, help="mission time limit (simulated s)")
    parser.add_argument("--controller", default="mpc", help="controller of every run (mpc or pd)")
    parser.add_argument("--estimator", default="ekf", help="estimator of every run (ekf or truth)")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS)
    parser.add_argument("--strategies", nargs="+", default=list(STRATEGIES), choices=STRATEGIES)
    parser.add_argument("--jobs", type=int, default=1, help="missions run at once (one per core at most)")
    parser.add_argument("--out", default=None, help="folder for every run's outputs (and resuming)")
    args = parser.parse_args()
    if args.seeds < 1 or args.jobs < 1:
        parser.error("--seeds and --jobs must be >= 1")
    tasks = [(sc, st, seed) for sc in args.scenarios for st in args.strategies for seed in range(args.seeds)]
    started = time.perf_counter()
    runs: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = {
            pool.submit(run_one, sc, st, seed, args.time_limit, args.controller, args.estimator, args.out): (
                sc,
                st,
                seed,
            )
            for sc, st, seed in tasks
        }
        for future in as_completed(futures):
            run = future.result()
            runs.append(run)
            print(
                f"[{len(runs)}/{len(tasks)} {time.perf_counter() - started:7.0f} s] "
                f"{run['scenario']} {run['strategy']} seed {run['seed']}: "
                f"coverage {run['coverage_final']:.3f}, 95 % at {run['time_to_95_s']}, "
                f"collisions {run['collisions']}, {run['finish_reason']}, goals from {run['goal_sources']}",
                file=sys.stderr,
                flush=True,
            )
    runs.sort(key=lambda r: (r["scenario"], STRATEGIES.index(r["strategy"]), r["seed"]))
    if args.out:
        plot_comparison(Path(args.out), args.scenarios)
    ours = [r for r in runs if r["strategy"] == "shared_autonomy"]
    cycle = [r["suggestion_cycle_ms_median"] for r in ours if r["suggestion_cycle_ms_median"] is not None]
    factors = [r["realtime_factor"] for r in ours if r["realtime_factor"] is not None]
    result = {
        "benchmark": "exploration",
        "source": source_revision().as_dict(),
        "command": " ".join(["python", *sys.argv]),
        "seeds": args.seeds,
        "time_limit_s": args.time_limit,
        "controller": args.controller,
        "estimator": args.estimator,
        "jobs": args.jobs,
        "suggestion_cycle_ms_median": statistics.median(cycle) if cycle else None,
        "suggestion_cycle_candidates_median": statistics.median(r["suggestion_cycle_candidates_median"] for r in ours)
        if ours
        else None,
        "realtime_factor": statistics.median(factors) if factors else None,
        "scenarios": summarise(runs, args.scenarios),
        "runs": runs,
        "wall_s": time.perf_counter() - started,
        "machine": platform.machine(),
        "python": platform.python_version(),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
