"""Clocks and deadline statistics of the runtime's fixed-rate loops.

A loop runs on a :class:`Clock`: :class:`MonotonicClock` in real runs (the system's
monotonic clock, shared by every process of the machine), a simulator's clock in runs
faster than real time (its :meth:`Clock.sleep_until` advances the simulation).
:class:`LoopStats` keeps, per loop, the period between wake-ups, the lateness of each
wake-up against its deadline, the work time, and the overruns.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Clock", "LoopStats", "MonotonicClock", "ordinary_scheduling", "realtime_scheduling"]


@runtime_checkable
class Clock(Protocol):
    """The time base of the runtime's loops."""

    def now(self) -> float:
        """Time (s), monotonic."""
        ...

    def sleep_until(self, t: float) -> None:
        """Return at ``t`` (s) or as soon after it as possible (at once when ``t`` has passed)."""
        ...


class MonotonicClock:
    """The machine's monotonic clock (``time.monotonic``, the same in every process)."""

    def now(self) -> float:
        """Seconds of the monotonic clock."""
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        """Sleep until ``t``: the kernel's timer, then a short spin for the last 0.2 ms."""
        remaining = t - time.monotonic()
        if remaining > 3e-4:
            time.sleep(remaining - 2e-4)
        while time.monotonic() < t:
            pass


def realtime_scheduling(priority: int | None) -> str:
    """Put this process under the kernel's ``SCHED_FIFO`` policy at ``priority`` (1-99).

    A fixed-priority process preempts every ordinary one the moment its timer fires, so
    its loop keeps its period on a machine whose cores are busy with planning (and with
    anything else). It needs ``CAP_SYS_NICE`` (root, or systemd's
    ``CPUSchedulingPolicy=fifo``); without it the process keeps the ordinary policy.

    Returns:
        What was done (for the run's log).
    """
    if priority is None:
        return "ordinary scheduling (not asked for SCHED_FIFO)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as error:
        return f"ordinary scheduling: SCHED_FIFO {priority} refused ({error})"
    return f"SCHED_FIFO priority {priority}"


def ordinary_scheduling() -> None:
    """Back to the ordinary policy (after :func:`realtime_scheduling`)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


@dataclass
class LoopStats:
    """Deadline statistics of one fixed-rate loop.

    Attributes:
        name: The loop (``control``, ``autonomy``).
        period: Nominal period (s).
        deadline: Budget of one tick from its deadline (s).
        ticks: Ticks run.
        overruns: Ticks that finished after their deadline plus budget.
        skipped: Periods skipped because a tick overran by more than a period.
        periods: Time between consecutive wake-ups (s).
        lateness: Wake-up time minus the scheduled time (s).
        work: Tick duration from wake-up to its end (s).
    """

    name: str
    period: float
    deadline: float
    ticks: int = 0
    overruns: int = 0
    skipped: int = 0
    periods: list[float] = field(default_factory=list)
    lateness: list[float] = field(default_factory=list)
    work: list[float] = field(default_factory=list)
    _last_wake: float | None = None

    def record(self, scheduled: float, woke: float, done: float) -> bool:
        """Record one tick; True when it overran."""
        self.ticks += 1
        if self._last_wake is not None:
            self.periods.append(woke - self._last_wake)
        self._last_wake = woke
        self.lateness.append(woke - scheduled)
        self.work.append(done - woke)
        overran = done - scheduled > self.deadline
        if overran:
            self.overruns += 1
        return overran

    def summary(self, skip: int = 0) -> dict[str, Any]:
        """Figures (ms where a time), JSON-ready; ``skip`` drops the first ticks (start-up)."""
        periods = self.periods[skip:]
        jitter = [abs(p - self.period) * 1e3 for p in periods]
        work = [w * 1e3 for w in self.work[skip:]]
        late = [w * 1e3 for w in self.lateness[skip:]]
        mean_period = float(np.mean(periods)) if periods else None
        return {
            "ticks": self.ticks,
            "rate_hz_configured": 1.0 / self.period,
            "rate_hz_achieved": 1.0 / mean_period if mean_period else None,
            "overruns": self.overruns,
            "skipped_periods": self.skipped,
            "period_jitter_ms_p50": _percentile(jitter, 50),
            "period_jitter_ms_p99": _percentile(jitter, 99),
            "period_jitter_ms_max": max(jitter) if jitter else None,
            "wake_lateness_ms_p99": _percentile(late, 99),
            "work_ms_p50": _percentile(work, 50),
            "work_ms_p99": _percentile(work, 99),
            "work_ms_max": max(work) if work else None,
        }
