"""Stop signals of the long-running commands: SIGTERM is handled like Ctrl-C.

:func:`stop_signals` installs, for the time of a run, a handler that turns SIGINT into
:class:`KeyboardInterrupt` (even when the process inherited SIGINT as ignored, as a
command started with ``&`` from a script does) and SIGTERM (sent by ``timeout``,
``kill``, systemd, docker) into :class:`TerminationRequested`. Both derive from
``KeyboardInterrupt``, so the run loops that keep the results of what was done on
Ctrl-C do the same on SIGTERM; :func:`exit_code` gives 130 and 143 for them.

The first signal stops the run at the next :func:`checkpoint`, between two steps (a
second one stops it at once); a signal that arrives after :meth:`StopSignals.hold`, while
the outputs are written, is logged and ignored, so those outputs are complete.
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

logger = logging.getLogger(__name__)

__all__ = [
    "EXIT_SIGINT",
    "EXIT_SIGTERM",
    "StopSignals",
    "TerminationRequested",
    "exit_code",
    "hold_signals",
    "stop_signals",
]

EXIT_SIGINT = 128 + signal.SIGINT
"""Exit code of a run stopped by SIGINT (130)."""
EXIT_SIGTERM = 128 + signal.SIGTERM
"""Exit code of a run stopped by SIGTERM (143)."""


class TerminationRequested(KeyboardInterrupt):
    """SIGTERM arrived: stop like Ctrl-C, keeping the results of what was done."""

    def __init__(self, signal_name: str = "SIGTERM") -> None:
        super().__init__(signal_name)
        self.signal_name = signal_name


def exit_code(error: BaseException) -> int | None:
    """Give the exit code for a run stopped by ``error``: 143 after SIGTERM, 130 after SIGINT, else None."""
    if isinstance(error, TerminationRequested):
        return EXIT_SIGTERM
    if isinstance(error, KeyboardInterrupt):
        return EXIT_SIGINT
    return None


class StopSignals:
    """The state of :func:`stop_signals` within its block.

    Attributes:
        received: Name of the first stop signal received (None before one arrives).
        raised: True once the stop was raised in the run.
        running: True after the first :meth:`checkpoint`: from then on a signal waits for
            the next one (before, while the run is set up, it is raised at once).
        holding: True once :meth:`hold` was called: signals are logged and ignored.
    """

    def __init__(self) -> None:
        self.received: str | None = None
        self.raised = False
        self.running = False
        self.holding = False

    def hold(self) -> None:
        """From now on stop signals are logged and ignored (the outputs are being written)."""
        self.holding = True

    def checkpoint(self) -> None:
        """Raise the stop now if a signal arrived since the block started (once)."""
        self.running = True
        if self.received is not None and not self.raised and not self.holding:
            self._raise()

    def _raise(self) -> None:
        self.raised = True
        if self.received == "SIGTERM":
            raise TerminationRequested(self.received)
        raise KeyboardInterrupt(self.received)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        if self.holding or self.raised:
            logger.warning("%s ignored: the outputs of the run are being written", name)
            return
        if self.received is None:
            self.received = name
            if self.running:
                return  # stop at the next checkpoint, between two steps
        self._raise()  # a second signal before a checkpoint: stop wherever the run is


_active: list[StopSignals] = []


def hold_signals() -> None:
    """:meth:`StopSignals.hold` every active :func:`stop_signals` block (a run writes its outputs)."""
    for state in _active:
        state.hold()


def checkpoint() -> None:
    """Raise the stop of every active :func:`stop_signals` block whose signal arrived (call between steps)."""
    for state in _active:
        state.checkpoint()


@contextmanager
def stop_signals() -> Iterator[StopSignals]:
    """Stop the run in the block on SIGINT (KeyboardInterrupt) or SIGTERM (TerminationRequested).

    Once the run loop called :func:`checkpoint` (between two steps), the first signal is
    raised at the next checkpoint, so every output is of whole steps; before that (while
    the run is set up), or for a second signal, it is raised at once; none is raised
    after :meth:`StopSignals.hold`. The previous handlers are restored on exit.

    Outside the main thread (where handlers cannot be installed) the handlers are left alone.
    """
    state = StopSignals()
    if threading.current_thread() is not threading.main_thread():
        yield state
        return
    previous: dict[signal.Signals, Any] = {}
    _active.append(state)
    try:
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, state._handle)
        yield state
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old if old is not None else signal.SIG_DFL)
        _active.remove(state)
