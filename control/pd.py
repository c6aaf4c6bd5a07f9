"""A 4-DOF PD law (x, y, z, yaw) with feed-forward, for tests and as a baseline.

The errors are formed in the world frame and rotated into the body frame (FRD)::

    tau_xyz = M (R^T a_ref) + D(nu_r,ref) nu_r,ref + Kp R^T (p_ref - p) + Kd R^T (v_ref - R v) + g_xyz(eta)
    tau_N   = I_z yaw_acc_ref + D_N(r_ref) r_ref + Kp_yaw wrap(yaw_ref - yaw) + Kd_yaw (yaw_rate_ref - r)
    tau_KM  = -Kp_rp [roll, pitch] - Kd_rp [p, q]

with ``nu_r,ref`` the reference velocity relative to the water (using the current in
the state, i.e. the estimate when an estimator runs) and ``g_xyz`` the net
weight/buoyancy force from :meth:`VehicleModel.restoring` (the restoring moments are
left alone: they keep the vehicle upright). The wrench goes through
:class:`~merrow.control.allocation.ThrusterAllocator`, so the thrust is within limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from merrow import checks
from merrow.control.allocation import AllocationResult, ThrusterAllocator
from merrow.control.vehicle_model import VehicleModel
from merrow.frames import FloatArray, rotation_matrix
from merrow.types import ReferenceSample, VehicleState

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, kw_only=True)
class PdGains:
    """Gains of :class:`PdController` (the vehicle file's ``pd:`` section).

    Attributes:
        kp: Proportional gains on ``[x, y, z, yaw]`` (N/m, N/m, N/m, N m/rad).
        kd: Derivative gains on ``[x, y, z, yaw]`` (N s/m, N s/m, N s/m, N m s/rad).
        kp_roll_pitch: Proportional gain holding roll and pitch at zero (N m/rad).
        kd_roll_pitch: Derivative gain on roll and pitch rates (N m s/rad).
        feedforward: Add the model's inertia and damping for the reference motion.
        rate: Rate the controller is stepped at (Hz).
    """

    kp: tuple[float, float, float, float] = (12.0, 12.0, 20.0, 2.5)
    kd: tuple[float, float, float, float] = (24.0, 24.0, 30.0, 2.0)
    kp_roll_pitch: float = 2.0
    kd_roll_pitch: float = 0.5
    feedforward: bool = True
    rate: float = 20.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.length(self, "kp", 4)
        checks.length(self, "kd", 4)
        checks.non_negative(self, "kp", "kd", "kp_roll_pitch", "kd_roll_pitch")
        checks.positive(self, "rate")


class PdController:
    """PD reference following / station keeping; implements :class:`merrow.types.Controller`.

    Args:
        model: The vehicle model (mass, damping, restoring, thrusters).
        gains: Gains and options.
        allocator: Thruster allocator; by default one on the model's thrusters.

    Attributes:
        last_allocation: Result of the most recent allocation (saturation flags), or None.
    """

    def __init__(
        self, model: VehicleModel, gains: PdGains | None = None, allocator: ThrusterAllocator | None = None
    ) -> None:
        self.model = model
        self.gains = gains or PdGains()
        self.allocator = allocator or ThrusterAllocator(model.thruster_matrix, model.thrust_min, model.thrust_max)
        self._kp = np.asarray(self.gains.kp, dtype=float)
        self._kd = np.asarray(self.gains.kd, dtype=float)
        self._mass = np.diag(model.mass_matrix)
        self._d_lin = np.diag(model.linear_damping)
        self._d_quad = np.asarray(model.quadratic_damping, dtype=float)
        self._kp_yaw, self._kd_yaw = float(self._kp[3]), float(self._kd[3])
        self._mass_n, self._d_lin_n, self._d_quad_n = (
            float(self._mass[5]),
            float(self._d_lin[5]),
            float(self._d_quad[5]),
        )
        self.last_allocation: AllocationResult | None = None

    def wrench(self, state: VehicleState, reference: ReferenceSample) -> FloatArray:
        """The body wrench ``[X, Y, Z, K, M, N]`` (N, N m) the law asks for."""
        eta = np.asarray(state.eta, dtype=float)
        nu = np.asarray(state.nu, dtype=float)
        ref_p = np.asarray(reference.position, dtype=float)
        ref_v = np.asarray(reference.velocity, dtype=float)
        ref_a = np.asarray(reference.acceleration, dtype=float)
        rot_t = rotation_matrix(eta[3:6]).T
        error_p = rot_t @ (ref_p[:3] - eta[:3])
        error_v = rot_t @ ref_v[:3] - nu[:3]
        error_yaw = (float(ref_p[3] - eta[5]) + math.pi) % _TWO_PI - math.pi  # wrap_angle on a float
        error_r = float(ref_v[3] - nu[5])
        tau = np.empty(6)
        tau[:3] = self._kp[:3] * error_p + self._kd[:3] * error_v
        tau[5] = self._kp_yaw * error_yaw + self._kd_yaw * error_r
        tau[3:5] = -self.gains.kp_roll_pitch * eta[3:5] - self.gains.kd_roll_pitch * nu[3:5]
        tau[:3] += np.asarray(self.model.restoring(eta))[:3]
        if self.gains.feedforward:
            current = np.asarray(state.current_ned, dtype=float)
            nu_ref = rot_t @ (ref_v[:3] - current)
            acc_ref = rot_t @ ref_a[:3]
            tau[:3] += self._mass[:3] * acc_ref + self._d_lin[:3] * nu_ref + self._d_quad[:3] * np.abs(nu_ref) * nu_ref
            yaw_rate, yaw_acc = float(ref_v[3]), float(ref_a[3])
            tau[5] += self._mass_n * yaw_acc + self._d_lin_n * yaw_rate + self._d_quad_n * abs(yaw_rate) * yaw_rate
        return tau

    def step(self, t: float, state: VehicleState, reference: ReferenceSample) -> FloatArray:
        """Thruster forces (N) within limits for time ``t`` (s)."""
        self.last_allocation = self.allocator.allocate(self.wrench(state, reference))
        return self.last_allocation.thrust
