"""``merrow recover``: make the outputs of a killed run readable again.

* An MCAP log cut off by SIGKILL or a power loss ends in a chunk whose length was never
  written (the reader fails with ``RecordLengthLimitExceeded``) and has no summary or
  footer. :func:`recover_mcap` reads every complete record up to the cut and writes a
  new, valid MCAP file with the same schemas, channels, messages, attachments and
  metadata.
* :func:`recover_run` checks a run folder (``merrow mission`` or ``merrow sim``): the
  log is recovered, ``map.bt`` and ``states.npz`` are loaded, and a ``metrics.json``
  that is missing, unreadable or a snapshot (``"complete": false``) is rebuilt from the
  last snapshot and the event journal ``events.jsonl``. A fleet run's vehicle folders
  are checked the same way.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from merrow.sim.recording import atomic_write_text, file_mode, sync_folder

__all__ = [
    "McapRecovery",
    "NotMcapError",
    "RunRecovery",
    "map_resolution",
    "mcap_is_valid",
    "recover_mcap",
    "recover_run",
]

MCAP_MAGIC = b"\x89MCAP0\r\n"


class NotMcapError(ValueError):
    """The file is not an MCAP file at all (no MCAP magic at its start)."""


@dataclass(frozen=True)
class McapRecovery:
    """What :func:`recover_mcap` did.

    Attributes:
        source: The file read.
        output: The file written (None when the source was valid and left alone).
        valid: True when the source was already a valid MCAP file.
        messages: Messages in the output (in the source when it was valid).
        channels: Channels in the output.
        stopped_by: Why reading the source stopped before its end (None at a clean end).
        partial: Where the unreadable original was kept when it was replaced in place.

    """

    source: Path
    output: Path | None
    valid: bool
    messages: int
    channels: int
    stopped_by: str | None = None
    partial: Path | None = None


def _check_magic(path: Path) -> None:
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise NotMcapError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if head != MCAP_MAGIC:
        raise NotMcapError(f"{path}: not an MCAP file (starts with {head[:8]!r})")


def mcap_is_valid(path: str | Path) -> tuple[bool, int]:
    """Tell whether the MCAP reader reads the whole file, and how many messages it holds.

    Returns:
        (valid, messages): valid means a summary and every message read; 0 messages when not valid.

    """
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            if reader.get_summary() is None:
                return False, 0
            return True, sum(1 for _ in reader.iter_messages())
    except Exception:  # any reader failure means: not valid
        return False, 0


def recover_mcap(path: str | Path, out: str | Path | None = None) -> McapRecovery:
    """Write the complete records of a cut-off MCAP file into a new valid one.

    Args:
        path: The MCAP file.
        out: The file to write; None replaces ``path`` (the original is kept next to
            it with the suffix ``.partial``). A valid ``path`` is left alone then.

    Raises:
        NotMcapError: The file is not MCAP at all (or cannot be read).

    """
    from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import Writer

    source = Path(path)
    _check_magic(source)
    valid, count = mcap_is_valid(source)
    if valid and out is None:
        return McapRecovery(source, None, True, count, _count_channels(source))
    target = Path(out) if out is not None else source
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    schema_ids: dict[int, int] = {0: 0}
    channel_ids: dict[int, int] = {}
    messages = 0
    stopped_by: str | None = None
    try:
        with os.fdopen(fd, "wb") as sink, open(source, "rb") as fh:
            writer = Writer(sink)
            started = False
            try:
                for record in StreamReader(fh, validate_crcs=True).records:
                    if isinstance(record, Header):
                        writer.start(record.profile, record.library)
                        started = True
                        continue
                    if not started:
                        writer.start()
                        started = True
                    if isinstance(record, Schema):
                        schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                    elif isinstance(record, Channel) and record.schema_id in schema_ids:
                        channel_ids[record.id] = writer.register_channel(
                            record.topic, record.message_encoding, schema_ids[record.schema_id], dict(record.metadata)
                        )
                    elif isinstance(record, Message) and record.channel_id in channel_ids:
                        writer.add_message(
                            channel_ids[record.channel_id],
                            record.log_time,
                            record.data,
                            record.publish_time,
                            record.sequence,
                        )
                        messages += 1
                    elif isinstance(record, Attachment):
                        writer.add_attachment(
                            record.create_time, record.log_time, record.name, record.media_type, record.data
                        )
                    elif isinstance(record, Metadata):
                        writer.add_metadata(record.name, dict(record.metadata))
            except Exception as exc:  # the cut: every complete record before it is kept
                stopped_by = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            if not started:
                writer.start()
            writer.finish()
            sink.flush()
            os.fchmod(sink.fileno(), file_mode())
            os.fsync(sink.fileno())
        partial = None
        if target == source:
            partial = source.with_name(source.name + ".partial")
            os.replace(source, partial)
        os.replace(tmp, target)
        sync_folder(target.parent)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return McapRecovery(source, target, valid, messages, len(channel_ids), stopped_by, partial)


def _count_channels(path: Path) -> int:
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    return len(summary.channels) if summary is not None else 0


@dataclass
class RunRecovery:
    """What :func:`recover_run` found in a run folder.

    Attributes:
        folder: The run folder.
        findings: One line per file checked (``"map.bt: loads (...)"``).
        readable: File name -> readable after the recovery.

    """

    folder: Path
    findings: list[str] = field(default_factory=list)
    readable: dict[str, bool] = field(default_factory=dict)

    def note(self, name: str, ok: bool, what: str) -> None:
        """Record the state of one file."""
        self.readable[name] = ok
        self.findings.append(f"{name}: {what}")


def _load_json(path: Path) -> tuple[dict[str, Any] | None, str]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None, "missing"
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return None, f"unreadable ({type(exc).__name__})"
    if not isinstance(data, dict):
        return None, "not a JSON object"
    return data, "ok"


def _read_events(path: Path) -> tuple[list[dict[str, Any]], int]:
    """Read the journal's events; also say how many lines could not be read (a cut last line)."""
    events: list[dict[str, Any]] = []
    bad = 0
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        if not line.strip():
            continue
        try:
            event = json.loads(line)
        except json.JSONDecodeError:
            bad += 1
            continue
        if isinstance(event, dict):
            events.append(event)
        else:
            bad += 1
    return events, bad


