"""Fossen 6-DOF vehicle model: the one source of truth for simulator and MPC.

Equations of motion (Fossen 2011, ch. 6-10), body frame FRD, world frame NED::

    eta_dot = J(eta) nu
    (M_RB + M_A) nu_dot = tau - C_RB(nu) nu - C_A(nu_r) nu_r - D(nu_r) nu_r - g(eta)
                          + M_A nu_c_dot

with ``nu_r = nu - nu_c`` the velocity relative to the water, ``nu_c = [R^T v_c, 0]``
the current in body axes (``v_c`` a NED velocity, slowly varying), and
``nu_c_dot = [-omega x R^T v_c, 0]`` for a current steady in the world frame.
Coriolis terms use the general skew form of Fossen's Theorem 3.2, valid for any
symmetric mass matrix (so CG offsets and added mass share one formula).
Damping is ``D(nu_r) = D_lin + diag(D_quad * |nu_r|)``; restoring forces come from
weight at ``r_G`` and buoyancy at ``r_B``.

The equations are written once against a tiny backend (:data:`NUMPY` or
:data:`CASADI`) so the same code yields numpy arrays for the simulator and CasADi
expressions for the MPC.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from merrow import checks
from merrow.control.trajectory import VehicleLimits
from merrow.frames import FloatArray

GRAVITY = 9.81
"""Gravitational acceleration (m/s^2)."""


@dataclass(frozen=True)
class ThrusterSpec:
    """One thruster.

    Attributes:
        name: Label used in logs.
        position: Position in the body frame, FRD (m).
        direction: Direction of positive thrust on the vehicle, FRD; normalised on construction.
        max_forward: Largest positive thrust (N).
        max_reverse: Largest thrust in reverse, as a positive number (N).
    """

    name: str
    position: tuple[float, float, float]
    direction: tuple[float, float, float]
    max_forward: float
    max_reverse: float

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.length(self, "position", 3)
        checks.length(self, "direction", 3)
        checks.positive(self, "max_forward", "max_reverse")
        norm = math.sqrt(sum(c * c for c in self.direction))
        checks.require(norm > 1e-9, "direction", f"expected a non-zero direction vector, got {list(self.direction)}")
        object.__setattr__(self, "direction", tuple(float(c) / norm for c in self.direction))


@dataclass(frozen=True, kw_only=True)
class VehicleParameters:
    """Hydrodynamic and actuator parameters of a vehicle (Fossen 6-DOF model).

    Attributes:
        name: Human-readable name.
        source: Where the parameters come from (publication, estimate and reasoning).
        estimated: True when the parameter set is estimated rather than published.
        mass: Mass in air (kg).
        displaced_volume: Displaced water volume (m^3); buoyancy = density * g * volume.
        center_of_gravity: ``r_G`` in the body frame, FRD (m).
        center_of_buoyancy: ``r_B`` in the body frame, FRD (m); above CG means negative z.
        inertia: Principal moments about the body axes at the origin (kg m^2).
        added_mass: Diagonal added mass ``[X_udot, Y_vdot, Z_wdot, K_pdot, M_qdot, N_rdot]``
            as positive numbers (kg, kg m^2).
        linear_damping: Diagonal linear damping, positive (N s/m, N m s/rad).
        quadratic_damping: Diagonal quadratic damping, positive (N s^2/m^2, N m s^2/rad^2).
        size: Bounding box ``[length, width, height]`` of the vehicle (m), centred on the
            body origin; used for collision checking.
        thrusters: The thrusters (at least one).
        thruster_lag: First-order time constant of every thruster's force response to
            its command (s); 0 for instant thrust. The simulator flies it and the EKF's
            model update assumes it; the MPC's model does not.
        limits: Trajectory limits.
    """

    name: str
    source: str
    estimated: bool
    mass: float
    displaced_volume: float
    center_of_gravity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    center_of_buoyancy: tuple[float, float, float]
    inertia: tuple[float, float, float]
    added_mass: tuple[float, float, float, float, float, float]
    linear_damping: tuple[float, float, float, float, float, float]
    quadratic_damping: tuple[float, float, float, float, float, float]
    size: tuple[float, float, float]
    thrusters: tuple[ThrusterSpec, ...] = field(default_factory=tuple)
    thruster_lag: float = 0.0
    limits: VehicleLimits

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "mass", "displaced_volume", "inertia", "size")
        checks.non_negative(self, "added_mass", "linear_damping", "quadratic_damping", "thruster_lag")
        for name, n in (
            ("center_of_gravity", 3),
            ("center_of_buoyancy", 3),
            ("inertia", 3),
            ("size", 3),
            ("added_mass", 6),
            ("linear_damping", 6),
            ("quadratic_damping", 6),
        ):
            checks.length(self, name, n)
        checks.require(len(self.thrusters) >= 1, "thrusters", "expected at least one thruster")
        object.__setattr__(self, "thrusters", tuple(self.thrusters))
        rank = controllable_axes_rank(self.thrusters)
        checks.require(
            rank == len(CONTROLLED_AXES),
            "thrusters",
            f"the {len(self.thrusters)} thruster(s) can drive only "
            f"{rank} of {', '.join(CONTROLLED_AXES)} independently "
            "(rank of the surge, sway, heave and yaw rows of the thruster matrix), the controllers need all 4",
        )


CONTROLLED_AXES = ("surge", "sway", "heave", "yaw")
"""The body axes the controllers command; the thrusters must drive each independently."""


def controllable_axes_rank(thrusters: tuple[ThrusterSpec, ...]) -> int:
    """Rank of the surge, sway, heave and yaw rows (0, 1, 2, 5) of the thruster matrix.

    The matrix maps thruster forces to the body wrench: a thruster contributes its
    direction to the forces and ``position x direction`` to the moments, as
    :class:`VehicleModel` builds it.
    """
    if not thrusters:
        return 0
    positions = np.array([t.position for t in thrusters], dtype=float)
    directions = np.array([t.direction for t in thrusters], dtype=float)
    rows = np.vstack([directions.T, np.cross(positions, directions)[:, 2]])
    return int(np.linalg.matrix_rank(rows, tol=1e-6 * max(1.0, float(np.abs(rows).max()))))


@dataclass(frozen=True)
class Backend:
    """The handful of operations the model equations need.

    Attributes:
        name: ``"numpy"`` or ``"casadi"``.
        sin: Elementwise sine.
        cos: Elementwise cosine.
        tan: Elementwise tangent.
        abs: Elementwise absolute value.
        vector: Builds a column vector from a list of scalars.
        concat: Stacks vectors vertically.
        matvec: Constant numpy matrix times a backend vector.
    """

    name: str
    sin: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    tan: Callable[[Any], Any]
    abs: Callable[[Any], Any]
    vector: Callable[[list[Any]], Any]
    concat: Callable[[list[Any]], Any]
    matvec: Callable[[FloatArray, Any], Any]


NUMPY = Backend(
    name="numpy",
    sin=np.sin,
    cos=np.cos,
    tan=np.tan,
    abs=np.abs,
    vector=lambda items: np.array(items, dtype=float),
    concat=np.concatenate,
    matvec=lambda matrix, v: matrix @ v,
)
CASADI = Backend(
    name="casadi",
    sin=ca.sin,
    cos=ca.cos,
    tan=ca.tan,
    abs=ca.fabs,
    vector=lambda items: ca.vertcat(*items),
    concat=lambda items: ca.vertcat(*items),
    matvec=lambda matrix, v: ca.mtimes(ca.DM(matrix), v),
)


def _cross(b: Backend, a: Any, c: Any) -> Any:
    return b.vector([a[1] * c[2] - a[2] * c[1], a[2] * c[0] - a[0] * c[2], a[0] * c[1] - a[1] * c[0]])


def _rotation(b: Backend, rpy: Any) -> list[list[Any]]:
    """Body-to-NED rotation (ZYX Euler) as nested lists of backend scalars."""
    cr, sr = b.cos(rpy[0]), b.sin(rpy[0])
    cp, sp = b.cos(rpy[1]), b.sin(rpy[1])
    cy, sy = b.cos(rpy[2]), b.sin(rpy[2])
    return [
        [cy * cp, -sy * cr + cy * sp * sr, sy * sr + cy * cr * sp],
        [sy * cp, cy * cr + sr * sp * sy, -cy * sr + sp * sy * cr],
        [-sp, cp * sr, cp * cr],
    ]


def _rows_times(b: Backend, rows: list[list[Any]], v: Any) -> Any:
    return b.vector([r[0] * v[0] + r[1] * v[1] + r[2] * v[2] for r in rows])


def _transpose(rows: list[list[Any]]) -> list[list[Any]]:
    return [[rows[j][i] for j in range(3)] for i in range(3)]


def _coriolis_times(b: Backend, mass: FloatArray, nu: Any) -> Any:
    """``C(nu) nu`` for a symmetric 6x6 mass matrix (Fossen 2011, Thm 3.2)."""
    v, w = nu[0:3], nu[3:6]
    lin = b.matvec(mass[:3, :3], v) + b.matvec(mass[:3, 3:], w)
    ang = b.matvec(mass[3:, :3], v) + b.matvec(mass[3:, 3:], w)
    return b.concat([_cross(b, w, lin), _cross(b, v, lin) + _cross(b, w, ang)])


class VehicleModel:
    """The vehicle's dynamics, thruster geometry and limits built from :class:`VehicleParameters`.

    State ``x = [eta (6), nu (6)]`` as in :mod:`merrow.frames`; input ``tau`` a body
    wrench ``[X, Y, Z, K, M, N]`` (N, N m) or thruster forces through
    :attr:`thruster_matrix`.

    Args:
        config: The vehicle parameters.
        water_density: Density of the water (kg/m^3).
    """

    def __init__(self, config: VehicleParameters, water_density: float = 1025.0) -> None:
        self.config = config
        self.water_density = float(water_density)
        m = config.mass
        r_g = np.asarray(config.center_of_gravity, dtype=float)
        self.r_g = r_g
        self.r_b = np.asarray(config.center_of_buoyancy, dtype=float)
        self.weight = m * GRAVITY
        self.buoyancy = self.water_density * GRAVITY * config.displaced_volume
        s_rg = np.array([[0.0, -r_g[2], r_g[1]], [r_g[2], 0.0, -r_g[0]], [-r_g[1], r_g[0], 0.0]])
        inertia = np.diag(config.inertia)
        self.rigid_body_mass = np.block([[m * np.eye(3), -m * s_rg], [m * s_rg, inertia]])
        self.added_mass = np.diag(config.added_mass)
        self.mass_matrix = self.rigid_body_mass + self.added_mass
        self.mass_matrix_inv = np.linalg.inv(self.mass_matrix)
        self.linear_damping = np.diag(config.linear_damping)
        self.quadratic_damping = np.asarray(config.quadratic_damping, dtype=float)
        self._quadratic_damping_matrix = np.diag(self.quadratic_damping)
        positions = np.array([t.position for t in config.thrusters], dtype=float)
        directions = np.array([t.direction for t in config.thrusters], dtype=float)
        self.thruster_matrix: FloatArray = np.vstack([directions.T, np.cross(positions, directions).T])
        """(6, n) map from thruster forces to the body wrench."""
        self.thrust_min: FloatArray = -np.array([t.max_reverse for t in config.thrusters], dtype=float)
        self.thrust_max: FloatArray = np.array([t.max_forward for t in config.thrusters], dtype=float)

    @property
    def n_thrusters(self) -> int:
        """Number of thrusters."""
        return self.thruster_matrix.shape[1]

    def restoring(self, eta: Any, backend: Backend = NUMPY) -> Any:
        """Restoring wrench ``g(eta)`` from weight and buoyancy (Fossen eq. 4.6)."""
        b = backend
        w, bu = self.weight, self.buoyancy
        xg, yg, zg = self.r_g
        xb, yb, zb = self.r_b
        sr, cr = b.sin(eta[3]), b.cos(eta[3])
        sp, cp = b.sin(eta[4]), b.cos(eta[4])
        return b.vector(
            [
                (w - bu) * sp,
                -(w - bu) * cp * sr,
                -(w - bu) * cp * cr,
                -(yg * w - yb * bu) * cp * cr + (zg * w - zb * bu) * cp * sr,
                (zg * w - zb * bu) * sp + (xg * w - xb * bu) * cp * cr,
                -(xg * w - xb * bu) * cp * sr - (yg * w - yb * bu) * sp,
            ]
        )

    def current_in_body(self, eta: Any, current_ned: Any, backend: Backend = NUMPY) -> Any:
        """The NED current velocity ``v_c`` expressed in body axes, ``R^T v_c``."""
        return _rows_times(backend, _transpose(_rotation(backend, eta[3:6])), current_ned)

    def acceleration(self, eta: Any, nu: Any, tau: Any, current_ned: Any, backend: Backend = NUMPY) -> Any:
        """Body acceleration ``nu_dot`` for wrench ``tau`` in current ``current_ned`` (NED, m/s)."""
        b = backend
        v_c = self.current_in_body(eta, current_ned, b)
        zero3 = b.vector([0.0, 0.0, 0.0])
        nu_c = b.concat([v_c, zero3])
        nu_r = nu - nu_c
        nu_c_dot = b.concat([-_cross(b, nu[3:6], v_c), zero3])
        damping = b.matvec(self.linear_damping, nu_r) + b.matvec(self._quadratic_damping_matrix, b.abs(nu_r) * nu_r)
        rhs = (
            tau
            - _coriolis_times(b, self.rigid_body_mass, nu)
            - _coriolis_times(b, self.added_mass, nu_r)
            - damping
            - self.restoring(eta, b)
            + b.matvec(self.added_mass, nu_c_dot)
        )
        return b.matvec(self.mass_matrix_inv, rhs)

    def kinematics(self, eta: Any, nu: Any, backend: Backend = NUMPY) -> Any:
        """``eta_dot = J(eta) nu`` (ZYX Euler; singular at pitch = +-90 deg)."""
        b = backend
        rows = _rotation(b, eta[3:6])
        sr, cr = b.sin(eta[3]), b.cos(eta[3])
        cp, tp = b.cos(eta[4]), b.tan(eta[4])
        p, q, r = nu[3], nu[4], nu[5]
        euler_rates = b.vector([p + sr * tp * q + cr * tp * r, cr * q - sr * r, sr / cp * q + cr / cp * r])
        return b.concat([_rows_times(b, rows, nu[0:3]), euler_rates])

    def derivative(self, x: Any, tau: Any, current_ned: Any, backend: Backend = NUMPY) -> Any:
        """State derivative ``[eta_dot, nu_dot]`` for ``x = [eta, nu]``."""
        eta, nu = x[0:6], x[6:12]
        return backend.concat(
            [self.kinematics(eta, nu, backend), self.acceleration(eta, nu, tau, current_ned, backend)]
        )

    def rk4_step(self, x: ArrayLike, tau: ArrayLike, current_ned: ArrayLike, dt: float) -> FloatArray:
        """One classic Runge-Kutta step of length ``dt`` (s) with inputs held constant (numpy)."""
        x = np.asarray(x, dtype=float)
        tau = np.asarray(tau, dtype=float)
        current_ned = np.asarray(current_ned, dtype=float)
        k1 = self.derivative(x, tau, current_ned)
        k2 = self.derivative(x + 0.5 * dt * k1, tau, current_ned)
        k3 = self.derivative(x + 0.5 * dt * k2, tau, current_ned)
        k4 = self.derivative(x + dt * k3, tau, current_ned)
        return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def casadi_rk4_step(self) -> ca.Function:
        """``step(x[12], tau[6], current_ned[3], dt) -> x_next[12]``: :meth:`rk4_step` as a CasADi function.

        It is about 6x faster to evaluate than the numpy path (the simulator's integrator).
        """
        f = self.casadi_derivative()
        x = ca.SX.sym("x", 12)
        tau = ca.SX.sym("tau", 6)
        current = ca.SX.sym("current_ned", 3)
        dt = ca.SX.sym("dt")
        k1 = f(x, tau, current)
        k2 = f(x + 0.5 * dt * k1, tau, current)
        k3 = f(x + 0.5 * dt * k2, tau, current)
        k4 = f(x + dt * k3, tau, current)
        return ca.Function(
            "vehicle_rk4_step",
            [x, tau, current, dt],
            [x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)],
            ["x", "tau", "current_ned", "dt"],
            ["x_next"],
        )

    def casadi_derivative(self) -> ca.Function:
        """``f(x[12], tau[6], current_ned[3]) -> x_dot[12]`` as a CasADi function (SX)."""
        x = ca.SX.sym("x", 12)
        tau = ca.SX.sym("tau", 6)
        current = ca.SX.sym("current_ned", 3)
        return ca.Function(
            "vehicle_derivative",
            [x, tau, current],
            [self.derivative(x, tau, current, CASADI)],
            ["x", "tau", "current_ned"],
            ["x_dot"],
        )

    def wrench_from_thrust(self, thrust: ArrayLike) -> FloatArray:
        """Body wrench produced by thruster forces (N), after clipping to their limits."""
        return self.thruster_matrix @ np.clip(np.asarray(thrust, dtype=float), self.thrust_min, self.thrust_max)
