"""The reports of a suite run: report.json, JUnit XML (read back with junitparser), Markdown, HTML in Chromium."""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
from dataclasses import asdict
from pathlib import Path
from typing import Literal

import numpy as np
import pytest
from junitparser import Failure, JUnitXml

from merrow.check.case import SERIES_KEYS, CaseResult, CaseSpec, Criterion, Verdict, as_expected
from merrow.check.report_html import PLOT_FILE, case_plots, html_report
from merrow.check.reports import junit_xml, markdown_report, report_data, totals, write_reports

CHROMIUM = os.environ.get("MERROW_CHROMIUM", "/usr/bin/chromium")
REQUIRE_BROWSER = os.environ.get("MERROW_REQUIRE_BROWSER", "") not in ("", "0")
SUITE = 'harbour <"walls"> & piles'


def write_series(folder: Path, seed: int, n: int = 150) -> None:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.1
    reference = np.column_stack([3 * np.cos(t / 5), 3 * np.sin(t / 5), 8 + 0.05 * t, t / 5 + np.pi / 2])
    position = reference[:, :3] + rng.normal(0.0, 0.1, (n, 3))
    thrust = rng.normal(0.0, 25.0, (n, 6))
    series = {
        "t": t,
        "position": position,
        "yaw": reference[:, 3],
        "reference": reference,
        "tracking_error": np.linalg.norm(position - reference[:, :3], axis=1),
        "estimate_error": np.abs(rng.normal(0.0, 0.03, n)),
        "thrust": thrust,
        "saturated": np.abs(thrust).max(axis=1) > 50.0,
        "clearance_t": t[::5],
        "clearance": 1.5 + np.cos(t[::5] / 3),
    }
    assert set(series) == set(SERIES_KEYS)
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / "series.npz", **series)


def result(
    out: Path,
    case_id: str,
    name: str,
    tracking: float | None,
    expect: Literal["pass", "fail"] = "pass",
    expect_reason: str | None = None,
    reason: str | None = None,
    message: str = "",
) -> CaseResult:
    spec = CaseSpec(case_id=case_id, name=name, scenario="/s.yaml", expect=expect, expect_reason=expect_reason)
    criteria: tuple[Criterion, ...] = ()
    series = None
    if tracking is not None:
        write_series(out / "cases" / case_id, seed=len(case_id))
        criteria = (
            Criterion("tracking_max_error", tracking, 0.5, tracking <= 0.5, "m"),
            Criterion("min_clearance", 0.6, 0.3, True, "m", "min"),
            Criterion("collisions", 0.0, 0.0, True, "1"),
            Criterion("time_to_reach", 12.0, float("inf"), True, "s"),
        )
        series = "series.npz"
        if reason is None and tracking > 0.5:
            reason, message = "tracking_max_error", f"tracking error {tracking} m > 0.5 m"
    verdict: Verdict = "passed" if reason is None else "failed"
    return CaseResult(
        case_id=case_id,
        name=name,
        digest=spec.digest(),
        verdict=verdict,
        reason=reason,
        message=message,
        criteria=criteria,
        expect=expect,
        expect_reason=expect_reason,
        as_expected=as_expected(verdict, reason, expect, expect_reason),
        wall_time=1.25 + len(case_id),
        series=series,
        spec=asdict(spec),
    )


def results(out: Path) -> list[CaseResult]:
    return [
        result(out, "pass", "monopile[goal=1|seed=0]", 0.2),
        result(
            out,
            "planted",
            "inside the pile",
            None,
            "fail",
            "planning:goal_in_collision",
            "planning:goal_in_collision",
            "goal (0, 0, 10) is inside a structure",
        ),  # fmt: skip
        result(out, "missed", "<script>alert('x')</script>", 0.9),
        result(out, "lucky", "strong current", 0.1, "fail", "tracking_max_error"),
        result(out, "planted-track", "drift \x07 bell", 0.8, "fail", "tracking_max_error"),
    ]


