"""Run the cases of a suite: in this process, in local worker processes, or on a Dask cluster.

:func:`run_suite` runs every :class:`~merrow.check.case.CaseSpec` in its own folder
``OUT/cases/<case_id>/`` (emptied first) and stores its
:class:`~merrow.check.case.CaseResult` there as ``result.json`` (written atomically,
last, so a stored result always has its series and the report's plots beside it; the
plots are drawn where the case ran), with what the stack logged while it ran in
``case.log``. A rerun on the same folder reuses a stored result whose ``digest`` is the
spec's (the spec changed: it runs again) and reruns the cases whose run raised or whose
worker died; ``resume=False`` runs everything again.

Where the cases run:

* ``workers=1``: one after another in this process (with its own thread settings).
* ``workers=N``: N worker processes started with ``spawn`` (the stack loads CasADi, OMPL
  and numba, whose state a ``fork`` would copy mid-flight), each limited to one BLAS /
  OpenMP thread as a Dask worker is, so both give the same numbers; they are started once
  and run many cases.
* ``cluster="tcp://HOST:8786"``: the tasks go to an existing ``dask.distributed`` cluster
  (its workers need the same merrow installed). They run in a scratch folder on the worker
  and send their files back, so the cluster needs no shared file system.

A case is a pure function of its spec, so the results are the same wherever they run, and
they come back in the order of ``cases``. A case whose run raises becomes a failed result
with reason ``error:<ExceptionType>`` and the message; a worker process that dies (a
crash in native code, killed) fails the case it was running with ``error:WorkerDied``
(local: the cases that were in flight with it are rerun alone first, to find which one
it was) or ``error:KilledWorker`` (Dask, after its retries on other workers; the cases
Dask blamed with it are rerun alone first, too). Such results are never as expected.

Stopping (SIGINT/SIGTERM, see :mod:`merrow.signals`): the stop is taken between cases at
:func:`~merrow.signals.checkpoint`; running cases are abandoned (worker processes ended,
Dask tasks cancelled), stored results stay, and the same command resumes.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import shutil
import signal
import socket
import tempfile
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from merrow.check.case import CaseResult, CaseSpec
from merrow.signals import checkpoint

__all__ = [
    "LOG_FILE",
    "RESULT_FILE",
    "THREAD_LIMITS",
    "ClusterError",
    "Progress",
    "RunFunction",
    "SuiteRun",
    "case_folder",
    "connect",
    "error_result",
    "execute_case",
    "run_suite",
    "stop_pool",
    "store_result",
    "stored_result",
    "thread_limits",
    "worker_init",
    "write_atomic",
]

RunFunction = Callable[[CaseSpec, Path], CaseResult]
"""Runs one case in a folder (writing its series there) and gives its result."""

Progress = Callable[[int, int, CaseResult], None]
"""Called after each case with the number done, the total and the case's result (reused ones first)."""

RESULT_FILE = "result.json"
"""A case's stored result in its folder."""

LOG_FILE = "case.log"
"""What was logged (warnings and up) while the case ran, in its folder; absent when nothing was."""

THREAD_LIMITS = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
"""What a Dask nanny sets in its workers (``distributed.nanny.pre-spawn-environ``); local workers do the same."""

logger = logging.getLogger(__name__)

_POLL = 0.2  # s between two looks at the running cases (and the stop signals)


class ClusterError(RuntimeError):
    """The Dask cluster cannot be used (unreachable, no workers, another merrow on its workers)."""


@dataclass(frozen=True)
class SuiteRun:
    """What :func:`run_suite` did.

    Attributes:
        results: One result per case, in the order of the cases given.
        reused: ``case_id`` of every result taken from the folder instead of run.
        wall_time: Wall-clock time of the whole run (s).
        where: Where the cases ran, for a person (``2 local worker processes``, ``Dask cluster tcp://...``).
    """

    results: tuple[CaseResult, ...]
    reused: frozenset[str]
    wall_time: float
    where: str


def case_folder(out: Path, case_id: str) -> Path:
    """The folder of one case's outputs in a suite's output folder."""
    return Path(out) / "cases" / case_id


