"""The body of ``merrow check``: run a suite's cases with a progress bar, write the reports, give the exit code.

:mod:`merrow.cli` parses the options and loads the suite; :func:`check_cases` does the
rest, so it can be driven with any run function. Exit codes: 0 when every case is as
expected, 1 when any is not; bad input (a bad ``--workers``, an unusable ``--cluster``)
raises the exit 2 of :func:`merrow.cli_support.fail`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.markup import escape

from merrow.check.case import CaseResult, CaseSpec
from merrow.check.execute import ClusterError, RunFunction, connect, run_suite
from merrow.check.reports import remove_reports, totals, write_reports
from merrow.cli_support import console, fail
from merrow.signals import hold_signals

__all__ = ["EXIT_ALL_EXPECTED", "EXIT_UNEXPECTED", "check_cases", "cluster_client", "default_workers", "worker_problem"]

EXIT_ALL_EXPECTED = 0
"""Every case is as expected."""
EXIT_UNEXPECTED = 1
"""At least one case is not as expected (a case that must pass failed, or one that must fail did not)."""


def default_workers() -> int:
    """Worker processes when ``--workers`` is not given: the CPUs this process may use."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # not on Linux
        return max(os.cpu_count() or 1, 1)


def worker_problem(workers: int) -> str | None:
    """The error line of a bad ``--workers``, or None."""
    if workers < 1:
        return f"--workers: expected a whole number of processes >= 1, got {workers}"
    return None


def cluster_client(cluster: str | None, timeout: float) -> Any:
    """A Dask client of the scheduler at ``cluster`` (None without one).

    Raises:
        typer.Exit: Exit 2, naming ``--cluster`` and why, when it cannot be used.
    """
    if cluster is None:
        return None
    try:
        return connect(cluster, timeout)
    except ClusterError as exc:
        raise fail([f"--cluster: {exc}"]) from None


def check_cases(
    suite: str,
    cases: Sequence[CaseSpec],
    out: Path,
    *,
    workers: int,
    cluster: str | None = None,
    run: RunFunction | None = None,
    resume: bool = True,
    connect_timeout: float = 10.0,
) -> int:
    """Run ``cases`` into ``out`` with a progress bar, write every report and give the exit code.

    Args:
        suite: The suite's name (the reports and the JUnit classname).
        cases: The expanded cases.
        out: The output folder (existing, writable).
        workers: Local worker processes (1: in this process).
        cluster: Address of a Dask scheduler to run the cases on instead.
        run: The function running one case; None: :func:`merrow.check.runner.run_case`.
        resume: Reuse the stored results of unchanged cases.
        connect_timeout: Seconds to wait for the Dask scheduler and a worker.

    Raises:
        typer.Exit: Exit 2 when the cluster cannot be used.
        KeyboardInterrupt: A stop signal (the stored results stay; the same command resumes).
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    problem = worker_problem(workers)
    if problem is not None:
        raise fail([problem])
    client = cluster_client(cluster, connect_timeout)
    remove_reports(out)
    counts = {"passed": 0, "failed": 0, "unexpected": 0, "done": 0}
    columns = (
        TextColumn("[bold]check[/bold]"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(
            "cases  [green]{task.fields[passed]} passed[/green]  [red]{task.fields[failed]} failed[/red]  "
            "{task.fields[unexpected]} not as expected"
        ),
        TimeElapsedColumn(),
    )
    try:
        with Progress(*columns, console=console, transient=False) as bar:
            task = bar.add_task("check", total=len(cases), passed=0, failed=0, unexpected=0)

            def progress(done: int, total: int, result: CaseResult) -> None:
                counts["done"] = done
                counts["passed" if result.verdict == "passed" else "failed"] += 1
                counts["unexpected"] += not result.as_expected
                bar.update(
                    task,
                    completed=done,
                    passed=counts["passed"],
                    failed=counts["failed"],
                    unexpected=counts["unexpected"],
                )

            outcome = run_suite(cases, out, workers=workers, cluster=client, run=run, progress=progress, resume=resume)
    except KeyboardInterrupt:
        console.print(
            f"[yellow]stopped[/yellow]: {counts['done']} of {len(cases)} case result(s) stored in "
            f"{escape(str(out))}; the same command resumes from them",
            highlight=False,
        )
        raise
    finally:
        if client is not None:
            client.close()
    hold_signals()
    written = write_reports(suite, outcome.results, out, outcome.reused, outcome.wall_time)
    count = totals(outcome.results, outcome.reused)
    ok = count["unexpected"] == 0
    reused = f" ({count['reused']} reused)" if count["reused"] else ""
    console.print(
        f"{'[green]as expected[/green]' if ok else '[red]NOT as expected[/red]'}: "
        f"{count['cases']} case(s){reused}, {count['passed']} passed, {count['failed']} failed, "
        f"{count['unexpected']} not as expected; {outcome.wall_time:.1f} s on {escape(outcome.where)}; "
        f"reports in {escape(str(out))} ({', '.join(written)})",
        highlight=False,
    )
    for result in outcome.results:
        if not result.as_expected:
            console.print(
                f"  [red]x[/red] {escape(result.name)}: {result.verdict}"
                + (f" ({escape(result.reason)})" if result.reason else "")
                + (f": {escape(result.message)}" if result.message else ""),
                highlight=False,
                soft_wrap=True,
            )
    return EXIT_ALL_EXPECTED if ok else EXIT_UNEXPECTED
