"""Which outputs of a mission stay readable after SIGINT, SIGTERM or SIGKILL at a random time.

:func:`outputs_readable_after` starts ``merrow mission`` on the small pile (PD controller,
true state: a quick mission) in a temporary folder, waits until the first snapshots are
on disk (the map and the states are snapshotted every 30 simulated seconds), waits a further seeded
random time, sends the signal, then runs ``merrow recover`` on the folder (needed after
SIGKILL, harmless otherwise) and checks each output with its own reader: ``log.mcap``
with the ``mcap`` reader, ``metrics.json`` as JSON, ``map.bt`` with merrow's map
loader, ``states.npz`` with numpy. Prints ``signals_outputs_readable`` as one JSON
object when run as a script.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from merrow.launch_configs import LAUNCH_CONFIGS_DIR

SCENARIO = LAUNCH_CONFIGS_DIR / "scenarios" / "small_pile.yaml"
FILES = ("log.mcap", "metrics.json", "map.bt", "states.npz")


def write_mission(folder: Path, time_limit: float = 600.0) -> Path:
    """A small mission file (the small pile, PD controller, true state) in ``folder``."""
    data = {
        "kind": "mission",
        "name": "small",
        "scenario": str(SCENARIO),
        "control": {"controller": "pd", "estimator": "truth"},
        "time_limit": time_limit,
    }
    path = folder / "mission.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def start_mission(mission: Path, out: Path, ignore_sigint: bool = False) -> subprocess.Popen[bytes]:
    """``merrow mission MISSION --out OUT`` as a child process (SIGINT ignored if asked, as
    a command started with ``&`` from a script inherits it).
    """

    def preexec() -> None:
        if ignore_sigint:
            signal.signal(signal.SIGINT, signal.SIG_IGN)

    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    command = [sys.executable, "-m", "merrow", "mission", str(mission), "--out", str(out)]
    return subprocess.Popen(
        command, cwd=mission.parent, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, preexec_fn=preexec
    )


def wait_for(path: Path, process: subprocess.Popen[bytes], timeout: float = 240.0) -> None:
    """Wait until ``path`` exists (raises TimeoutError, or RuntimeError if the process ended)."""
    deadline = time.monotonic() + timeout
    while not path.exists():
        if process.poll() is not None:
            raise RuntimeError(f"the mission ended (exit {process.returncode}) before {path.name} appeared")
        if time.monotonic() > deadline:
            raise TimeoutError(f"{path.name} did not appear within {timeout:.0f} s")
        time.sleep(0.1)


def readable(out: Path) -> dict[str, bool]:
    """Which of :data:`FILES` in ``out`` their readers read whole."""
    from mcap.reader import make_reader

    from merrow.mapping.octomap_io import read_octree
    from merrow.recover import map_resolution

    found: dict[str, bool] = {}
    try:
        with open(out / "log.mcap", "rb") as fh:
            reader = make_reader(fh)
            found["log.mcap"] = reader.get_summary() is not None and sum(1 for _ in reader.iter_messages()) > 0
    except Exception:  # any reader failure: not readable
        found["log.mcap"] = False
    try:
        found["metrics.json"] = isinstance(json.loads((out / "metrics.json").read_text()), dict)
    except Exception:
        found["metrics.json"] = False
    try:
        resolution = map_resolution(out / "map.bt")
        found["map.bt"] = resolution is not None and read_octree(out / "map.bt", resolution).getNumLeafNodes() > 0
    except Exception:
        found["map.bt"] = False
    try:
        with np.load(out / "states.npz") as data:
            found["states.npz"] = len(data["t"]) > 0
    except Exception:
        found["states.npz"] = False
    return found


def outputs_readable_after(signal_name: str, seed: int, folder: str | Path | None = None) -> dict[str, Any]:
    """Stop a mission with ``signal_name`` (SIGINT, SIGTERM or SIGKILL) at a random time
    after the first map snapshot, recover its folder, and say which outputs are readable.

    Returns:
        File name -> readable, plus ``exit_code`` and ``stopped_after_s`` (wall time
        after the first map snapshot).

    """
    signum = signal.Signals[signal_name]
    rng = random.Random(f"{seed}-{signal_name}")
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        base = Path(tmp)
        out = base / "out"
        process = start_mission(write_mission(base), out)
        try:
            wait_for(out / "states.npz", process)  # the map and the states are snapshotted every 30 s simulated
            delay = rng.uniform(0.0, 3.0)
            time.sleep(delay)
            process.send_signal(signum)
            process.communicate(timeout=240)
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
        subprocess.run([sys.executable, "-m", "merrow", "recover", str(out)], capture_output=True, timeout=240)
        result: dict[str, Any] = dict(readable(out))
        result["exit_code"] = process.returncode
        result["stopped_after_s"] = round(delay, 3)
    return result


def main() -> None:
    """Print ``signals_outputs_readable`` (every output readable, per signal) and the details."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    details = {name: outputs_readable_after(name, args.seed) for name in ("SIGINT", "SIGTERM", "SIGKILL")}
    summary = {name: all(d[f] for f in FILES) for name, d in details.items()}
    print(json.dumps({"signals_outputs_readable": summary, "details": details}))


if __name__ == "__main__":
    main()