def error_result(spec: CaseSpec, kind: str, message: str, wall_time: float = 0.0) -> CaseResult:
    """The failed result of a case whose run raised ``kind`` (an exception type name) or whose worker died."""
    return CaseResult(
        case_id=spec.case_id,
        name=spec.name,
        digest=spec.digest(),
        verdict="failed",
        reason=f"error:{kind}",
        message=message.strip().splitlines()[0][:500] if message.strip() else kind,
        criteria=(),
        expect=spec.expect,
        expect_reason=spec.expect_reason,
        as_expected=False,  # a broken run is never the failure a case expects
        wall_time=wall_time,
        series=None,
        spec=asdict(spec),
    )


def stored_result(folder: Path, spec: CaseSpec) -> CaseResult | None:
    """The result stored in ``folder`` if it is of this very spec and complete, else None."""
    import json

    try:
        result = CaseResult.from_json(json.loads((folder / RESULT_FILE).read_text()))
    except (OSError, ValueError, TypeError, KeyError):
        return None
    if result.digest != spec.digest() or result.case_id != spec.case_id:
        return None
    if result.reason is not None and result.reason.startswith("error:"):
        return None  # the run broke: try again
    if result.series is not None and not (folder / result.series).is_file():
        return None
    return result


def run_suite(
    cases: Sequence[CaseSpec],
    out: Path,
    *,
    workers: int = 2,
    cluster: str | Any | None = None,
    run: RunFunction | None = None,
    progress: Progress | None = None,
    resume: bool = True,
    plots: bool = True,
    connect_timeout: float = 10.0,
) -> SuiteRun:
    """Run every case (reusing stored results), store each result, and give them in order.

    Args:
        cases: The expanded cases of a suite (unique ``case_id``).
        out: The suite's output folder; case ``i`` runs in ``out/cases/<case_id>/``.
        workers: Local worker processes (1: in this process); ignored with ``cluster``.
        cluster: Address of a Dask scheduler (``tcp://HOST:8786``), or a ``distributed.Client``
            from :func:`connect` (left open); None: run locally.
        run: The function that runs one case; None: :func:`merrow.check.runner.run_case`
            (imported where the case runs). With worker processes or Dask it must be
            picklable (a module-level function).
        progress: Called after each case (see :data:`Progress`).
        resume: Reuse stored results of the same spec; False: run every case again.
        plots: Draw each case's report plots where it ran (else the HTML report draws them).
        connect_timeout: Seconds to wait for the Dask scheduler and its first worker.

    Raises:
        ValueError: Duplicate or unsafe ``case_id``, or ``workers`` < 1.
        ClusterError: The Dask cluster cannot be reached or used (before any case ran).
        KeyboardInterrupt: A stop signal (the stored results stay).
    """
    _check_cases(cases, workers)
    started = time.perf_counter()
    out = Path(out)
    (out / "cases").mkdir(parents=True, exist_ok=True)
    results: list[CaseResult | None] = [None] * len(cases)
    reused: set[str] = set()
    done = 0
    for index, spec in enumerate(cases):
        stored = stored_result(case_folder(out, spec.case_id), spec) if resume else None
        if stored is not None:
            results[index] = stored
            reused.add(spec.case_id)
            done += 1
            if progress is not None:
                progress(done, len(cases), stored)
    todo = [index for index, result in enumerate(results) if result is None]

    def finish(index: int, result: CaseResult, files: dict[str, bytes] | None = None) -> None:
        nonlocal done
        # What the reports and a resumed run see: the result as stored (JSON lists, not tuples).
        results[index] = store_result(case_folder(out, cases[index].case_id), result, files)
        done += 1
        if progress is not None:
            progress(done, len(cases), result)

    if not todo:
        where = "stored results"
    elif cluster is not None:
        where = f"Dask cluster {cluster if isinstance(cluster, str) else cluster.scheduler.address}"
        _run_dask(cases, todo, cluster, run, plots, finish, connect_timeout)
    elif workers == 1:
        where = "this process"
        for index in todo:
            checkpoint()
            spec = cases[index]
            finish(index, execute_case(spec, str(case_folder(out, spec.case_id)), run, plots)[0])
    else:
        count = min(workers, len(todo))
        where = f"{count} local worker processes"
        _run_local(cases, todo, out, count, run, plots, finish)
    complete = [result for result in results if result is not None]
    assert len(complete) == len(cases)
    return SuiteRun(tuple(complete), frozenset(reused), time.perf_counter() - started, where)


