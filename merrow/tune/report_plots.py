"""merrow's plots of a tuning run's held-out suite: each case's metrics and tracking error, default against tuned.

The cases of the default and the tuned run are matched by id; the series are read from
each run's ``merrow check`` folder (``cases/<case_id>/series.npz``). Drawn on
:class:`matplotlib.figure.Figure` directly (no pyplot, nothing to close), with a fixed
layout.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from merrow.tune.scores import CaseScore
from merrow.tune.summary import TuningSummary

__all__ = [
    "TRACKING_PANELS",
    "Image",
    "figure_png",
    "heldout_cases",
    "heldout_png",
    "objective_metrics",
    "plain",
    "tracking_png",
]

TRACKING_PANELS = 12
"""Held-out cases drawn in ``tracking.png`` at most (the first ones of the suite)."""

Image = tuple[bytes | None, str]
"""A plot as a PNG, or None and why there is none."""


def plain(text: object, limit: int = 40) -> str:
    """Text for a plot label: printable, shortened."""
    clean = "".join(c if c.isprintable() else "?" for c in str(text))
    return clean if len(clean) <= limit else clean[: limit - 1] + "\u2026"


def _metric(label: str) -> str:
    """The case metric of an objective label (``mean tracking_rms`` -> ``tracking_rms``)."""
    return label.split(" ", 1)[-1]


def objective_metrics(summary: TuningSummary) -> list[str]:
    """The case metrics of the objectives, each once."""
    return list(dict.fromkeys(_metric(label) for label in summary.objective_labels))


def figure_png(figure: Any) -> bytes:
    """The figure as a PNG."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()


def heldout_cases(summary: TuningSummary) -> list[tuple[str, str, CaseScore | None, CaseScore | None]]:
    """(case id, name, default score, tuned score) of every held-out case, matched by id."""
    default = {case.case_id: case for case in summary.heldout.default.cases}
    tuned = {case.case_id: case for case in summary.heldout.tuned.cases}
    ids = list(dict.fromkeys([*default, *tuned]))
    return [(i, (default.get(i) or tuned[i]).name, default.get(i), tuned.get(i)) for i in ids]


def heldout_png(summary: TuningSummary) -> Image:
    """Grouped bars of each objective metric per held-out case, default against tuned; failing cases hatched."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    cases = heldout_cases(summary)
    names = objective_metrics(summary)
    if not cases:
        return None, "the held-out suite has no case"
    x = np.arange(len(cases))
    height = 2.4 * len(names) + 1.6
    figure = Figure(figsize=(max(6.0, 1.1 * len(cases) + 2.0), height), dpi=80)
    rows = figure.subplots(len(names), 1, squeeze=False, sharex=True)[:, 0]
    figure.subplots_adjust(left=0.1, right=0.97, bottom=1.2 / height, top=1 - 0.4 / height, hspace=0.15)
    for axes, metric in zip(rows, names, strict=True):
        for offset, run, colour in ((-0.2, 2, "tab:gray"), (0.2, 3, "tab:blue")):
            for position, case in zip(x + offset, cases, strict=True):
                score: CaseScore | None = case[run]  # type: ignore[assignment]
                value = None if score is None else score.metrics.get(metric)
                failing = score is not None and not score.as_expected
                if value is None or not math.isfinite(value):
                    ink = "tab:red" if failing else "black"
                    axes.text(position, 0.0, "n/a", ha="center", va="bottom", fontsize=8, color=ink)
                    continue
                axes.bar(
                    position,
                    value,
                    width=0.38,
                    color=colour,
                    hatch="//" if failing else None,
                    edgecolor="tab:red" if failing else colour,
                    linewidth=1.5 if failing else 0.5,
                )
        axes.set_xlim(-0.6, len(cases) - 0.4)
        axes.set_ylabel(plain(metric))
        axes.set_xticks(x, [plain(case[1], 24) for case in cases], rotation=25, ha="right", parse_math=False)
        axes.grid(axis="y", alpha=0.3)
    rows[0].set_title("Held-out cases: default against tuned", loc="left")
    rows[0].legend(
        handles=[
            Patch(color="tab:gray", label="default"),
            Patch(color="tab:blue", label="tuned"),
            Patch(facecolor="white", edgecolor="tab:red", hatch="//", label="not as expected"),
        ],
        fontsize=8,
        loc="best",
    )
    return figure_png(figure), ""


def tracking_series(folder: Path, case_id: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The times and tracking error of a case in a run's folder; None if it did not fly."""
    from merrow.check.runner import SERIES_NAME

    try:
        with np.load(Path(folder) / "cases" / case_id / SERIES_NAME, allow_pickle=False) as data:
            t = np.asarray(data["t"], dtype=float).reshape(-1)
            error = np.asarray(data["tracking_error"], dtype=float).reshape(-1)
    except (OSError, KeyError, ValueError):
        return None
    return (t, error) if len(t) and len(t) == len(error) else None


def tracking_png(summary: TuningSummary) -> Image:
    """The tracking error over time per held-out case (at most :data:`TRACKING_PANELS`), default against tuned."""
    from matplotlib.figure import Figure

    cases = heldout_cases(summary)
    if not cases:
        return None, "the held-out suite has no case"
    shown = cases[:TRACKING_PANELS]
    columns = min(3, len(shown))
    lines = math.ceil(len(shown) / columns)
    figure = Figure(figsize=(4.6 * columns, 2.9 * lines), dpi=80)
    panels = figure.subplots(lines, columns, squeeze=False).reshape(-1)
    figure.subplots_adjust(left=0.08, right=0.98, bottom=0.5 / (2.9 * lines), top=1 - 0.3 / (2.9 * lines))
    figure.subplots_adjust(wspace=0.3, hspace=0.55)
    held = summary.heldout
    runs = (("default", held.default_folder, "tab:gray"), ("tuned", held.tuned_folder, "tab:blue"))
    grounded = []
    for axes, (case_id, name, *_) in zip(panels, shown, strict=False):
        missing = []
        for label, folder, colour in runs:
            series = tracking_series(folder, case_id)
            if series is None:
                missing.append(label)
                continue
            axes.plot(*series, color=colour, lw=1.0, label=label)
        if missing:
            grounded.append(f"{name} ({' and '.join(missing)})")
            text = "did not fly" if len(missing) == len(runs) else f"{' and '.join(missing)}: did not fly"
            axes.text(0.5, 0.5, text, transform=axes.transAxes, ha="center", va="center", color="tab:red")
        if len(missing) < len(runs):
            axes.legend(fontsize=7, loc="upper right")
        axes.set_title(plain(name), fontsize=9, parse_math=False)
        axes.set(xlabel="t (s)", ylabel="tracking error (m)")
    for axes in panels[len(shown) :]:
        axes.set_axis_off()
    notes = [f"the first {len(shown)} of {len(cases)} held-out cases"] if len(cases) > len(shown) else []
    if grounded:
        notes.append("did not fly: " + ", ".join(grounded))
    return figure_png(figure), "; ".join(notes)
