"""The report of a tuning run: Optuna's plots of the study beside merrow's of the held-out suite.

:func:`write_report` writes the plots as PNG files into ``out/report/`` and one
self-contained ``out/report.html`` (inline CSS, the plots as base64 PNGs, every string
from the study or the summary HTML-escaped), as ``merrow check`` does:

- ``history.png``: each objective over the trials (Optuna's optimisation history), with
  the baseline trial (the vehicle file's own values) and the chosen trial marked;
- ``importances.png``: how much each parameter mattered, per objective, by PED-ANOVA
  (Optuna's fANOVA and mean-decrease-impurity evaluators need scikit-learn);
- ``pareto.png``: with several objectives, the Pareto front, the trials that missed a
  constraint, and the chosen trial;
- ``heldout.png``: each held-out case's objective metrics, default against tuned;
- ``tracking.png``: the tracking error over time of the held-out cases, default against tuned.

A plot that cannot be drawn (too few trials, no held-out case) is left out with the reason
in the HTML.
"""

from __future__ import annotations

import base64
import io
import math
import shlex
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import optuna

from merrow.check.report_html import REPORT_CSS, escape_html
from merrow.check.reports import format_value
from merrow.tune.report_plots import Image, heldout_cases, heldout_png, objective_metrics, plain, tracking_png
from merrow.tune.summary import TuningSummary

__all__ = ["REPORT_DIR", "REPORT_FILE", "write_report"]

REPORT_FILE = "report.html"
"""The report in the output folder."""

REPORT_DIR = "report"
"""The folder of the report's PNG files, in the output folder."""

_EXTRA_CSS = """
.note { background: #fff6e0; padding: 0.6em; }
code { font-family: ui-monospace, monospace; }
"""


def _complete(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    return study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))


def _stack(images: Sequence[np.ndarray]) -> bytes:
    """The RGBA images one above the other (padded white to the widest), as a PNG."""
    from matplotlib.image import imsave

    width = max(image.shape[1] for image in images)
    padded = [np.pad(image, ((0, 0), (0, width - image.shape[1]), (0, 0)), constant_values=255) for image in images]
    buffer = io.BytesIO()
    imsave(buffer, np.concatenate(padded, axis=0), format="png")
    return buffer.getvalue()


@contextmanager
def _optuna_plots() -> Iterator[list[np.ndarray]]:
    """Draw Optuna's (pyplot) plots: their style reset afterwards, every figure closed, their pixels collected."""
    import matplotlib
    import matplotlib.pyplot as plt

    if matplotlib.get_backend().lower() != "agg":
        plt.switch_backend("Agg")
    images: list[np.ndarray] = []
    before = set(plt.get_fignums())
    try:
        with matplotlib.rc_context(), warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            yield images
    finally:
        for number in set(plt.get_fignums()) - before:
            plt.close(number)


def _pixels(axes: Any, title: str, left: float = 0.1) -> np.ndarray:
    figure = axes.figure
    figure.set_size_inches(8.0, 4.2)
    figure.set_dpi(80)
    axes.set_title("")
    axes.set_title("", loc="left")
    figure.suptitle(plain(title, 90), x=0.01, ha="left", fontsize=11, parse_math=False)
    # A fixed layout: a layout engine would draw the figure once more.
    figure.subplots_adjust(left=left, right=0.97, bottom=0.13, top=0.89)
    figure.canvas.draw()
    return np.asarray(figure.canvas.buffer_rgba()).copy()


def _objective(index: int, sign: float = 1.0) -> Callable[[optuna.trial.FrozenTrial], float]:
    """Optuna's ``target`` of one objective (times ``sign``)."""

    def target(trial: optuna.trial.FrozenTrial) -> float:
        return sign * trial.values[index]

    return target


def _mark(axes: Any, coords: Sequence[float] | None, **style: Any) -> None:
    if coords is not None:
        axes.scatter(*[[value] for value in coords], zorder=5, **style)


def _coords(trial: optuna.trial.FrozenTrial | None, *indices: int) -> list[float] | None:
    """The trial's objective values of ``indices`` (-1: its number); None without values."""
    if trial is None or trial.values is None:
        return None
    return [float(trial.number) if i < 0 else trial.values[i] for i in indices]


def _history(study: optuna.Study, summary: TuningSummary, baseline: Any, chosen: Any) -> Image:
    from optuna.visualization.matplotlib import plot_optimization_history

    if not _complete(study):
        return None, "no trial completed"
    labels = summary.objective_labels
    with _optuna_plots() as images:
        for index, label in enumerate(labels):
            target = None if len(labels) == 1 else _objective(index)
            axes = plot_optimization_history(study, target=target, target_name=label)
            if baseline is not None:
                _mark(
                    axes,
                    _coords(baseline, -1, index),
                    marker="D",
                    s=70,
                    color="black",
                    label=f"baseline (trial {baseline.number})",
                )
            _mark(
                axes,
                _coords(chosen, -1, index),
                marker="*",
                s=220,
                color="tab:red",
                label=f"chosen (trial {summary.trial})",
            )
            axes.legend(loc="best", fontsize=8)
            images.append(_pixels(axes, f"Optimisation history: {label}"))
    return _stack(images), ""