def _check_cases(cases: Sequence[CaseSpec], workers: int) -> None:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: expected a whole number >= 1, got {workers!r}")
    seen: set[str] = set()
    for spec in cases:
        case_id = spec.case_id
        if (
            not case_id
            or case_id in (".", "..")
            or any(not (c.isascii() and (c.isalnum() or c in "_.-")) for c in case_id)
        ):
            raise ValueError(f"case_id {case_id!r}: expected letters, digits, '_', '.', '-' (a folder name)")
        if case_id in seen:
            raise ValueError(f"case_id {case_id!r}: used by two cases")
        seen.add(case_id)


def _resolve(run: RunFunction | None) -> RunFunction:
    if run is not None:
        return run
    from merrow.check.runner import run_case

    return run_case  # type: ignore[no-any-return, unused-ignore]


def execute_case(
    spec: CaseSpec, folder: str | None, run: RunFunction | None, plots: bool
) -> tuple[CaseResult, dict[str, bytes]]:
    """Run one case where it is sent: in ``folder`` (emptied first), or in a scratch folder whose files come back."""
    if folder is None:
        with tempfile.TemporaryDirectory(prefix="merrow-case-") as scratch:
            result, _ = execute_case(spec, scratch, run, plots)
            base = Path(scratch)
            files = {path.relative_to(base).as_posix(): path.read_bytes() for path in base.rglob("*") if path.is_file()}
        return result, files
    path = Path(folder)
    _empty(path)
    started = time.perf_counter()
    # What the stack logs while the case runs goes to the case's folder, not over the progress bar.
    handler = logging.FileHandler(path / LOG_FILE, encoding="utf-8", delay=True)
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    logs = logging.getLogger()
    logs.addHandler(handler)
    try:
        result = _resolve(run)(spec, path)
    except (Exception, SystemExit) as exc:  # one broken case must not lose the suite
        result = error_result(spec, type(exc).__name__, str(exc) or repr(exc), time.perf_counter() - started)
    finally:
        logs.removeHandler(handler)
        handler.close()
    if plots and result.series is not None:
        _plot(result, path)
    return result, {}


def _plot(result: CaseResult, folder: Path) -> None:
    """Draw the case's report plots where it ran (in parallel); the report draws them if this fails."""
    try:
        from merrow.check.report_html import write_plots

        write_plots(result, folder)
    except Exception as exc:  # a plot is not part of the verdict
        logger.warning("%s: plots not drawn (%s: %s)", result.case_id, type(exc).__name__, exc)


def _empty(folder: Path) -> None:
    if folder.is_dir():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`merrow.sim.run_files.atomic_write`)."""
    from merrow.sim.run_files import atomic_write

    atomic_write(path, lambda fh: fh.write(data))


def store_result(folder: Path, result: CaseResult, files: dict[str, bytes] | None) -> CaseResult:
    """Write a case's files (if sent back) and its ``result.json``; give the result as stored (JSON lists)."""
    import json

    if files:
        _empty(folder)
        for name, data in files.items():
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            write_atomic(folder / name, data)
    folder.mkdir(parents=True, exist_ok=True)
    text = json.dumps(result.to_json(), indent=1) + "\n"
    write_atomic(folder / RESULT_FILE, text.encode())
    return CaseResult.from_json(json.loads(text))


