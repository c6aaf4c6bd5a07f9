"""Stopping a simulator child process that answers over a multiprocessing pipe."""

from __future__ import annotations

import time
from multiprocessing.process import BaseProcess
from typing import Any, Callable

__all__ = ["close_child"]


def close_child(
    process: BaseProcess,
    conn: Any,
    drain: Callable[[], None],
    done: Callable[[], bool],
    timeout: float,
    abort: bool = False,
) -> None:
    """Ask ``process`` to stop and wait for its last words, then join it.

    Sends ``("close", None)`` and reads the pipe with ``drain`` until ``done()`` (its
    ground truth came), the child ends or ``timeout`` (s) passes; with ``abort`` sends
    ``("abort", None)`` and waits for nothing. A child still alive 5 s later is killed.
    """
    if process.is_alive():
        conn.send(("abort" if abort else "close", None))
        deadline = time.monotonic() + timeout
        while not abort and not done() and time.monotonic() < deadline and process.is_alive():
            if conn.poll(0.05):
                try:
                    drain()
                except EOFError:
                    break
    process.join(timeout=5.0)
    if process.is_alive():
        process.kill()
        process.join()
