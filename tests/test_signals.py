"""Stopped and killed runs leave readable outputs: real processes, real signals."""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.mapping.octomap_io import read_octree
from merrow.recover import map_resolution, mcap_is_valid, recover_mcap
from merrow.signals import (
    EXIT_SIGINT,
    EXIT_SIGTERM,
    TerminationRequested,
    checkpoint,
    exit_code,
    hold_signals,
    stop_signals,
)

SCENARIO = LAUNCH_CONFIGS_DIR / "scenarios" / "small_pile.yaml"


def write_mission(folder: Path) -> Path:
    data = {
        "kind": "mission",
        "name": "small",
        "scenario": str(SCENARIO),
        "control": {"controller": "pd", "estimator": "truth"},
        "time_limit": 600.0,
    }
    path = folder / "mission.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def start_mission(mission: Path, out: Path, ignore_sigint: bool = False) -> subprocess.Popen[bytes]:
    def preexec() -> None:
        if ignore_sigint:  # as a command started with `&` from a script inherits it
            signal.signal(signal.SIGINT, signal.SIG_IGN)

    command = [sys.executable, "-m", "merrow", "mission", str(mission), "--out", str(out)]
    return subprocess.Popen(
        command, cwd=mission.parent, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, preexec_fn=preexec
    )


def wait_for(path: Path, process: subprocess.Popen[bytes], timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert process.poll() is None, f"the mission ended (exit {process.returncode}) before {path.name} appeared"
        assert time.monotonic() < deadline, f"{path.name} did not appear within {timeout:.0f} s"
        time.sleep(0.1)


def _merrow(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "merrow", *args], cwd=cwd, capture_output=True, text=True, timeout=240)


def _stop(process: subprocess.Popen[bytes], signum: int) -> str:
    process.send_signal(signum)
    try:
        _, stderr = process.communicate(timeout=240)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    return stderr.decode(errors="replace")


def _mcap_messages(path: Path) -> int:
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None
        return sum(1 for _ in reader.iter_messages())


def _map_leaves(path: Path) -> int:
    resolution = map_resolution(path)
    assert resolution is not None
    return read_octree(path, resolution).getNumLeafNodes()


def test_sigterm_is_a_keyboard_interrupt_with_its_own_exit_code() -> None:
    with stop_signals():
        with pytest.raises(TerminationRequested):
            signal.raise_signal(signal.SIGTERM)  # before the run loop: at once
    assert exit_code(TerminationRequested()) == EXIT_SIGTERM == 143
    assert exit_code(KeyboardInterrupt()) == EXIT_SIGINT == 130
    assert exit_code(ValueError()) is None


def test_a_running_loop_stops_at_its_next_checkpoint_and_an_ignored_sigint_is_rearmed() -> None:
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with stop_signals() as state:
            checkpoint()  # the run loop started
            signal.raise_signal(signal.SIGINT)
            assert state.received == "SIGINT" and not state.raised  # the step goes on
            with pytest.raises(KeyboardInterrupt):
                checkpoint()
            hold_signals()
            signal.raise_signal(signal.SIGTERM)  # while the outputs are written: ignored
            checkpoint()
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
        with stop_signals():
            checkpoint()
            signal.raise_signal(signal.SIGTERM)
            with pytest.raises(TerminationRequested):
                signal.raise_signal(signal.SIGTERM)  # a second signal: at once
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.slow
@pytest.mark.parametrize(
    "signum, code, ignore_sigint",
    [(signal.SIGTERM, 143, False), (signal.SIGINT, 130, True)],
    ids=["SIGTERM", "SIGINT-inherited-ignored"],
)
def test_stopped_mission_writes_every_output(tmp_path: Path, signum: int, code: int, ignore_sigint: bool) -> None:
    out = tmp_path / "out"
    process = start_mission(write_mission(tmp_path), out, ignore_sigint=ignore_sigint)
    try:
        wait_for(out / "metrics.json", process)  # the first snapshot: 10 s simulated
    except BaseException:
        process.kill()
        raise
    stderr = _stop(process, signum)
    assert process.returncode == code, stderr
    assert "Traceback" not in stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["interrupted"] is True and metrics["complete"] is True
    assert ("TerminationRequested" if signum == signal.SIGTERM else "KeyboardInterrupt") in metrics["error"]
    assert 10.0 <= metrics["duration_s"] < 600.0
    assert _mcap_messages(out / "log.mcap") > 0
    assert _map_leaves(out / "map.bt") > 0
    with np.load(out / "states.npz") as states:
        assert states["t"][-1] == pytest.approx(metrics["duration_s"] - 0.01, abs=0.02)
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert [e["what"] for e in events] == [e["what"] for e in metrics["events"]]
    assert all(oct(p.stat().st_mode & 0o777) == "0o644" for p in out.iterdir() if p.is_file())