def _importances(study: optuna.Study, summary: TuningSummary) -> Image:
    from optuna.visualization.matplotlib import plot_param_importances

    complete = _complete(study)
    notes = []
    with _optuna_plots() as images:
        for index, label in enumerate(summary.objective_labels):
            values = [t.values[index] for t in complete if t.values is not None and math.isfinite(t.values[index])]
            if len(values) < 2:
                notes.append(f"{label}: needs two complete trials, the study has {len(values)}")
                continue
            if max(values) == min(values):
                notes.append(f"{label}: every complete trial gave the same value")
                continue
            # PED-ANOVA takes lower as better when given a target.
            sign = -1.0 if study.directions[index] == optuna.study.StudyDirection.MAXIMIZE else 1.0
            warnings.filterwarnings("ignore", message=".*computes the importances of params", category=UserWarning)
            try:
                axes = plot_param_importances(
                    study,
                    evaluator=optuna.importance.PedAnovaImportanceEvaluator(),
                    target=_objective(index, sign),
                    target_name=label,
                )
            except (ValueError, RuntimeError) as exc:
                notes.append(f"{label}: {type(exc).__name__}: {exc}")
                continue
            left = min(0.45, 0.09 + 0.011 * max(len(name) for trial in complete for name in trial.params))
            images.append(_pixels(axes, f"Parameter importances (PED-ANOVA): {label}", left))
    return (_stack(images) if images else None), "; ".join(notes)


def _pareto(study: optuna.Study, summary: TuningSummary, chosen: Any) -> Image:
    from optuna.visualization.matplotlib import plot_pareto_front

    labels = list(summary.objective_labels)
    if len(labels) < 2:
        return None, ""
    complete = _complete(study)
    if not complete:
        return None, "no trial completed"
    options: dict[str, Any] = {}
    note = ""
    if len(labels) > 3:
        options["targets"] = lambda t: t.values[:2]
        labels = labels[:2]
        note = "the first two objectives of several"
    with _optuna_plots() as images:  # the constraints each trial set are drawn (infeasible trials apart)
        axes = plot_pareto_front(study, target_names=[plain(label) for label in labels], **options)
        _mark(
            axes,
            _coords(chosen, *range(len(labels))),
            marker="*",
            s=260,
            color="tab:red",
            edgecolors="black",
            label=f"chosen (trial {summary.trial})",
        )
        axes.legend(loc="best", fontsize=8)
        images.append(_pixels(axes, "Pareto front of the complete trials"))
    return _stack(images), note


def _num(value: float | None) -> str:
    return f'<td class="num">{escape_html(format_value(value))}</td>'


def _ratio_cell(value: float | None, direction: str) -> str:
    if value is None:
        return '<td class="num">-</td>'
    better = value < 1 if direction == "minimize" else value > 1
    css = "ok" if better else ("" if value == 1 else "bad")
    return f'<td class="num {css}">{escape_html(f"{value:.3g}")}</td>'


def _at(values: Sequence[float | None] | None, index: int) -> float | None:
    return values[index] if values is not None and index < len(values) else None


def _summary_tables(summary: TuningSummary, baseline: Any) -> list[str]:
    held = summary.heldout
    chosen = f"{summary.trial}"
    if baseline is not None and baseline.number == summary.trial:
        chosen += " (the baseline: the vehicle file's own values)"
    parts = [
        "<table><tr><th>trials complete</th><th>pruned</th><th>failed</th><th>chosen trial</th><th>seed</th>"
        "<th>held-out failing cases, default</th><th>tuned</th></tr>",
        f'<tr><td class="num">{summary.trials_complete}</td><td class="num">{summary.trials_pruned}</td>'
        f'<td class="num">{summary.trials_failed}</td><td>{escape_html(chosen)}</td>'
        f'<td class="num">{escape_html(summary.seed)}</td>'
        f'<td class="num {"ok" if held.default.failing == 0 else "bad"}">{held.default.failing}</td>'
        f'<td class="num {"ok" if held.tuned.failing == 0 else "bad"}">{held.tuned.failing}</td></tr></table>',
        "<table><tr><th>objective</th><th>direction</th><th>training, default</th><th>training, tuned</th>"
        "<th>held-out, default</th><th>held-out, tuned</th><th>held-out tuned / default</th></tr>",
    ]
    for index, label in enumerate(summary.objective_labels):
        direction = summary.directions[index] if index < len(summary.directions) else "minimize"
        parts.append(
            f"<tr><td>{escape_html(label)}</td><td>{escape_html(direction)}</td>"
            f"{_num(_at(summary.training_default, index))}"
            f"{_num(_at(summary.training_tuned, index))}{_num(_at(held.default.objectives, index))}"
            f"{_num(_at(held.tuned.objectives, index))}{_ratio_cell(_at(summary.improvement, index), direction)}</tr>"
        )
    parts.append("</table>")
    if summary.constraint_labels:
        parts.append("<table><tr><th>constraint</th><th>held-out, default</th><th>held-out, tuned</th></tr>")
        for index, label in enumerate(summary.constraint_labels):
            cells = []
            for value in (_at(held.default.constraints, index), _at(held.tuned.constraints, index)):
                text = "-" if value is None else ("met" if value <= 0 else f"missed by {format_value(value)}")
                css = "" if value is None else ("ok" if value <= 0 else "bad")
                cells.append(f'<td class="{css}">{escape_html(text)}</td>')
            parts.append(f"<tr><td>{escape_html(label)}</td>{''.join(cells)}</tr>")
        parts.append("</table>")
    parts.append("<h2>Parameters</h2><table><tr><th>parameter</th><th>default</th><th>tuned</th></tr>")
    for name in summary.parameter_labels:
        values = [summary.defaults.get(name), summary.params.get(name)]
        # Enough digits to copy a tuned value into a vehicle file.
        text = "".join(f'<td class="num">{"-" if v is None else escape_html(f"{v:.6g}")}</td>' for v in values)
        parts.append(f"<tr><td>{escape_html(name)}</td>{text}</tr>")
    parts.append("</table>")
    return parts


