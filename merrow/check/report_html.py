"""The self-contained HTML report of a suite run, with the plots of every case.

One file, no external resource (inline CSS, plots as base64 PNGs), so it can be attached
to a CI run or mailed. Each case that flew gets four plots from its series
(:data:`~merrow.check.case.SERIES_KEYS`): the top view and the depth of the trajectory
against the reference, coloured by the clearance to the structures; the tracking (and
estimate) error over time; the thruster commands over time with the saturated stretches
shaded. A case that did not fly shows its reason instead. The plots are drawn where the
case ran (:func:`write_plots`, so in parallel) and kept beside its result as ``plots.png``;
the report draws those that are missing.

Every string from the suite or the results is HTML-escaped.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from merrow.check.case import CaseResult
from merrow.check.reports import format_value, totals

__all__ = ["PLOT_FILE", "REPORT_CSS", "case_plots", "escape_html", "html_report", "write_plots"]

PLOT_FILE = "plots.png"
"""A case's plots in its folder (PNG)."""

_MAX_POINTS = 4000  # per plotted line: enough for the eye, small enough for a report of hundreds of cases

REPORT_CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin: 0.8em 0; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; font-size: 0.92em; }
th { background: #f2f2f2; }
td.num { text-align: right; }
.ok { color: #176b2c; font-weight: 600; }
.bad { color: #b00020; font-weight: 600; }
tr.unexpected { background: #fde8ea; }
section { border-top: 2px solid #ddd; margin-top: 1.5em; padding-top: 0.5em; }
img { max-width: 100%; height: auto; }
.reason { font-family: ui-monospace, monospace; }
.noflight { background: #fff6e0; padding: 0.6em; }
"""


def escape_html(text: object) -> str:
    """Escaped text; a control character (not allowed in HTML) shows as ``?``."""
    return html.escape("".join(c if c.isprintable() or c in "\n\t" else "?" for c in str(text)), quote=True)


def _expectation(result: CaseResult) -> str:
    if result.expect == "pass":
        return "pass"
    return f"fail ({result.expect_reason})" if result.expect_reason else "fail"


def _thin(array: np.ndarray, count: int) -> np.ndarray:
    if len(array) <= _MAX_POINTS:
        return array
    return array[np.linspace(0, count - 1, _MAX_POINTS).astype(int)]


def _coloured_line(axes: Any, x: np.ndarray, y: np.ndarray, colour: np.ndarray | None, norm: Any) -> Any:
    """A line through (x, y), coloured by ``colour`` (None: one colour); gives the mappable for a colour bar."""
    from matplotlib.collections import LineCollection

    if colour is None or len(x) < 2:
        axes.plot(x, y, color="tab:blue", lw=1.5, label="flown")
        return None
    points = np.column_stack([x, y]).reshape(-1, 1, 2)
    segments = list(np.concatenate([points[:-1], points[1:]], axis=1))
    lines = LineCollection(segments, cmap="viridis_r", norm=norm, linewidths=2.0, label="flown")
    lines.set_array(0.5 * (colour[:-1] + colour[1:]))
    axes.add_collection(lines)
    axes.autoscale_view()
    return lines


def case_plots(series: dict[str, np.ndarray], title: str, tracking_limit: float | None = None) -> bytes:
    """The four plots of one case from its series, as a PNG."""
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    t = np.asarray(series["t"], dtype=float)
    n = len(t)
    t = _thin(t, n)
    position = _thin(np.asarray(series["position"], dtype=float).reshape(n, 3), n)
    reference = _thin(np.asarray(series["reference"], dtype=float).reshape(n, 4), n)
    tracking = _thin(np.asarray(series["tracking_error"], dtype=float).reshape(n), n)
    estimate = _thin(np.asarray(series["estimate_error"], dtype=float).reshape(n), n)
    thrust = np.asarray(series["thrust"], dtype=float)
    thrust = _thin(thrust.reshape(n, -1) if n else thrust.reshape(0, 0), n)
    saturated = _thin(np.asarray(series["saturated"], dtype=bool).reshape(n), n)
    clearance_t = np.asarray(series["clearance_t"], dtype=float)
    clearance = np.asarray(series["clearance"], dtype=float)
    colour = None
    norm = None
    if len(clearance) and n:
        colour = np.interp(t, clearance_t, clearance)
        finite = colour[np.isfinite(colour)]
        if len(finite):
            norm = Normalize(vmin=max(float(finite.min()), 0.0), vmax=max(float(finite.max()), 1e-3))
        else:
            colour = None

    # A fixed layout: a layout engine would draw the figure twice (half the time of a report).
    figure = Figure(figsize=(14.0, 3.2), dpi=80)
    top, depth, error, force = figure.subplots(1, 4, gridspec_kw={"wspace": 0.45})
    figure.subplots_adjust(left=0.045, right=0.985, bottom=0.16, top=0.82)
    figure.suptitle("".join(c if c.isprintable() else "?" for c in title), fontsize=10, parse_math=False)
    # Top view: east to the right, north up.
    top.plot(reference[:, 1], reference[:, 0], "--", color="0.45", lw=1.0, label="reference")
    mappable = _coloured_line(top, position[:, 1], position[:, 0], colour, norm)
    if n:
        top.plot(position[0, 1], position[0, 0], "o", color="tab:green", ms=5, label="start")
        top.plot(position[-1, 1], position[-1, 0], "s", color="tab:red", ms=5, label="end")
    top.set_aspect("equal", adjustable="datalim")
    top.set(xlabel="east (m)", ylabel="north (m)", title="top view")
    top.legend(fontsize=7, loc="best")
    depth.plot(t, reference[:, 2], "--", color="0.45", lw=1.0, label="reference")
    _coloured_line(depth, t, position[:, 2], colour, norm)
    depth.invert_yaxis()
    depth.set(xlabel="t (s)", ylabel="depth (m)", title="depth")
    if mappable is not None:
        figure.colorbar(mappable, ax=depth, label="clearance (m)", fraction=0.08, pad=0.03)
    error.plot(t, tracking, color="tab:blue", lw=1.0, label="tracking")
    if np.any(estimate != 0):
        error.plot(t, estimate, color="tab:orange", lw=1.0, label="estimate")
    if tracking_limit is not None and np.isfinite(tracking_limit):
        error.axhline(tracking_limit, color="tab:red", ls=":", lw=1.0, label="limit")
    error.set(xlabel="t (s)", ylabel="error (m)", title="tracking error")
    error.legend(fontsize=7, loc="best")
    if thrust.size:
        force.plot(t, thrust, lw=0.7)
    if saturated.any():
        low, high = force.get_ylim()
        force.fill_between(t, low, high, where=saturated, color="tab:red", alpha=0.25, lw=0, label="saturated")
        force.set_ylim(low, high)
        force.legend(fontsize=7, loc="best")
    fraction = float(saturated.mean()) if n else 0.0
    force.set(xlabel="t (s)", ylabel="thrust (N)", title=f"thrusters (saturated {100 * fraction:.0f} %)")
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()


def write_plots(result: CaseResult, folder: Path) -> bytes:
    """Draw a case's plots from the series in its folder and keep them there as ``plots.png``.

    Raises:
        OSError, ValueError, KeyError: The series is missing or not readable.
    """
    from merrow.check.execute import write_atomic

    if result.series is None:
        raise ValueError("the case did not fly")
    with np.load(folder / result.series, allow_pickle=False) as data:
        series = {key: data[key] for key in data.files}
    limit = next((c.threshold for c in result.criteria if c.name == "tracking_max_error"), None)
    png = case_plots(series, result.name, limit)
    try:
        write_atomic(folder / PLOT_FILE, png)
    except OSError:
        pass  # a read-only run folder still gets its report
    return png


def _plots_png(result: CaseResult, folder: Path) -> tuple[bytes | None, str]:
    """The case's plots (kept beside its result; drawn if missing) or why there are none.

    A case's folder is emptied whenever the case runs again, so kept plots are of its result.
    """
    if result.series is None:
        return None, "did not fly"
    plot = folder / PLOT_FILE
    try:
        if plot.is_file():
            return plot.read_bytes(), ""
        return write_plots(result, folder), ""
    except (OSError, ValueError, KeyError) as exc:
        return None, f"series not readable ({type(exc).__name__}: {exc})"


def _verdict_cell(result: CaseResult) -> str:
    css = "ok" if result.verdict == "passed" else "bad"
    return f'<td class="{css}">{escape_html(result.verdict)}</td>'


def _case_section(result: CaseResult, out: Path, anchor: str) -> str:
    png, why = _plots_png(result, out / "cases" / result.case_id)
    expected = (
        '<span class="ok">as expected</span>' if result.as_expected else '<span class="bad">NOT as expected</span>'
    )
    parts = [
        f'<section id="{anchor}">',
        f"<h2>{escape_html(result.name)}</h2>",
        f"<p>{escape_html(result.verdict)}"
        + (f' (<span class="reason">{escape_html(result.reason)}</span>)' if result.reason else "")
        + f"; expected {escape_html(_expectation(result))}: {expected}; {result.wall_time:.1f} s</p>",
    ]
    if result.message:
        parts.append(f"<p>{escape_html(result.message)}</p>")
    if result.criteria:
        parts.append("<table><tr><th>criterion</th><th>value</th><th>limit</th><th>met</th></tr>")
        for criterion in result.criteria:
            limit = ("&le; " if criterion.sense == "max" else "&ge; ") + escape_html(
                format_value(criterion.threshold, criterion.unit)
            )
            met = '<td class="ok">yes</td>' if criterion.passed else '<td class="bad">no</td>'
            parts.append(
                f"<tr><td>{escape_html(criterion.name)}</td>"
                f'<td class="num">{escape_html(format_value(criterion.value, criterion.unit))}'
                f'</td><td class="num">{limit}</td>{met}</tr>'
            )
        parts.append("</table>")
    if png is not None:
        encoded = base64.b64encode(png).decode("ascii")
        parts.append(f'<img src="data:image/png;base64,{encoded}" alt="plots of {escape_html(result.name)}">')
    else:
        reason = result.reason or "no series"
        parts.append(f'<p class="noflight">{escape_html(why)}: <span class="reason">{escape_html(reason)}</span></p>')
    parts.append("</section>")
    return "\n".join(parts)


def html_report(
    suite: str, results: Sequence[CaseResult], out: Path, reused: Collection[str] = (), wall_time: float | None = None
) -> str:
    """The self-contained HTML report of a run whose case folders are in ``out/cases/``."""
    out = Path(out)
    count = totals(results, reused)
    ok = count["unexpected"] == 0
    summary = "every case as expected" if ok else f"{count['unexpected']} case(s) NOT as expected"
    head = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        '<link rel="icon" href="data:,">',
        f"<title>merrow check: {escape_html(suite)}</title>",
        f"<style>{REPORT_CSS}</style></head><body>",
        f'<h1>Suite {escape_html(suite)}: <span class="{"ok" if ok else "bad"}">{escape_html(summary)}</span></h1>',
        "<table><tr><th>cases</th><th>passed</th><th>failed</th><th>as expected</th><th>unexpected</th>"
        "<th>reused</th><th>wall time</th></tr>",
        "<tr>"
        + "".join(
            f'<td class="num">{count[key]}</td>'
            for key in ("cases", "passed", "failed", "as_expected", "unexpected", "reused")
        )
        + f'<td class="num">{escape_html(format_value(wall_time, "s"))}</td></tr></table>',
        "<table><tr><th>case</th><th>verdict</th><th>expected</th><th>as expected</th><th>reason</th>"
        "<th>message</th></tr>",
    ]
    sections = []
    for number, result in enumerate(results):
        anchor = f"case-{number}"
        css = "" if result.as_expected else ' class="unexpected"'
        expected = '<td class="ok">yes</td>' if result.as_expected else '<td class="bad">no</td>'
        head.append(
            f'<tr{css}><td><a href="#{anchor}">{escape_html(result.name)}</a></td>{_verdict_cell(result)}'
            f"<td>{escape_html(_expectation(result))}</td>{expected}"
            f'<td class="reason">{escape_html(result.reason or "-")}</td><td>{escape_html(result.message)}</td></tr>'
        )
        sections.append(_case_section(result, out, anchor))
    head.append("</table>")
    return "\n".join(head + sections + ["</body></html>"]) + "\n"