@pytest.mark.slow
def test_killed_mission_leaves_snapshots_and_a_recoverable_log(tmp_path: Path) -> None:
    out = tmp_path / "out"
    process = start_mission(write_mission(tmp_path), out)
    try:
        wait_for(out / "states.npz", process)  # the first map and states snapshots: 30 s simulated
        time.sleep(random.Random(18).uniform(0.0, 3.0))
    except BaseException:
        process.kill()
        raise
    _stop(process, signal.SIGKILL)
    assert process.returncode == -signal.SIGKILL
    assert mcap_is_valid(out / "log.mcap") == (False, 0)  # cut off: no summary, an unfinished chunk
    snapshot = json.loads((out / "metrics.json").read_text())
    assert snapshot["complete"] is False and snapshot["duration_s"] >= 10.0
    assert _map_leaves(out / "map.bt") > 0

    result = _merrow("recover", str(out), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "log.mcap: cut off" in result.stderr and "metrics.json: rebuilt from the snapshot" in result.stderr
    assert _mcap_messages(out / "log.mcap") > 0
    with np.load(out / "states.npz") as states:
        assert states["t"].size > 0
    assert (out / "log.mcap.partial").exists()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["recovered"] is True and metrics["interrupted"] is True
    journal = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert metrics["events"] == journal


def _valid_mcap(path: Path, messages: int = 400) -> None:
    from mcap.writer import Writer

    with open(path, "wb") as fh:
        writer = Writer(fh, chunk_size=2048)
        writer.start("test", "merrow-tests")
        schema = writer.register_schema("Text", "jsonschema", b'{"type": "object"}')
        channels = [writer.register_channel(topic, "json", schema) for topic in ("/a", "/b")]
        for i in range(messages):
            writer.add_message(channels[i % 2], i * 1000, json.dumps({"i": i}).encode(), i * 1000, i)
        writer.finish()


@pytest.mark.slow  # each `merrow` subprocess starts the whole package (about 6 s of CPU)
@pytest.mark.parametrize("fraction", [0.03, 0.2, 0.5, 0.77, 0.99])
def test_recover_a_cut_off_mcap(tmp_path: Path, fraction: float) -> None:
    whole = tmp_path / "whole.mcap"
    _valid_mcap(whole)
    blob = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(blob[: int(len(blob) * fraction)])
    fixed = tmp_path / "fixed.mcap"
    result = _merrow("recover", str(cut), "--out", str(fixed), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "recovered" in result.stderr
    recovered = recover_mcap(cut, tmp_path / "again.mcap")
    assert _mcap_messages(fixed) == recovered.messages <= 400
    with open(fixed, "rb") as fh:
        reader = make_reader(fh)
        topics = {channel.topic for channel in reader.get_summary().channels.values()}
        decoded = [json.loads(message.data)["i"] for _, _, message in reader.iter_messages()]
    assert decoded == list(range(len(decoded)))  # the first messages, in order, none lost before the cut
    if recovered.messages:
        assert topics <= {"/a", "/b"}


@pytest.mark.slow  # each `merrow` subprocess starts the whole package (about 6 s of CPU)
def test_recover_a_valid_mcap_and_a_file_that_is_not_one(tmp_path: Path) -> None:
    whole = tmp_path / "whole.mcap"
    _valid_mcap(whole)
    result = _merrow("recover", str(whole), cwd=tmp_path)
    assert result.returncode == 0 and "valid" in result.stderr and "400 messages" in result.stderr
    other = tmp_path / "notes.mcap"
    other.write_text("not a log\n")
    result = _merrow("recover", str(other), cwd=tmp_path)
    assert result.returncode == 2
    assert (
        result.stderr.strip().count("\n") == 0
        and "not an MCAP file" in result.stderr
        and "Traceback" not in result.stderr
    )


@pytest.mark.slow  # each `merrow` subprocess starts the whole package (about 6 s of CPU)
def test_out_that_is_a_file_is_one_error_line(tmp_path: Path) -> None:
    taken = tmp_path / "taken"
    taken.write_text("")
    for command in (
        ["mission", str(write_mission(tmp_path)), "--time-limit", "1"],
        ["sim", str(write_mission(tmp_path).parent / "x.yaml")],
    ):
        if command[0] == "sim":
            command = ["sim", str(SCENARIO), "--duration", "1"]
        result = _merrow(*command, "--out", str(taken), cwd=tmp_path)
        assert result.returncode == 2, result.stderr
        assert result.stderr.strip().count("\n") == 0 and "--out" in result.stderr and "is a file" in result.stderr
        result = _merrow(*command, "--out", str(taken / "below"), cwd=tmp_path)
        assert result.returncode == 2 and "cannot create" in result.stderr and "Traceback" not in result.stderr
    assert taken.read_text() == ""


@pytest.mark.slow
def test_sim_stopped_by_sigterm_and_killed(tmp_path: Path) -> None:
    outcomes = {}
    for signum in (signal.SIGTERM, signal.SIGKILL):
        out = tmp_path / signal.Signals(signum).name
        command = [sys.executable, "-m", "merrow", "sim", str(SCENARIO), "--duration", "3000", "--out", str(out)]
        process = subprocess.Popen(command, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            wait_for(out / "states.npz", process)  # the first states snapshot: 30 s simulated
        except BaseException:
            process.kill()
            raise
        _stop(process, signum)
        outcomes[signum] = (process.returncode, json.loads((out / "summary.json").read_text()))
        if signum == signal.SIGKILL:
            assert _merrow("recover", str(out), cwd=tmp_path).returncode == 0
        assert _mcap_messages(out / "log.mcap") > 0
        with np.load(out / "states.npz") as states:
            assert states["t"].size > 0
    code, summary = outcomes[signal.SIGTERM]
    assert code == 143 and summary["complete"] is True and "TerminationRequested" in summary["error"]
    code, summary = outcomes[signal.SIGKILL]
    assert code == -signal.SIGKILL and summary["complete"] is False and summary["duration"] >= 10.0