def test_totals_count_verdicts_and_expectations(tmp_path: Path) -> None:
    made = results(tmp_path)
    assert totals(made, {"pass"}) == {
        "cases": 5, "passed": 2, "failed": 3, "as_expected": 3, "unexpected": 2, "reused": 1
    }  # fmt: skip


def test_report_json_has_every_case_with_its_criteria(tmp_path: Path) -> None:
    made = results(tmp_path)
    write_reports(SUITE, made, tmp_path, reused={"planted"}, wall_time=7.5, html=False)
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["suite"] == SUITE and report["wall_time"] == 7.5
    assert report["totals"]["unexpected"] == 2 and report["totals"]["reused"] == 1
    assert [case["case_id"] for case in report["cases"]] == [r.case_id for r in made]
    first = report["cases"][0]
    assert first["folder"] == "cases/pass" and first["reused"] is False
    assert first["criteria"][0] == {
        "name": "tracking_max_error", "value": 0.2, "threshold": 0.5, "passed": True, "unit": "m", "sense": "max"
    }  # fmt: skip
    assert first["criteria"][3]["threshold"] == "inf"  # JSON has no infinity
    planted = report["cases"][1]
    assert planted["reason"] == "planning:goal_in_collision" and planted["as_expected"] is True
    assert planted["criteria"] == [] and planted["reused"] is True
    assert report["cases"][4]["name"] == "drift \x07 bell"
    assert report == report_data(SUITE, made, {"planted"}, 7.5) | {"cases": report["cases"]}


def test_junit_xml_reads_back_with_one_testcase_per_case(tmp_path: Path) -> None:
    made = results(tmp_path)
    path = tmp_path / "junit.xml"
    path.write_text(junit_xml(SUITE, made, wall_time=9.0))
    suites = list(JUnitXml.fromfile(str(path)))
    assert len(suites) == 1
    (suite,) = suites
    assert suite.name == SUITE and suite.tests == 5 and suite.failures == 2 and suite.errors == 0
    cases = {case.name: case for case in suite}
    assert sorted(cases) == sorted(r.name.replace("\x07", "?") for r in made)
    for made_result in made:
        case = cases[made_result.name.replace("\x07", "?")]
        assert case.classname == SUITE
        assert case.time == pytest.approx(made_result.wall_time, abs=1e-3)
        failures = [entry for entry in case.result if isinstance(entry, Failure)]
        if made_result.as_expected:
            assert failures == [] and case.is_passed
        else:
            assert len(failures) == 1
    missed = cases["<script>alert('x')</script>"].result[0]
    assert missed.type == "tracking_max_error" and "0.9 m > 0.5 m" in missed.message
    assert "MISS tracking_max_error = 0.9 m" in missed.text
    assert cases["strong current"].result[0].type == "unexpected_pass"
    assert "failed as expected (planning:goal_in_collision)" in cases["inside the pile"].system_out
    assert "failed as expected (tracking_max_error)" in cases["drift ? bell"].system_out


def test_markdown_has_a_row_per_case_and_escapes_the_suite(tmp_path: Path) -> None:
    made = results(tmp_path)
    text = markdown_report(SUITE, made, wall_time=3.0)
    lines = text.splitlines()
    assert lines[0] == '# Suite harbour \\<"walls"\\> & piles: 2 case(s) NOT as expected'
    cells = [len(re.findall(r"(?<!\\)\|", line)) - 1 for line in lines if line.startswith("|")]
    assert cells == [7, 7, 7] + [6] * (2 + len(made))  # totals: head, rule, row; cases: head, rule, rows
    assert "monopile\\[goal=1\\|seed=0\\]" in text
    assert "<script>" not in text
    assert "| inside the pile | failed | fail (planning:goal\\_in\\_collision) | yes |" in text
    assert "MISS tracking\\_max\\_error 0.9 m" in text
    assert "| drift ? bell |" in text


