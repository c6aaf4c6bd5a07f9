"""Run-log benchmark: the default mission's log size, the recorder's cost, and its replay.

Runs the built-in default mission (MPC + EKF) for ``--time-limit`` simulated seconds with
its MCAP log (:func:`merrow.run_log.open_mission_log`), timing every call of the
recorder, then replays the log (:func:`merrow.replay.replay_log`, with the controller).

Keys: ``simulated_s``, ``log_bytes``, ``log_mb_per_sim_minute``, ``log_bytes_by_topic``
(uncompressed message bytes), ``recorder_s_per_sim_s`` (wall time spent in the
recorder per simulated second; the mission's own run time varies with the planner's
wall-clock budgets by more than the recorder costs),
``replay_max_position_diff_m``, ``replay_rms_position_diff_m``, ``replay_max_yaw_diff_rad``,
``replay_max_current_diff_mps``, ``replay_max_thrust_diff_n``, ``replay_states_compared``,
``replay_wall_s``.

Usage: python benchmarks/replay.py [--time-limit S] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any


def fly(time_limit: float, out: Path) -> float:
    """Fly the default mission for ``time_limit`` s logged into ``out``; the seconds spent in the recorder."""
    from merrow import __version__
    from merrow.config import default_mission_path, load_mission
    from merrow.config.overrides import write_resolved
    from merrow.mission import MissionRunner
    from merrow.run_log import close_mission_log, open_mission_log
    from merrow.sim.mcap_recorder import McapRecorder

    spent = [0.0]
    record = McapRecorder.__call__

    def timed(recorder: McapRecorder, result: Any) -> None:
        started = time.perf_counter()
        record(recorder, result)
        spent[0] += time.perf_counter() - started

    config = load_mission(default_mission_path(), [f"time_limit={time_limit!r}"])
    runner = MissionRunner(config)
    runner.setup()
    write_resolved(config, out, __version__)
    recorder = open_mission_log(runner, out / "log.mcap", epoch=1_800_000_000.0)
    McapRecorder.__call__ = timed  # type: ignore[method-assign]
    try:
        while not runner.done:
            runner.step()
    finally:
        McapRecorder.__call__ = record  # type: ignore[method-assign]
        close_mission_log(runner, recorder)
    return spent[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-limit", type=float, default=60.0, help="Simulated seconds of the mission.")
    parser.add_argument("--out", type=Path, default=None, help="Keep the run here (default: a temporary folder).")
    args = parser.parse_args()
    from mcap.reader import make_reader

    from merrow.replay import replay_log

    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        recorder_s = fly(args.time_limit, out)
        log = out / "log.mcap"
        sizes: Counter[str] = Counter()
        with log.open("rb") as stream:
            for _, channel, message in make_reader(stream).iter_messages():
                sizes[channel.topic] += len(message.data)
        started = time.perf_counter()
        result = replay_log(log, controller=True)
        replay_wall = time.perf_counter() - started
        size = log.stat().st_size
    print(
        json.dumps(
            {
                "simulated_s": args.time_limit,
                "log_bytes": size,
                "log_mb_per_sim_minute": size / 1e6 * 60.0 / args.time_limit,
                "log_bytes_by_topic": dict(sizes.most_common()),
                "recorder_s_per_sim_s": recorder_s / args.time_limit,
                "replay_max_position_diff_m": result.max_position_diff_m,
                "replay_rms_position_diff_m": result.rms_position_diff_m,
                "replay_max_yaw_diff_rad": result.max_yaw_diff_rad,
                "replay_max_current_diff_mps": result.max_current_diff_mps,
                "replay_max_thrust_diff_n": result.max_thrust_diff_n,
                "replay_states_compared": result.states_compared,
                "replay_wall_s": replay_wall,
            }
        )
    )


if __name__ == "__main__":
    main()
