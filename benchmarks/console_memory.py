"""The console page's memory over a long live mission (default: 30 simulated minutes).

Runs the default single-vehicle mission (gravity base, MPC + EKF) live with the
operator console (:func:`merrow.fleet.run_live`, paced to ``--speed`` times wall time)
and a headless Chromium page attached. The mission is kept going to the end of
``--minutes`` (it does not end on a low-information verdict), so the page keeps
receiving map, trajectory and suggestion updates the whole time. Every simulated
minute the page's JS heap is sampled after a forced garbage collection (CDP
``HeapProfiler.collectGarbage``, then ``Performance.getMetrics`` ``JSHeapUsedSize``),
with the console's frame count and the mission's resident memory.

Keys:

* ``heap_mb_start`` / ``_end`` / ``_max``: used JS heap of the page (MB) when the page
  has loaded (mission time 0), at the end, and the largest sample.
* ``heap_slope_mb_per_min_last_half``: least-squares slope of the heap over the second
  half of the samples (MB per simulated minute); about zero when memory is bounded.
* ``heap_mb_by_minute``: every sample (minute 0, 1, ..., and the end).
* ``console_update_hz``: snapshots drawn per wall second over the run (target >= 5).
* ``realtime_factor``: simulated s per wall s over the run; ``kept_speed`` is whether it
  reached ``speed`` (within 2 %).
* ``process_rss_mb_start`` / ``_end``: resident memory of the mission process (the
  map and the web server's scene state), for the server side of the question.

Usage: python benchmarks/console_memory.py [--minutes 30] [--speed 4]

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import os
import resource
import sys
import threading
import time
from typing import Any

import numpy as np

from merrow.config import default_mission_path, load_mission
from merrow.console import HEADLESS_CHROMIUM_ARGS, OperatorConsole
from merrow.fleet import FleetRunner, run_live
from merrow.planner.operators import QueueOperator

CHROMIUM = os.environ.get("MERROW_CHROMIUM", "/usr/bin/chromium")


def _rss_mb() -> float:
    """Current resident memory of this process (MB), from /proc (Linux)."""
    with open("/proc/self/statm") as statm:
        pages = int(statm.read().split()[1])
    return pages * resource.getpagesize() / 1e6


def _heap_mb(cdp: Any) -> float:
    """Used JS heap of the page after a full garbage collection (MB)."""
    cdp.send("HeapProfiler.collectGarbage")
    metrics = {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}
    return float(metrics["JSHeapUsedSize"]) / 1e6


def main() -> None:
    """Run the live mission with the page attached and print one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=30.0, help="simulated minutes of mission")
    parser.add_argument("--speed", type=float, default=4.0, help="simulated seconds per wall second")
    args = parser.parse_args()
    if not (args.minutes > 0 and args.speed > 0):
        parser.error(f"--minutes and --speed: expected > 0, got {args.minutes} and {args.speed}")
    logging.basicConfig(level=logging.ERROR)

    config = load_mission(default_mission_path())
    autonomy = dataclasses.replace(config.autonomy, low_information_cycles=1_000_000)
    config = dataclasses.replace(config, time_limit=60.0 * args.minutes, autonomy=autonomy)
    operators = {"rov": QueueOperator("rov")}
    fleet = FleetRunner(config, operators)
    fleet.setup()

    from playwright.sync_api import sync_playwright

    samples: list[dict[str, float]] = []
    failure: list[BaseException] = []
    # viser prints its banner on stdout, which must carry only the JSON result.
    with (
        contextlib.redirect_stdout(sys.stderr),
        OperatorConsole(operators, port=0) as console,
        sync_playwright() as playwright,
    ):
        console.update(fleet.snapshot())
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=list(HEADLESS_CHROMIUM_ARGS))
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(console.url)
        page.get_by_text("t = 0.0 s").wait_for(timeout=60_000)
        cdp = page.context.new_cdp_session(page)
        cdp.send("Performance.enable")
        rss_start = _rss_mb()

        def mission() -> None:
            try:
                run_live(fleet, console, speed=args.speed)
            except BaseException as exc:  # reported by the main thread
                failure.append(exc)

        thread = threading.Thread(target=mission, name="mission", daemon=True)
        wall0, frames0, sim0 = time.perf_counter(), console.frames_rendered, fleet.t
        samples.append(
            {
                "minute": 0,
                "t": round(fleet.t, 1),
                "wall_s": 0.0,
                "heap_mb": round(_heap_mb(cdp), 2),
                "frames": 0,
                "rss_mb": round(rss_start, 1),
            }
        )
        thread.start()
        minute = 1
        # The page is driven from this thread only (playwright's sync API is not thread-safe).
        while thread.is_alive():
            if fleet.t >= 60.0 * minute - 1e-6:
                samples.append(
                    {
                        "minute": minute,
                        "t": round(fleet.t, 1),
                        "wall_s": round(time.perf_counter() - wall0, 1),
                        "heap_mb": round(_heap_mb(cdp), 2),
                        "frames": console.frames_rendered - frames0,
                        "rss_mb": round(_rss_mb(), 1),
                    }
                )
                print(json.dumps(samples[-1]), file=sys.stderr, flush=True)
                minute += 1
            page.wait_for_timeout(200)
        wall = time.perf_counter() - wall0
        frames = console.frames_rendered - frames0
        samples.append(
            {
                "minute": round(fleet.t / 60.0, 2),
                "t": round(fleet.t, 1),
                "wall_s": round(wall, 1),
                "heap_mb": round(_heap_mb(cdp), 2),
                "frames": frames,
                "rss_mb": round(_rss_mb(), 1),
            }
        )
        browser.close()
    if failure:
        raise failure[0]

    heap = np.array([s["heap_mb"] for s in samples])
    minutes = np.array([s["minute"] for s in samples], dtype=float)
    half = len(samples) // 2
    slope = float(np.polyfit(minutes[half:], heap[half:], 1)[0]) if len(samples) - half >= 2 else None
    realtime = (fleet.t - sim0) / wall
    metrics = fleet.metrics()
    result = {
        "scenario": config.scenario.name,
        "minutes_simulated": round((fleet.t - sim0) / 60.0, 2),
        "speed_requested": args.speed,
        "wall_s": round(wall, 1),
        "realtime_factor": round(realtime, 3),
        "kept_speed": bool(realtime >= 0.98 * args.speed),
        "console_update_hz": round(frames / wall, 2),
        "heap_mb_start": float(heap[0]),
        "heap_mb_end": float(heap[-1]),
        "heap_mb_max": float(heap.max()),
        "heap_slope_mb_per_min_last_half": None if slope is None else round(slope, 4),
        "heap_mb_by_minute": [float(h) for h in heap],
        "process_rss_mb_start": round(rss_start, 1),
        "process_rss_mb_end": samples[-1]["rss_mb"],
        "occupied_voxels_end": int(len(fleet.snapshot().occupied)),
        "coverage_final": round(float(metrics["coverage_final"]), 4),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
