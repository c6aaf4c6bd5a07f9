"""The reports of a suite run: ``report.json``, ``junit.xml``, ``report.md`` and ``report.html``.

Every report is made from the results alone (and, for the HTML plots, the series beside
them), so it can be made again from a run's folder. The verdict a CI acts on is
``as_expected``: a case that must fail and fails with its expected reason is a pass of
the suite; a case whose outcome is not what it expects is a JUnit ``<failure>``.

``report.json``::

    {"suite": NAME, "totals": {"cases", "passed", "failed", "as_expected", "unexpected", "reused"},
     "wall_time": s, "cases": [{"case_id", "name", "folder", "verdict", "reason", "message",
       "expect", "expect_reason", "as_expected", "reused", "wall_time", "series",
       "criteria": [{"name", "value", "threshold", "passed", "unit", "sense"}], "spec": {...}}]}
"""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Any

from merrow.check.case import CaseResult, Criterion

__all__ = [
    "REPORT_FILES",
    "format_value",
    "junit_xml",
    "key_values",
    "markdown_report",
    "remove_reports",
    "report_data",
    "totals",
    "write_reports",
]

REPORT_FILES = ("report.json", "junit.xml", "report.md", "report.html")
"""The report files of a suite's output folder."""

# Characters XML 1.0 cannot carry at all (a message may quote binary output).
_NOT_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")


def totals(results: Sequence[CaseResult], reused: Collection[str] = ()) -> dict[str, int]:
    """Counts of a run: cases, passed, failed, as_expected, unexpected, reused."""
    passed = sum(result.verdict == "passed" for result in results)
    expected = sum(result.as_expected for result in results)
    return {
        "cases": len(results),
        "passed": passed,
        "failed": len(results) - passed,
        "as_expected": expected,
        "unexpected": len(results) - expected,
        "reused": sum(result.case_id in reused for result in results),
    }


def report_data(
    suite: str, results: Sequence[CaseResult], reused: Collection[str] = (), wall_time: float | None = None
) -> dict[str, Any]:
    """The content of ``report.json`` (see the module docstring)."""
    cases = []
    for result in results:
        entry = result.to_json()
        entry["criteria"] = [_criterion(criterion) for criterion in result.criteria]
        entry["reused"] = result.case_id in reused
        entry["folder"] = f"cases/{result.case_id}"
        cases.append(entry)
    data = {"suite": suite, "totals": totals(results, reused), "wall_time": wall_time, "cases": cases}
    finite: dict[str, Any] = _finite(data)
    return finite


def _criterion(criterion: Criterion) -> dict[str, Any]:
    return {
        "name": criterion.name,
        "value": criterion.value,
        "threshold": criterion.threshold,
        "passed": criterion.passed,
        "unit": criterion.unit,
        "sense": criterion.sense,
    }


def _finite(data: Any) -> Any:
    """``data`` with every inf or nan as the string ``inf``, ``-inf`` or ``nan`` (JSON has none)."""
    if isinstance(data, float) and not math.isfinite(data):
        return str(data)
    if isinstance(data, dict):
        return {key: _finite(value) for key, value in data.items()}
    if isinstance(data, (list, tuple)):
        return [_finite(value) for value in data]
    return data


def format_value(value: float | None, unit: str = "") -> str:
    """A measured value for a person: 3 significant digits and its unit; ``-`` when not measured."""
    if value is None:
        return "-"
    text = f"{value:.3g}"
    return f"{text} {unit}" if unit and unit != "1" else text


def _expectation(result: CaseResult) -> str:
    if result.expect == "pass":
        return "pass"
    return f"fail ({result.expect_reason})" if result.expect_reason else "fail"


def _xml_text(text: str) -> str:
    return _NOT_XML.sub("?", text)


def _details(result: CaseResult) -> str:
    lines = [f"{result.name}: {result.verdict}" + (f" ({result.reason})" if result.reason else "")]
    lines.append(f"expected: {_expectation(result)}")
    if result.message:
        lines.append(result.message)
    for criterion in result.criteria:
        mark = "ok  " if criterion.passed else "MISS"
        limit = "<=" if criterion.sense == "max" else ">="
        lines.append(
            f"{mark} {criterion.name} = {format_value(criterion.value, criterion.unit)} "
            f"(limit {limit} {format_value(criterion.threshold, criterion.unit)})"
        )
    return "\n".join(lines)


