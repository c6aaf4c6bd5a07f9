"""Thruster allocation: body wrench -> thruster forces within their limits.

The allocation solves the bounded, weighted least-squares problem::

    min_f || W (B f - tau) ||^2   subject to   f_min <= f <= f_max

with the unconstrained weighted pseudo-inverse as the fast path (taken whenever it
already respects the limits) and scipy's bounded-variable least squares otherwise.
Axis weights give priority: with the default weights heave, roll and pitch (depth
keeping and attitude, what keeps the vehicle off the seabed and the structure) are
honoured before surge, sway and yaw when the thrusters cannot deliver everything.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import lsq_linear

from merrow.frames import FloatArray

DEFAULT_AXIS_WEIGHTS: tuple[float, ...] = (1.0, 1.0, 4.0, 4.0, 4.0, 1.0)
"""Weights on ``[X, Y, Z, K, M, N]``: heave, roll and pitch first."""


@dataclass(frozen=True)
class AllocationResult:
    """Outcome of one allocation.

    Attributes:
        thrust: Thruster forces (N), within limits.
        achieved_wrench: ``B @ thrust``, the wrench really produced.
        saturated: Per-thruster flag, True where a thruster sits at a limit while the
            requested wrench was not reached.
        wrench_error: ``achieved_wrench - requested``.
    """

    thrust: FloatArray
    achieved_wrench: FloatArray
    saturated: NDArray[np.bool_]
    wrench_error: FloatArray

    @property
    def any_saturated(self) -> bool:
        """True when at least one thruster saturated."""
        return bool(np.any(self.saturated))


class ThrusterAllocator:
    """Allocates body wrenches to thrusters.

    Args:
        thruster_matrix: (6, n) map from thruster forces to body wrench.
        thrust_min: Lower limits (N), negative for reverse thrust.
        thrust_max: Upper limits (N).
        axis_weights: Priority of each wrench axis ``[X, Y, Z, K, M, N]``, all > 0.
    """

    def __init__(
        self,
        thruster_matrix: ArrayLike,
        thrust_min: ArrayLike,
        thrust_max: ArrayLike,
        axis_weights: ArrayLike = DEFAULT_AXIS_WEIGHTS,
    ) -> None:
        self.thruster_matrix = np.asarray(thruster_matrix, dtype=float)
        self.thrust_min = np.asarray(thrust_min, dtype=float)
        self.thrust_max = np.asarray(thrust_max, dtype=float)
        self.axis_weights = np.asarray(axis_weights, dtype=float)
        if self.thruster_matrix.shape != (6, self.thrust_min.size) or self.thrust_max.shape != self.thrust_min.shape:
            raise ValueError(
                "expected a (6, n) thruster matrix and n limits, got "
                f"{self.thruster_matrix.shape}, {self.thrust_min.shape}, {self.thrust_max.shape}"
            )
        if self.axis_weights.shape != (6,) or np.any(self.axis_weights <= 0):
            raise ValueError(f"expected 6 positive axis weights, got {self.axis_weights}")
        self._weighted = self.axis_weights[:, None] * self.thruster_matrix
        self._pinv = np.linalg.pinv(self._weighted)
        # np.isclose(thrust, limit) written out once: |thrust - limit| <= 1e-8 + 1e-5 |limit|.
        self._tol_min = 1e-8 + 1e-5 * np.abs(self.thrust_min)
        self._tol_max = 1e-8 + 1e-5 * np.abs(self.thrust_max)

    def allocate(self, wrench: ArrayLike) -> AllocationResult:
        """Thruster forces for a requested body wrench ``[X, Y, Z, K, M, N]`` (N, N m).

        Raises:
            ValueError: if the wrench is not 6 finite numbers.
        """
        tau = np.asarray(wrench, dtype=float)
        if tau.shape != (6,) or not np.isfinite(tau).all():
            raise ValueError(f"expected a finite wrench of 6 components, got {tau}")
        target = self.axis_weights * tau
        thrust = self._pinv @ target
        if (thrust < self.thrust_min).any() or (thrust > self.thrust_max).any():
            thrust = lsq_linear(self._weighted, target, bounds=(self.thrust_min, self.thrust_max), method="bvls").x
        thrust = np.minimum(np.maximum(thrust, self.thrust_min), self.thrust_max)  # np.clip, without its overhead
        achieved = self.thruster_matrix @ thrust
        error = achieved - tau
        reached = float(np.abs(error).max()) <= 1e-6 * max(1.0, float(np.abs(tau).max()))
        if reached:  # nothing counts as saturated when the wrench was delivered
            saturated = np.zeros(thrust.shape, dtype=bool)
        else:
            saturated = (np.abs(thrust - self.thrust_min) <= self._tol_min) | (
                np.abs(thrust - self.thrust_max) <= self._tol_max
            )
        return AllocationResult(thrust=thrust, achieved_wrench=achieved, saturated=saturated, wrench_error=error)