@pytest.mark.slow
def test_html_is_self_contained_and_escaped(tmp_path: Path) -> None:
    made = results(tmp_path)
    page = html_report(SUITE, made, tmp_path, wall_time=4.0)
    assert "<script>" not in page and "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt;" in page
    links = re.findall(r'(?:src|href)="([^"]*)"', page)
    assert links and all(link.startswith(("data:", "#")) for link in links)
    assert "http://" not in page and "https://" not in page and "url(" not in page
    assert page.count('src="data:image/png;base64,') == 4  # every case that flew
    assert 'did not fly: <span class="reason">planning:goal_in_collision</span>' in page
    assert "drift ? bell" in page and "\x07" not in page
    assert all((tmp_path / "cases" / r.case_id / PLOT_FILE).is_file() for r in made if r.series)


def test_plots_are_drawn_once_and_kept(tmp_path: Path) -> None:
    made = results(tmp_path)[:1]
    plot = tmp_path / "cases" / made[0].case_id / PLOT_FILE
    html_report(SUITE, made, tmp_path)
    assert plot.read_bytes().startswith(b"\x89PNG")
    plot.write_bytes(b"kept")
    assert base64.b64encode(b"kept").decode() in html_report(SUITE, made, tmp_path)


@pytest.mark.parametrize("n", [0, 1])
def test_plots_of_a_short_flight_without_clearance_samples(n: int) -> None:
    series = {
        "t": np.arange(n) * 0.1,
        "position": np.zeros((n, 3)),
        "yaw": np.zeros(n),
        "reference": np.zeros((n, 4)),
        "tracking_error": np.zeros(n),
        "estimate_error": np.zeros(n),
        "thrust": np.zeros((n, 4)),
        "saturated": np.ones(n, dtype=bool),
        "clearance_t": np.zeros(0),
        "clearance": np.zeros(0),
    }
    assert case_plots(series, "$unbalanced math", 0.5).startswith(b"\x89PNG")


def test_an_unreadable_series_is_reported_not_raised(tmp_path: Path) -> None:
    made = results(tmp_path)[:1]
    (tmp_path / "cases" / made[0].case_id / "series.npz").write_bytes(b"not a zip")
    page = html_report(SUITE, made, tmp_path)
    assert "series not readable" in page and "base64" not in page


@pytest.mark.slow
@pytest.mark.browser
def test_html_report_opens_in_chromium_without_errors(tmp_path: Path) -> None:
    if not shutil.which(CHROMIUM):
        reason = f"no Chromium at {CHROMIUM}: apt-get install chromium, or set MERROW_CHROMIUM=/path/to/chromium"
        if REQUIRE_BROWSER:
            pytest.fail(f"MERROW_REQUIRE_BROWSER is set and {reason}", pytrace=False)
        pytest.skip(reason)
    from playwright.sync_api import sync_playwright

    from merrow.console import HEADLESS_CHROMIUM_ARGS

    written = write_reports(SUITE, results(tmp_path), tmp_path, wall_time=4.0)
    url = written["report.html"].resolve().as_uri()
    problems: list[str] = []
    requests: list[str] = []
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=list(HEADLESS_CHROMIUM_ARGS))
        try:
            page = browser.new_page()
            page.on("console", lambda m: problems.append(m.text) if m.type in ("error", "warning") else None)
            page.on("pageerror", lambda e: problems.append(str(e)))
            page.on("requestfailed", lambda r: problems.append(f"failed: {r.url}"))
            page.on("request", lambda r: requests.append(r.url))
            page.goto(url, wait_until="load")
            decoded = page.evaluate("Array.from(document.images).map(i => i.complete && i.naturalWidth > 0)")
            title = page.title()
            heading = page.inner_text("h1")
            rows = page.locator("table").nth(1).locator("tr").count()
        finally:
            browser.close()
    assert problems == []
    assert [r for r in requests if not r.startswith("data:")] == [url]
    assert decoded == [True] * 4
    assert title == f"merrow check: {SUITE}"
    assert heading == f"Suite {SUITE}: 2 case(s) NOT as expected"
    assert rows == 1 + 5