def junit_xml(suite: str, results: Sequence[CaseResult], wall_time: float | None = None) -> str:
    """JUnit XML: one testsuite named after the suite, one testcase per case (classname: the suite).

    A case whose outcome is not as expected is a ``<failure>`` (type: its reason, or
    ``unexpected_pass``); an expected failure passes and says so in its ``system-out``.
    """
    unexpected = sum(not result.as_expected for result in results)
    total_time = wall_time if wall_time is not None else sum(result.wall_time for result in results)
    root = ET.Element("testsuites", name=_xml_text(suite), tests=str(len(results)), failures=str(unexpected))
    root.set("errors", "0")
    root.set("time", f"{total_time:.3f}")
    node = ET.SubElement(root, "testsuite", name=_xml_text(suite), tests=str(len(results)))
    node.set("failures", str(unexpected))
    node.set("errors", "0")
    node.set("skipped", "0")
    node.set("time", f"{total_time:.3f}")
    for result in results:
        case = ET.SubElement(node, "testcase", classname=_xml_text(suite), name=_xml_text(result.name))
        case.set("time", f"{result.wall_time:.3f}")
        details = _xml_text(_details(result))
        if not result.as_expected:
            if result.verdict == "passed":
                kind, message = "unexpected_pass", f"passed, but expected {_expectation(result)}"
            else:
                kind = result.reason or "failed"
                message = f"{result.reason}: {result.message}" if result.message else kind
            failure = ET.SubElement(case, "failure", message=_xml_text(message), type=_xml_text(kind))
            failure.text = details
        elif result.verdict == "failed":
            ET.SubElement(case, "system-out").text = f"failed as expected ({result.reason})\n{details}"
        else:
            ET.SubElement(case, "system-out").text = details
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def _cell(text: str) -> str:
    """Text safe in a Markdown table cell (no pipe, no line break, no inline HTML)."""
    text = "".join(c if c.isprintable() else "?" for c in " ".join(text.split()))
    for char in "\\|<>*_`[]":
        text = text.replace(char, "\\" + char)
    return text


def key_values(result: CaseResult) -> str:
    """The criteria of a result in one line, the missed ones first (``MISS``)."""
    ordered = sorted(result.criteria, key=lambda criterion: criterion.passed)
    parts = [
        ("MISS " if not criterion.passed else "") + f"{criterion.name} {format_value(criterion.value, criterion.unit)}"
        for criterion in ordered
    ]
    return ", ".join(parts) if parts else "-"


def markdown_report(
    suite: str, results: Sequence[CaseResult], reused: Collection[str] = (), wall_time: float | None = None
) -> str:
    """A Markdown report: the totals, then one row per case (name, verdict, expected, reason, key values)."""
    count = totals(results, reused)
    verdict = "every case as expected" if count["unexpected"] == 0 else f"{count['unexpected']} case(s) NOT as expected"
    lines = [
        f"# Suite {_cell(suite)}: {verdict}",
        "",
        "| cases | passed | failed | as expected | unexpected | reused | wall time |",
        "|---:|---:|---:|---:|---:|---:|---:|",
        f"| {count['cases']} | {count['passed']} | {count['failed']} | {count['as_expected']} | "
        f"{count['unexpected']} | {count['reused']} | {format_value(wall_time, 's')} |",
        "",
        "| case | verdict | expected | as expected | reason | key values |",
        "|---|---|---|---|---|---|",
    ]
    for result in results:
        mark = "yes" if result.as_expected else "**NO**"
        lines.append(
            f"| {_cell(result.name)} | {result.verdict} | {_cell(_expectation(result))} | {mark} | "
            f"{_cell(result.reason or '-')} | {_cell(key_values(result))} |"
        )
    return "\n".join(lines) + "\n"


def remove_reports(out: Path) -> None:
    """Remove the reports of an earlier run from ``out`` (a stopped run leaves none behind that is not its own)."""
    for name in REPORT_FILES:
        (Path(out) / name).unlink(missing_ok=True)


def write_reports(
    suite: str,
    results: Sequence[CaseResult],
    out: Path,
    reused: Collection[str] = (),
    wall_time: float | None = None,
    html: bool = True,
) -> dict[str, Path]:
    """Write every report into ``out`` (atomically) and give their paths by name.

    Args:
        suite: The suite's name.
        results: One result per case, in the suite's order (their folders are ``out/cases/<case_id>/``).
        out: The suite's output folder.
        reused: ``case_id`` of the results taken from an earlier run.
        wall_time: Wall-clock time of the run (s); None: not known.
        html: Also write ``report.html`` (with a plot per case; needs matplotlib).
    """
    from merrow.check.execute import write_atomic

    out = Path(out)
    texts = {
        "report.json": json.dumps(report_data(suite, results, reused, wall_time), indent=1, allow_nan=False) + "\n",
        "junit.xml": junit_xml(suite, results, wall_time),
        "report.md": markdown_report(suite, results, reused, wall_time),
    }
    if html:
        from merrow.check.report_html import html_report

        texts["report.html"] = html_report(suite, results, out, reused, wall_time)
    written = {}
    for name, text in texts.items():
        write_atomic(out / name, text.encode())
        written[name] = out / name
    return written
