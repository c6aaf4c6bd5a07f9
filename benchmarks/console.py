"""Operator console update rate with a full map (about 100 k occupied voxels).

A synthetic map (the voxel shell of a 12 m-radius, 30 m-tall cylinder at 0.2 m, about
100 k occupied voxels, plus a frontier ring) grows by a few hundred voxels per snapshot,
so every update resends the whole occupied cloud (the worst case: the console skips
unchanged clouds). One vehicle with 15 suggestions, 400 sensor rays, trail, path and
sampling box. Snapshots are published with ``OperatorConsole.update`` as fast as the
console takes them for ``--seconds``, with a headless Chromium page connected (so each
frame is really serialised and sent over the websocket) unless ``--no-browser``.

Keys:

* ``console_update_hz``: snapshots drawn per second (render thread) while updates are
  published continuously.
* ``render_ms_median`` / ``render_ms_p95``: wall time to draw one snapshot (conversion
  NED -> z-up, colouring, queueing the messages).
* ``update_call_us_median``: time the mission thread spends in ``update()`` (it only
  hands the snapshot over).
* ``core_fraction_at_5hz``: median render time x 5 Hz, the share of one core the
  console takes from the mission at the 5 Hz target.
* ``console_update_hz_no_browser`` / ``render_ms_median_no_browser``: the same run with
  no page connected (the console's own cost, without the browser competing for the CPU).
* ``browser_js_heap_mb_start`` / ``_end``: the page's used JS heap after a forced garbage
  collection at the start and end of the run (None without a browser).

The browser is headless Chromium with software WebGL on the same machine, so it takes
CPU from the console: a pessimistic setting compared with an operator's own computer.

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
import time

import numpy as np

from merrow.console import HEADLESS_CHROMIUM_ARGS, ConsoleSettings, ConsoleSnapshot, OperatorConsole, VehicleView
from merrow.planner.operators import MissionStatus, PresentedSuggestion, QueueOperator

CHROMIUM = os.environ.get("MERROW_CHROMIUM", "/usr/bin/chromium")


def shell_map(resolution: float = 0.2, radius: float = 12.0, height: float = 30.0) -> np.ndarray:
    """Voxel centres (N, 3) NED of a two-voxel-thick cylinder shell, 10 m to 10 + height deep."""
    ring = int(round(2 * np.pi * radius / resolution))
    angles = np.arange(ring) * 2 * np.pi / ring
    layers = np.arange(10.0, 10.0 + height, resolution)
    cells = []
    for r in (radius, radius + resolution):
        xy = np.column_stack([r * np.cos(angles), r * np.sin(angles)])
        cells.append(np.column_stack([np.repeat(xy, len(layers), axis=0), np.tile(layers, len(xy))]))
    points = np.concatenate(cells)
    return np.round(points / resolution) * resolution


def snapshot(k: int, occupied: np.ndarray, rng: np.random.Generator) -> ConsoleSnapshot:
    """Snapshot ``k``: the map plus ``k`` x 300 extra voxels, one vehicle circling the shell."""
    extra = rng.uniform([-16, -16, 10], [16, 16, 40], (300 * (k % 20), 3))
    angle = 0.05 * k
    x, y = 18.0 * np.cos(angle), 18.0 * np.sin(angle)
    suggestions = tuple(
        PresentedSuggestion(
            f"s{k}_{i}",
            i,
            ("local", "global", "frontier")[i % 3],
            np.array([16 * np.cos(i), 16 * np.sin(i), 20.0, np.pi + i]),
            1.0 - i / 15,
        )
        for i in range(15)
    )
    starts = np.tile([x, y, 20.0], (400, 1))
    ends = starts + rng.normal(0.0, 1.0, (400, 3)) * [2, 2, 2] + [-5 * np.cos(angle), -5 * np.sin(angle), 0.0]
    trail = np.column_stack(
        [18 * np.cos(np.linspace(0, angle, 200)), 18 * np.sin(np.linspace(0, angle, 200)), np.full(200, 20.0)]
    )
    view = VehicleView(
        name="rov",
        estimated_pose=np.array([x, y, 20.0, 0.0, 0.0, angle + np.pi]),
        true_pose=np.array([x + 0.05, y, 20.0, 0.0, 0.0, angle + np.pi]),
        trail=trail,
        planned_path=np.array([[x, y, 20.0, 0.0], [x - 1, y, 20.0, 0.0], [x - 2, y + 1, 20.0, 0.0]]),
        trajectory=np.column_stack([np.linspace(x, x - 2, 50), np.linspace(y, y + 1, 50), np.full(50, 20.0)]),
        status=MissionStatus(float(k), "shared", 10.0, None),
        suggestions=suggestions,
        suggestion_breakdowns={s.id: {"frontier": 0.5, "occupied": 0.5} for s in suggestions},
        selected_rays=(starts, ends),
        sampling_box=(np.array([x - 4, y - 4, 18.0]), np.array([x + 4, y + 4, 22.0])),
        current_ned=np.array([0.3, 0.1, 0.0]),
    )
    frontier = occupied[occupied[:, 2] < 10.3] + [0.0, 0.0, -0.2]
    return ConsoleSnapshot(float(k), np.concatenate([occupied, extra]), frontier, 0.2, (view,))


def measure(snapshots: list[ConsoleSnapshot], seconds: float, with_browser: bool) -> dict[str, object]:
    """Publish ``snapshots`` in a loop for ``seconds``; figures of the run."""
    # No rate cap: measure how fast the console can go (it is capped at 10 Hz by default).
    console = OperatorConsole({"rov": QueueOperator()}, port=0, settings=ConsoleSettings(max_rate_hz=1000.0))
    console.setup()
    browser = page = playwright = None
    heap = {"start": None, "end": None}
    try:
        console.update(snapshots[0])
        if with_browser:
            from playwright.sync_api import sync_playwright

            playwright = sync_playwright().start()
            browser = playwright.chromium.launch(
                executable_path=CHROMIUM, args=[*HEADLESS_CHROMIUM_ARGS, "--js-flags=--expose-gc"]
            )
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(console.url)
            page.get_by_text("t = 0.0 s").wait_for(timeout=60_000)
            heap["start"] = _heap_mb(page)
        frames0 = console.frames_rendered
        update_us = []
        start = time.perf_counter()
        k = 1
        while time.perf_counter() - start < seconds:
            t0 = time.perf_counter()
            console.update(snapshots[k % len(snapshots)])
            update_us.append((time.perf_counter() - t0) * 1e6)
            k += 1
            # Publish about as fast as the console draws: a new snapshot once the last is taken.
            deadline = time.perf_counter() + 1.0
            while console.frames_rendered - frames0 < k - 1 and time.perf_counter() < deadline:
                time.sleep(0.001)
        elapsed = time.perf_counter() - start
        frames = console.frames_rendered - frames0
        if page is not None:
            page.wait_for_timeout(2000)
            heap["end"] = _heap_mb(page)
        render_ms = np.array(console.render_seconds[-frames:]) * 1e3
    finally:
        if browser is not None:
            browser.close()
        if playwright is not None:
            playwright.stop()
        console.close()
    return {
        "seconds": round(elapsed, 2),
        "update_hz": round(frames / elapsed, 2),
        "render_ms_median": round(float(np.median(render_ms)), 2),
        "render_ms_p95": round(float(np.percentile(render_ms, 95)), 2),
        "update_call_us_median": round(float(np.median(update_us)), 1),
        "heap_start": heap["start"],
        "heap_end": heap["end"],
    }


def _heap_mb(page: object) -> float | None:
    """Used JS heap of the page after a full garbage collection (MB), if Chromium reports it."""
    value = page.evaluate(
        "() => { if (window.gc) { window.gc(); } "
        "return performance.memory ? performance.memory.usedJSHeapSize / 1e6 : null; }"
    )  # type: ignore[attr-defined]
    return None if value is None else round(float(value), 1)


def main() -> None:
    """Run the measurements and print one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="length of each measured run (s)")
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    occupied = shell_map()
    snapshots = [snapshot(k, occupied, rng) for k in range(40)]
    have_browser = shutil.which(CHROMIUM) is not None
    # viser prints a banner on stdout; keep stdout for the one JSON object.
    with contextlib.redirect_stdout(sys.stderr):
        alone = measure(snapshots, args.seconds, with_browser=False)
        shown = measure(snapshots, args.seconds, with_browser=True) if have_browser else None
    main_run = shown or alone
    result = {
        "occupied_voxels": int(len(snapshots[1].occupied)),
        "frontier_voxels": int(len(snapshots[1].frontier)),
        "browser_connected": shown is not None,
        "console_update_hz": main_run["update_hz"],
        "render_ms_median": main_run["render_ms_median"],
        "render_ms_p95": main_run["render_ms_p95"],
        "update_call_us_median": main_run["update_call_us_median"],
        "core_fraction_at_5hz": round(float(main_run["render_ms_median"]) * 5 / 1000, 3),
        "console_update_hz_no_browser": alone["update_hz"],
        "render_ms_median_no_browser": alone["render_ms_median"],
        "browser_js_heap_mb_start": main_run["heap_start"],
        "browser_js_heap_mb_end": main_run["heap_end"],
        "seconds_per_run": args.seconds,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
