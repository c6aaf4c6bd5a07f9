"""Integration of the vehicle dynamics over a controller period, and when sensors fire.

:class:`DynamicsBlock` evaluates ``n`` RK4 steps under one held input in one CasADi call
(compiled to C when possible, :func:`compiled_or_none`); :class:`Schedule` says at which
integration steps a sensor of a given rate fires, without drift.
"""

from __future__ import annotations

import logging
import math
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np

from merrow.control.compiled import compile_function
from merrow.frames import FloatArray

logger = logging.getLogger(__name__)

_EPS = 1e-9


class Schedule:
    """Fires at the first step on or after ``j / rate`` for j = 0, 1, ... (no drift).

    ``next_step`` is the index of the next step at which it fires; the loop compares
    integers and calls :meth:`fire` only then.
    """

    def __init__(self, rate: float, dt: float) -> None:
        self.rate = float(rate)
        self.dt = float(dt)
        self.next_step = 0

    def fire(self, k: int) -> None:
        """Record a firing at step ``k``: the next is at the step on or after the next multiple of the period."""
        count = math.floor((k * self.dt + _EPS) * self.rate) + 1
        self.next_step = max(k + 1, math.ceil(count / (self.rate * self.dt) - 1e-6))

    def due(self, k: int) -> bool:
        """Whether the sensor fires at step ``k`` (recorded as fired when it does)."""
        if k >= self.next_step:
            self.fire(k)
            return True
        return False


def compiled_or_none(function: ca.Function, cache_dir: str | None) -> ca.Function | None:
    """``function`` compiled (see :mod:`merrow.control.compiled`); None when that is not possible."""
    try:
        compiled = compile_function(function, cache_dir or Path.home() / ".cache" / "merrow" / "sim")
    except (OSError, RuntimeError, subprocess.SubprocessError) as error:
        logger.warning("could not compile the vehicle dynamics (%s): using CasADi's virtual machine", error)
        return None
    if compiled is None:
        logger.info("no C compiler found: the vehicle dynamics run in CasADi's virtual machine")
    return compiled


class DynamicsBlock:
    """``n`` integration steps under one held input, evaluated in one CasADi call.

    The function is ``mapaccum(n)`` of ``step(x, u) -> (x_next, x_dot)``; it is called
    through a CasADi function buffer that reads and writes numpy memory directly (the
    ordinary call converts every argument to and from ``DM``, which costs more than the
    integration itself).
    """

    def __init__(self, function: ca.Function, n: int) -> None:
        self.function = function  # the buffer refers to it: keep it alive
        self.n = n
        self._x = np.zeros(12)
        self._u = np.zeros((n, 10))  # one row per step: CasADi's 10 x n, column-major
        self._buffer, self._evaluate = function.buffer()
        # casadi's stubs want a size and a Buffer; at run time any numpy buffer does
        self._buffer.set_arg(0, memoryview(self._x))  # type: ignore[call-arg, arg-type]
        self._buffer.set_arg(1, memoryview(self._u))  # type: ignore[call-arg, arg-type]

    def evaluate(self, x: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """States after steps 1..n and their derivatives, both ``(n, 12)`` (fresh arrays)."""
        self._x[:] = x
        self._u[:] = u
        states = np.empty((self.n, 12))
        derivatives = np.empty((self.n, 12))
        self._buffer.set_res(0, memoryview(states))  # type: ignore[call-arg, arg-type]
        self._buffer.set_res(1, memoryview(derivatives))  # type: ignore[call-arg, arg-type]
        self._evaluate()
        return states, derivatives