def _cases_table(summary: TuningSummary) -> list[str]:
    names = objective_metrics(summary)
    header = "".join(f"<th>{escape_html(metric)}, default</th><th>tuned</th>" for metric in names)
    parts = [
        "<section><h2>Held-out cases</h2>",
        f"<table><tr><th>case</th><th>verdict, default</th><th>tuned</th>{header}</tr>",
    ]
    for _, name, default, tuned in heldout_cases(summary):
        cells = [f"<td>{escape_html(name)}</td>"]
        for score in (default, tuned):
            if score is None:
                cells.append("<td>not flown</td>")
                continue
            css = "ok" if score.as_expected else "bad"
            reason = f" ({score.reason})" if score.reason else ""
            cells.append(f'<td class="{css}">{escape_html(score.verdict + reason)}</td>')
        for metric in names:
            cells += [_num(None if s is None else s.metrics.get(metric)) for s in (default, tuned)]
        unexpected = any(s is not None and not s.as_expected for s in (default, tuned))
        row = '<tr class="unexpected">' if unexpected else "<tr>"
        parts.append(f"{row}{''.join(cells)}</tr>")
    parts.append("</table></section>")
    return parts


def _image_section(title: str, name: str, image: Image) -> str:
    png, note = image
    parts = [f"<section><h2>{escape_html(title)}</h2>"]
    if note:
        parts.append(f'<p class="note">{escape_html(note)}</p>')
    if png is not None:
        encoded = base64.b64encode(png).decode("ascii")
        parts.append(f'<img src="data:image/png;base64,{encoded}" alt="{escape_html(name)}">')
    parts.append("</section>")
    return "\n".join(parts)


def _writer(data: bytes) -> Callable[[BinaryIO], object]:
    return lambda handle: handle.write(data)


def write_report(out: Path, study: optuna.Study, summary: TuningSummary) -> Path:
    """Write ``out/report/*.png`` and the self-contained ``out/report.html``; gives the HTML's path."""
    from merrow.sim.run_files import atomic_write

    out = Path(out)
    folder = out / REPORT_DIR
    folder.mkdir(parents=True, exist_ok=True)
    complete = _complete(study)
    baseline = next((t for t in complete if t.user_attrs.get("baseline") is True), None)
    chosen = next((t for t in complete if t.number == summary.trial), None)
    images = [
        ("Optimisation history", "history.png", _history(study, summary, baseline, chosen)),
        ("Parameter importances", "importances.png", _importances(study, summary)),
        ("Pareto front", "pareto.png", _pareto(study, summary, chosen)),
        ("Held-out metrics", "heldout.png", heldout_png(summary)),
        ("Held-out tracking error", "tracking.png", tracking_png(summary)),
    ]
    sections = []
    for title, name, image in images:
        png, note = image
        if png is not None:
            atomic_write(folder / name, _writer(png))
        if png is not None or note:
            sections.append(_image_section(title, name, image))
    dashboard = f"optuna-dashboard {shlex.quote(summary.storage)}"
    body = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        '<link rel="icon" href="data:,">',
        f"<title>merrow tune: {escape_html(summary.name)}</title>",
        f"<style>{REPORT_CSS}{_EXTRA_CSS}</style></head><body>",
        f"<h1>Study {escape_html(summary.name)}</h1>",
        f"<p>merrow {escape_html(summary.version)}; study storage <code>{escape_html(summary.storage)}</code>; "
        "open the study in "
        f"optuna-dashboard with <code>{escape_html(dashboard)}</code></p>",
        *_summary_tables(summary, baseline),
        *sections,
        *_cases_table(summary),
        "</body></html>",
    ]
    path = out / REPORT_FILE
    text = "\n".join(body) + "\n"
    atomic_write(path, _writer(text.encode()))
    return path