def map_resolution(path: Path) -> float | None:
    """Read the resolution (m) an OctoMap file declares in its header (None when it declares none)."""
    with open(path, "rb") as fh:
        head = fh.read(4096)
    for line in head.split(b"\n")[:16]:
        if line.startswith(b"res "):
            try:
                return float(line[4:].strip())
            except ValueError:
                return None
    return None


def _check_map(path: Path, report: RunRecovery) -> None:
    from merrow.mapping.octomap_io import MapFileError, read_octree

    if not path.exists():
        report.note(path.name, False, "missing")
        return
    resolution = map_resolution(path)
    if resolution is None:
        report.note(path.name, False, "no resolution in its header")
        return
    try:
        tree = read_octree(path, resolution)
    except (MapFileError, ValueError) as exc:
        report.note(path.name, False, f"does not load ({exc})")
        return
    report.note(path.name, True, f"loads ({tree.getNumLeafNodes()} leaves, resolution {resolution} m)")


def _check_states(path: Path, report: RunRecovery) -> float | None:
    import numpy as np

    if not path.exists():
        report.note(path.name, False, "missing")
        return None
    try:
        with np.load(path) as data:
            t = data["t"]
            end = float(t[-1]) if len(t) else 0.0
            report.note(path.name, True, f"loads ({len(t)} steps up to t={end:.1f} s)")
            return end
    except Exception as exc:  # any failure of the archive means: not readable
        report.note(path.name, False, f"does not load ({type(exc).__name__}: {exc})")
        return None


def _check_log(path: Path, report: RunRecovery) -> None:
    if not path.exists():
        report.note(path.name, False, "missing")
        return
    try:
        result = recover_mcap(path)
    except NotMcapError as exc:
        report.note(path.name, False, str(exc))
        return
    if result.valid:
        report.note(path.name, True, f"valid ({result.messages} messages)")
    else:
        report.note(
            path.name,
            True,
            f"cut off ({result.stopped_by}); {result.messages} messages recovered, "
            f"the original kept as {result.partial.name if result.partial else '?'}",
        )


def _rebuild_metrics(folder: Path, name: str, report: RunRecovery, states_end: float | None) -> None:
    path = folder / name
    snapshot, state = _load_json(path)
    journal = folder / "events.jsonl"
    if snapshot is not None and snapshot.get("complete", True) is True:
        stopped = snapshot.get("interrupted") and (
            f"the run was stopped: {snapshot['error']}" if snapshot.get("error") else "the run was stopped"
        )
        report.note(name, True, f"complete ({stopped})" if stopped else "complete")
        return
    events, bad = _read_events(journal) if journal.exists() else ([], 0)
    if snapshot is None and not journal.exists():
        report.note(name, False, f"{state}, and no events.jsonl to rebuild it from")
        return
    metrics: dict[str, Any] = dict(snapshot or {})
    base = (
        f"snapshot at t={metrics.get('duration_s', metrics.get('duration', 0.0)):.1f} s"
        if snapshot is not None
        else f"no snapshot ({state})"
    )
    if journal.exists():
        metrics["events"] = events
    metrics["complete"] = False
    metrics["interrupted"] = True
    metrics["recovered"] = True
    metrics.setdefault("error", "the run was killed before it wrote its results")
    if states_end is not None:
        metrics["states_end_s"] = states_end
    atomic_write_text(path, json.dumps(metrics, indent=2, default=float) + "\n")
    extra = (
        f", {len(events)} events from events.jsonl" + (f" ({bad} unreadable line(s) skipped)" if bad else "")
        if journal.exists()
        else ""
    )
    report.note(name, True, f"rebuilt from the {base}{extra}")


def recover_run(folder: str | Path) -> list[RunRecovery]:
    """Check and repair a run folder (and the vehicle folders of a fleet run).

    Returns:
        One report for the folder and one per vehicle folder found in it.

    """
    root = Path(folder)
    reports = []
    folders = [root] + sorted(
        p for p in root.iterdir() if p.is_dir() and ((p / "metrics.json").exists() or (p / "events.jsonl").exists())
    )
    for run in folders:
        report = RunRecovery(run)
        if (run / "log.mcap").exists() or run == root and (run / "metrics.json").exists():
            _check_log(run / "log.mcap", report)
        states_end = (
            _check_states(run / "states.npz", report)
            if (run / "states.npz").exists() or (run / "metrics.json").exists()
            else None
        )
        if (run / "summary.json").exists():
            _rebuild_metrics(run, "summary.json", report, states_end)
        if (run / "metrics.json").exists() or (run / "events.jsonl").exists():
            _rebuild_metrics(run, "metrics.json", report, states_end)
            _check_map(run / "map.bt", report)
        if (run / "fleet_metrics.json").exists():
            _rebuild_metrics(run, "fleet_metrics.json", report, None)
        if report.findings:
            reports.append(report)
    return reports