def worker_init() -> None:
    """Set up a local worker process: Ctrl-C is the parent's to handle (it stops the run)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def thread_limits() -> Iterator[None]:
    """:data:`THREAD_LIMITS` in the environment the worker processes start with (unless set already).

    A spawned worker loads numpy before any initializer runs (it imports the parent's main
    module), so the limits must be in the environment it starts with.
    """
    added = {name: value for name, value in THREAD_LIMITS.items() if name not in os.environ}
    os.environ.update(added)
    try:
        yield
    finally:
        for name in added:
            os.environ.pop(name, None)


def _run_local(
    cases: Sequence[CaseSpec],
    todo: list[int],
    out: Path,
    workers: int,
    run: RunFunction | None,
    plots: bool,
    finish: Callable[[int, CaseResult], None],
) -> None:
    """Run the cases in worker processes, at most ``workers`` in flight (so a dead worker names few suspects)."""
    with thread_limits():
        _run_pool(cases, todo, out, workers, run, plots, finish)


def _run_pool(
    cases: Sequence[CaseSpec],
    todo: list[int],
    out: Path,
    workers: int,
    run: RunFunction | None,
    plots: bool,
    finish: Callable[[int, CaseResult], None],
) -> None:
    context = multiprocessing.get_context("spawn")

    def new_pool() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=worker_init)

    pool = new_pool()
    waiting = deque(todo)
    suspects: deque[int] = deque()  # in flight when a worker died: each runs alone next
    in_flight: dict[Future[tuple[CaseResult, dict[str, bytes]]], int] = {}
    try:
        while waiting or suspects or in_flight:
            checkpoint()
            # A suspect runs alone; otherwise up to `workers` cases are in flight.
            queue, limit = (suspects, 1) if suspects else (waiting, workers)
            refused = False
            while queue and len(in_flight) < limit:
                index = queue.popleft()
                try:
                    in_flight[_submit(pool, cases[index], out, run, plots)] = index
                except BrokenProcessPool:  # a worker died: its futures fail in a moment
                    queue.appendleft(index)
                    refused = True
                    break
            finished, _ = wait(in_flight, timeout=_POLL, return_when=FIRST_COMPLETED)
            broken = [future for future in finished if isinstance(future.exception(), BrokenProcessPool)]
            if refused and not in_flight:  # died idle (killed from outside): nothing to blame
                pool.shutdown(wait=False, cancel_futures=True)
                pool = new_pool()
            if broken:
                # Every future of a dead pool fails: collect them all, then judge who was running.
                alone = len(in_flight) == 1
                wait(in_flight)
                for future, index in list(in_flight.items()):
                    if not isinstance(future.exception(), BrokenProcessPool):
                        finished.add(future)
                    elif alone:
                        message = "the worker process running the case died (a crash in native code, or killed)"
                        finish(index, error_result(cases[index], "WorkerDied", message))
                        del in_flight[future]
                    else:
                        suspects.append(index)
                        del in_flight[future]
                pool.shutdown(wait=False, cancel_futures=True)
                pool = new_pool()
            for future in finished:
                if future not in in_flight:
                    continue
                index = in_flight.pop(future)
                error = future.exception()
                if error is None:
                    finish(index, future.result()[0])
                else:  # the spec or result did not pickle, or the like
                    finish(index, error_result(cases[index], type(error).__name__, str(error) or repr(error)))
    finally:
        stop_pool(pool)


def _submit(
    pool: ProcessPoolExecutor, spec: CaseSpec, out: Path, run: RunFunction | None, plots: bool
) -> Future[tuple[CaseResult, dict[str, bytes]]]:
    return pool.submit(execute_case, spec, str(case_folder(out, spec.case_id)), run, plots)


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Shut the pool down without waiting for running cases (a stop abandons them)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)  # shutdown forgets it
    pool.shutdown(wait=False, cancel_futures=True)
    # a worker the pool started while shutting down is ended too
    processes += [p for p in (getattr(pool, "_processes", None) or {}).values() if p not in processes]
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=5)
        if process.is_alive():  # ignored SIGTERM (stuck in native code): SIGKILL
            process.kill()
            process.join(timeout=5)
    # The pool's own thread reaps its workers too; a worker it reaped first stays "alive"
    # to the join above (its exit status was taken). That thread ends once all are reaped.
    if manager is not None:
        manager.join(timeout=10)


def _worker_version() -> str:
    from merrow import __version__

    return __version__


def connect(address: str, timeout: float = 10.0) -> Any:
    """A ``dask.distributed`` client of the scheduler at ``address`` with at least one worker.

    Raises:
        ClusterError: Unreachable, no worker within ``timeout``, or a worker with another merrow version.
    """
    try:
        from distributed import Client
    except ImportError:
        raise ClusterError(
            "running on a Dask cluster needs merrow's check packages: pip install 'merrow[check]'"
        ) from None
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import get_backend

    from merrow import __version__

    try:  # a bad or unreachable address is told before a Client exists (a failed one complains when collected)
        scheme, location = parse_address(address, strict=False)
        get_backend(scheme)  # a known protocol
        if scheme == "tcp":
            socket.create_connection(parse_host_port(location), timeout=timeout).close()
    except (OSError, ValueError) as exc:
        raise ClusterError(f"cannot reach the Dask scheduler at {address} ({type(exc).__name__}: {exc})") from None
    try:
        client = Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ClusterError(f"cannot reach the Dask scheduler at {address} ({type(exc).__name__}: {exc})") from None
    try:
        client.wait_for_workers(1, timeout=timeout)
        versions = client.run(_worker_version)
    except (OSError, TimeoutError) as exc:
        client.close()
        raise ClusterError(f"the Dask scheduler at {address} has no worker ({type(exc).__name__}: {exc})") from None
    except Exception as exc:  # the workers cannot import merrow
        client.close()
        raise ClusterError(f"the workers of {address} cannot run merrow ({type(exc).__name__}: {exc})") from None
    others = sorted(f"{worker} has {version}" for worker, version in versions.items() if version != __version__)
    if others:
        client.close()
        raise ClusterError(f"the workers of {address} run another merrow than {__version__}: {', '.join(others)}")
    return client


def _run_dask(
    cases: Sequence[CaseSpec],
    todo: list[int],
    address: str | Any,
    run: RunFunction | None,
    plots: bool,
    finish: Callable[[int, CaseResult, dict[str, bytes]], None],
    timeout: float,
) -> None:
    """Run the cases on the cluster and store each result as it comes back.

    As many cases are in flight as the cluster has worker threads (looked up as cases
    finish): a case handed to a busy worker would wait there behind a long one while
    another worker idles. Dask blames every task a dying worker held, so a case that came
    back as ``KilledWorker`` runs again alone once the others are done: only the case that
    kills its worker when alone keeps the error.
    """
    import uuid

    from distributed import KilledWorker

    client = connect(address, timeout) if isinstance(address, str) else address
    tag = uuid.uuid4().hex[:8]
    futures: dict[Any, int] = {}

    def submit(index: int, attempt: str) -> None:
        spec = cases[index]
        key = f"merrow-check-{spec.case_id}-{tag}{attempt}"
        futures[client.submit(execute_case, spec, None, run, plots, key=key, pure=False)] = index

    def collect(pending: list[int], suspects: list[int] | None) -> None:
        while futures or pending:
            checkpoint()
            capacity = max(1, sum(client.nthreads().values()))
            while pending and len(futures) < capacity:
                submit(pending.pop(0), "")
            finished = [future for future in futures if future.done()]
            if not finished:
                time.sleep(_POLL)
            for future in finished:
                index = futures.pop(future)
                try:
                    result, files = future.result()
                except KilledWorker as exc:
                    if suspects is not None:
                        suspects.append(index)
                    else:
                        finish(index, error_result(cases[index], "KilledWorker", str(exc) or repr(exc)), {})
                except Exception as exc:  # the task could not be sent, or its result not read
                    message = str(exc) or repr(exc)
                    finish(index, error_result(cases[index], type(exc).__name__, message), {})
                else:
                    finish(index, result, files)

    try:
        suspects: list[int] = []
        collect(list(todo), suspects)
        for index in sorted(suspects):
            submit(index, "-alone")
            collect([], None)
    finally:
        if futures:
            client.cancel(list(futures))
        if client is not address:
            client.close()
