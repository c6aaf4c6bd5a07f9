"""Nonlinear model predictive control in CasADi with water-current compensation.

The prediction model is the shared Fossen model of :mod:`merrow.control.vehicle_model`
reduced to 4 DOF (surge, sway, heave, yaw) by evaluating its CasADi expressions with
roll, pitch, ``p`` and ``q`` fixed at zero; roll and pitch are passively stable and
left to a small attitude damper added after the optimisation. The MPC state is
``[x, y, z, yaw, u, v, w, r]`` (NED position, yaw, FRD body velocity), the inputs are
the thruster forces (N) with their saturation bounds, and the estimated water current
(NED, m/s) enters the model as a parameter, so the hydrodynamics see the relative
velocity.

Problem (multiple shooting, RK4 per interval; the stage state carries the previous
thrust so that the rate cost stays stage-wise, as HPIPM's OCP structure needs)::

    min  sum_k |x_k - r_k|_Q + |u_k|_R + |u_k - u_{k-1}|_S + |B_KM u_k|_T  + |x_N - r_N|_QN
    s.t. x_{k+1} = F(x_k, u_k, v_c),  x_0 = measured,  f_min <= u_k <= f_max

The reference's world-frame velocity is rotated into body axes along the reference
heading; references further than ``max_position_error`` / ``max_yaw_error`` are pulled
towards the vehicle, which keeps the QP well scaled on large steps.

Solvers: ``"rti"`` (default) is a real-time iteration: once per control tick the
problem is linearised at the previous solution shifted by one interval (one CasADi
function for gradient, constraint values and Jacobian) and one structured QP is
solved with HPIPM (or qrqp). The duals are not carried over, so the Hessian is the
constant Hessian of the quadratic cost (Gauss-Newton). ``"ipopt"`` solves the NLP to
convergence (for reference; several times slower). With ``jit`` the linearisation is
compiled to C once and loaded from a cache directory keyed by a hash of its code.

Failures (an exception, a non-finite result, a QP that did not solve, or a solve
slower than the deadline by CasADi's own timer) fall back to the previous plan
shifted by one tick, then to station keeping on the last good estimate; every event
is counted in :attr:`MPCController.status` and logged. A QP that stops at HPIPM's
iteration limit or minimum step still gives a usable RTI step; it is counted as
inexact.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, get_args

import casadi as ca
import numpy as np

from merrow import checks
from merrow.control.allocation import ThrusterAllocator
from merrow.control.compiled import compile_function
from merrow.control.vehicle_model import CASADI, VehicleModel
from merrow.frames import FloatArray, wrap_angle
from merrow.types import ReferenceSample, Trajectory, VehicleState

logger = logging.getLogger(__name__)

N_STATES = 8
"""MPC state size: ``[x, y, z, yaw, u, v, w, r]``."""

SOLVE_TIME_HISTORY = 100_000
"""Number of solve times kept in :attr:`MPCStatus.solve_times` (about 3 h at 10 Hz)."""

_FULL_FROM_REDUCED = (0, 1, 2, 5, 6, 7, 8, 11)  # indices of the 12-state x kept in 4 DOF
_USABLE_QP_STATUS = ("1", "2")  # HPIPM: iteration limit, minimum step: a usable iterate

Solver = Literal["rti", "ipopt"]
"""NLP scheme: one real-time iteration per tick, or IPOPT to convergence."""

QpSolver = Literal["hpipm", "qrqp"]
"""QP solver of the RTI scheme."""

HORIZON_RANGE = (2, 200)
"""Allowed ``horizon`` (shooting intervals), both ends included: with fewer than 2 the
shifted-plan fallback has no step to shift to; 200 is 20 s at 10 Hz, beyond which the
QP (linear in the horizon) no longer fits a control tick."""


@dataclass(frozen=True, kw_only=True)
class MPCSettings:
    """Settings of :class:`MPCController` (the vehicle file's ``mpc:`` section).

    Attributes:
        horizon: Number of shooting intervals ``N``, in :data:`HORIZON_RANGE`.
        dt: Interval length (s), in (0, 1]; the controller is meant to be stepped at
            ``1 / dt``.
        position_weight: Weights on the errors of ``[x, y, z]`` (1/m^2) and yaw (1/rad^2).
        velocity_weight: Weights on the errors of ``[u, v, w]`` (s^2/m^2) and ``r`` (s^2/rad^2).
        terminal_factor: Multiplier of the position and velocity weights at the last node.
        thrust_weight: Weight on each thruster force (1/N^2).
        thrust_rate_weight: Weight on each thruster's change between intervals (1/N^2).
        tilt_moment_weight: Weight on the roll and pitch moments the thrusters produce
            (1/(N m)^2); the 4-DOF model does not see them.
        tilt_gains: ``(kp, kd)`` of the roll/pitch damper added after the optimisation
            (N m/rad, N m s/rad).
        solver: ``"rti"`` (one SQP iteration per tick) or ``"ipopt"`` (converged, several
            times slower; for reference).
        qp_solver: QP solver of the RTI scheme, ``"hpipm"`` or ``"qrqp"``.
        deadline: Longest accepted solve (s, CasADi's wall-clock statistics); ``None``
            (the default) disables the check, which keeps simulations deterministic; on
            the vehicle set it (e.g. 0.05 s for a 10 Hz loop).
        max_shifted_steps: Consecutive failures bridged with the previous shifted plan
            before station keeping takes over.
        station_gains: ``(kp, kd)`` of the station-keeping fallback per unit mass
            (1/s^2, 1/s), applied on x, y, z and yaw.
        max_position_error: Distance (m) beyond which reference nodes are pulled
            towards the vehicle (reference saturation for large steps).
        max_yaw_error: Largest yaw error (rad) given to the optimiser.
        compensate_current: Feed the state's current estimate to the model (``False``
            ignores it, for comparison).
        jit: Compile the NLP functions to C once and load them from ``jit_cache_dir``.
        jit_cache_dir: Directory of compiled solvers, keyed by a hash of the generated
            code; ``None`` uses ``~/.cache/merrow/mpc``.
    """

    horizon: int = 20
    dt: float = 0.1
    position_weight: tuple[float, float, float, float] = (200.0, 200.0, 200.0, 50.0)
    velocity_weight: tuple[float, float, float, float] = (10.0, 10.0, 10.0, 2.0)
    terminal_factor: float = 5.0
    thrust_weight: float = 1e-4
    thrust_rate_weight: float = 2e-3
    tilt_moment_weight: float = 100.0
    tilt_gains: tuple[float, float] = (20.0, 5.0)
    solver: Solver = "rti"
    qp_solver: QpSolver = "hpipm"
    deadline: float | None = None
    max_shifted_steps: int = 5
    station_gains: tuple[float, float] = (1.0, 2.0)
    max_position_error: float = 2.0
    max_yaw_error: float = 1.0
    compensate_current: bool = True
    jit: bool = False
    jit_cache_dir: str | None = None

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.in_range(self, "horizon", *HORIZON_RANGE)
        checks.in_range(self, "dt", 0.0, 1.0, low_open=True)
        checks.length(self, "position_weight", 4)
        checks.length(self, "velocity_weight", 4)
        checks.length(self, "tilt_gains", 2)
        checks.length(self, "station_gains", 2)
        checks.non_negative(
            self,
            "position_weight",
            "velocity_weight",
            "terminal_factor",
            "thrust_weight",
            "thrust_rate_weight",
            "tilt_moment_weight",
            "tilt_gains",
            "station_gains",
            "max_shifted_steps",
        )
        checks.positive(self, "deadline", "max_position_error", "max_yaw_error")
        checks.one_of(self, "solver", get_args(Solver))
        checks.one_of(self, "qp_solver", get_args(QpSolver))
        checks.require(
            self.jit_cache_dir is None or self.jit_cache_dir != "",
            "jit_cache_dir",
            "expected a directory or null, got an empty string",
        )


@dataclass
class MPCStatus:
    """Counters and flags of a running :class:`MPCController`.

    Attributes:
        solves: Solver calls made.
        failures: Solves that failed (exception, non-finite or unsuccessful result).
        overruns: Solves slower than the deadline.
        inexact: Solves whose QP stopped at its iteration limit or minimum step; the
            iterate is used (it is one RTI step anyway).
        shifted_plan_steps: Ticks served from the previous shifted plan.
        station_keeping_steps: Ticks served by the station-keeping fallback.
        bad_states: Ticks whose state estimate was not finite.
        bad_state: True while the latest state estimate was not finite.
        last_solve_time: Wall time of the latest solve by CasADi's statistics (s).
        solve_times: Wall times of the latest solves (s), at most ``SOLVE_TIME_HISTORY``.
        mode: What produced the latest command: ``"mpc"``, ``"shifted"`` or ``"station"``.
    """

    solves: int = 0
    failures: int = 0
    overruns: int = 0
    inexact: int = 0
    shifted_plan_steps: int = 0
    station_keeping_steps: int = 0
    bad_states: int = 0
    bad_state: bool = False
    last_solve_time: float = 0.0
    solve_times: deque[float] = field(default_factory=lambda: deque(maxlen=SOLVE_TIME_HISTORY))
    mode: str = "mpc"


def reduced_dynamics(model: VehicleModel) -> ca.Function:
    """``f(x[8], thrust[n], current_ned[3]) -> x_dot[8]``: the shared model in 4 DOF.

    The 12-state CasADi expressions of :meth:`VehicleModel.derivative` are evaluated
    with roll, pitch, ``p`` and ``q`` at zero and the reduced rows picked out.
    """
    x = ca.SX.sym("x", N_STATES)
    thrust = ca.SX.sym("thrust", model.n_thrusters)
    current = ca.SX.sym("current_ned", 3)
    zero = ca.SX(0.0)
    full = ca.vertcat(x[0], x[1], x[2], zero, zero, x[3], x[4], x[5], x[6], zero, zero, x[7])
    tau = ca.mtimes(ca.DM(model.thruster_matrix), thrust)
    x_dot = model.derivative(full, tau, current, CASADI)
    return ca.Function(
        "reduced_dynamics",
        [x, thrust, current],
        [x_dot[list(_FULL_FROM_REDUCED)]],
        ["x", "thrust", "current_ned"],
        ["x_dot"],
    )


def reduced_rk4(model: VehicleModel, dt: float) -> ca.Function:
    """``F(x[8], thrust[n], current_ned[3]) -> x_next[8]``: one RK4 step of :func:`reduced_dynamics`."""
    f = reduced_dynamics(model)
    x = ca.SX.sym("x", N_STATES)
    u = ca.SX.sym("thrust", model.n_thrusters)
    c = ca.SX.sym("current_ned", 3)
    k1 = f(x, u, c)
    k2 = f(x + 0.5 * dt * k1, u, c)
    k3 = f(x + 0.5 * dt * k2, u, c)
    k4 = f(x + dt * k3, u, c)
    return ca.Function("reduced_rk4", [x, u, c], [x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)])


def extrapolated_reference(sample: ReferenceSample, times: FloatArray) -> FloatArray:
    """Reference ``[x, y, z, yaw, vx, vy, vz, yaw_rate]`` (world frame) at ``times`` (s) from one sample.

    The sample is extrapolated with its constant acceleration.
    """
    tau = np.asarray(times, dtype=float)[:, None] - sample.t
    pos = sample.position[None, :] + sample.velocity[None, :] * tau + 0.5 * sample.acceleration[None, :] * tau**2
    vel = sample.velocity[None, :] + sample.acceleration[None, :] * tau
    return np.hstack([pos, vel])


def trajectory_reference(trajectory: Trajectory, times: FloatArray) -> FloatArray:
    """Reference ``[x, y, z, yaw, vx, vy, vz, yaw_rate]`` (world frame) sampled from a trajectory."""
    rows = []
    for t in times:
        s = trajectory.sample(float(t))
        rows.append(np.concatenate([s.position, s.velocity]))
    return np.array(rows)


class MPCController:
    """CasADi NMPC tracking a 4-DOF reference with thruster forces; implements ``Controller``.

    Args:
        model: The shared vehicle model.
        settings: Horizon, weights, solver and fallback settings.
        trajectory: Optional trajectory sampled over the horizon; without it the
            reference sample given to :meth:`step` is extrapolated.

    Raises:
        ValueError: on inconsistent settings.
    """

    def __init__(
        self, model: VehicleModel, settings: MPCSettings | None = None, trajectory: Trajectory | None = None
    ) -> None:
        self.model = model
        self.settings = settings or MPCSettings()
        self.trajectory = trajectory
        self.status = MPCStatus()
        s = self.settings
        self._n = s.horizon
        self._nu = model.n_thrusters
        self._nx = N_STATES + self._nu
        self._allocator = ThrusterAllocator(model.thruster_matrix, model.thrust_min, model.thrust_max)
        self._tilt_map = np.linalg.pinv(model.thruster_matrix)[:, 3:5]
        self._solver = self._build_solver()
        n_w = self._nx * (self._n + 1) + self._nu * self._n
        self._lbw = np.full(n_w, -np.inf)
        self._ubw = np.full(n_w, np.inf)
        for k in range(self._n):
            i = self._u_index(k)
            self._lbw[i : i + self._nu] = model.thrust_min
            self._ubw[i : i + self._nu] = model.thrust_max
        self._w_guess: FloatArray | None = None
        self._plan: FloatArray | None = None  # (N, nu) thrust plan of the latest good solve
        self._plan_age = 0
        self._last_thrust = np.zeros(self._nu)
        self._last_good_state: VehicleState | None = None
        self._hold_pose: FloatArray | None = None

    # ---- problem construction -------------------------------------------------
    def _x_index(self, k: int) -> int:
        return k * (self._nx + self._nu)

    def _u_index(self, k: int) -> int:
        return k * (self._nx + self._nu) + self._nx

    def _build_solver(self) -> _RtiSolver | _IpoptSolver:
        s, n, nu = self.settings, self._n, self._nu
        step = reduced_rk4(self.model, s.dt)
        n_ref = 8 * (n + 1)
        p = ca.SX.sym("p", n_ref + 3)
        ref = ca.reshape(p[:n_ref], 8, n + 1)
        current = p[n_ref : n_ref + 3]
        # stage state = [x (8), previous thrust (nu)]: keeps the rate cost stage-wise for HPIPM
        xs = [ca.SX.sym(f"x{k}", self._nx) for k in range(n + 1)]
        us = [ca.SX.sym(f"u{k}", nu) for k in range(n)]
        q = ca.DM(list(s.position_weight) + list(s.velocity_weight))
        b_km = ca.DM(self.model.thruster_matrix[3:5, :])
        cost = ca.SX(0.0)
        gaps = []
        for k in range(n):
            e = xs[k][:N_STATES] - ref[:, k]
            cost += ca.sumsqr(ca.sqrt(q) * e)
            cost += s.thrust_weight * ca.sumsqr(us[k]) + s.thrust_rate_weight * ca.sumsqr(us[k] - xs[k][N_STATES:])
            cost += s.tilt_moment_weight * ca.sumsqr(ca.mtimes(b_km, us[k]))
            gaps.append(ca.vertcat(step(xs[k][:N_STATES], us[k], current), us[k]) - xs[k + 1])
        e = xs[n][:N_STATES] - ref[:, n]
        cost += s.terminal_factor * ca.sumsqr(ca.sqrt(q) * e)
        w = []
        for k in range(n):
            w += [xs[k], us[k]]
        w.append(xs[n])
        w_all = ca.vertcat(*w)
        g_all = ca.vertcat(*gaps)
        if s.solver == "ipopt":
            return _IpoptSolver({"x": w_all, "p": p, "f": cost, "g": g_all})
        # RTI: one QP around the shifted guess; the Hessian is the constant cost Hessian
        # (Gauss-Newton, no constraint curvature as the duals are not warm-started)
        hessian = ca.Function("h", [w_all, p], [ca.hessian(cost, w_all)[0]])(
            np.zeros(w_all.shape[0]), np.zeros(p.shape[0])
        )
        linearisation = ca.Function(
            "mpc_linearisation",
            [w_all, p],
            [ca.gradient(cost, w_all), g_all, ca.jacobian(g_all, w_all)],
            ["w", "p"],
            ["grad", "g", "jac"],
            {"record_time": True},
        )
        if s.jit:
            linearisation = _compiled(linearisation, s.jit_cache_dir)
        return _RtiSolver(linearisation, ca.sparsify(hessian), s.qp_solver, n, self._nx, nu)

    # ---- control step ---------------------------------------------------------
    def step(self, t: float, state: VehicleState, reference: ReferenceSample) -> FloatArray:
        """Thruster forces (N) for time ``t`` (s): one MPC tick with fallbacks.

        Args:
            t: Current time (s).
            state: State estimate (NED pose, FRD body velocity, NED current).
            reference: Reference at ``t``; extrapolated over the horizon unless a
                trajectory was given.

        Returns:
            Thruster forces within their limits, shape ``(n_thrusters,)``.
        """
        st = self.status
        if not _state_finite(state):
            st.bad_states += 1
            st.bad_state = True
            logger.warning("non-finite state estimate at t=%.3f s: holding station on the last good estimate", t)
            return self._station_keeping(self._last_good_state)
        st.bad_state = False
        self._last_good_state = state
        thrust = self._solve(t, state, reference)
        if thrust is None:
            if self._plan is not None and self._plan_age < min(self.settings.max_shifted_steps, self._n - 1):
                self._plan_age += 1
                st.shifted_plan_steps += 1
                st.mode = "shifted"
                thrust = self._plan[self._plan_age]
            else:
                return self._station_keeping(state)
        else:
            self._hold_pose = None
        thrust = self._with_tilt_damping(thrust, state)
        self._last_thrust = thrust
        return thrust

    def _reference(self, t: float, state: VehicleState, reference: ReferenceSample) -> FloatArray:
        times = t + self.settings.dt * np.arange(self._n + 1, dtype=float)
        ref = (
            trajectory_reference(self.trajectory, times)
            if self.trajectory is not None
            else extrapolated_reference(reference, times)
        )
        yaw0 = float(state.eta[5])
        ref[:, 3] = yaw0 + np.unwrap(wrap_angle(ref[:, 3] - yaw0))
        # reference saturation: a far reference is pulled towards the vehicle, which keeps
        # the QP well scaled (a smooth trajectory never comes near these limits)
        lim_p, lim_yaw = self.settings.max_position_error, self.settings.max_yaw_error
        offset = ref[:, :3] - np.asarray(state.eta[:3], dtype=float)
        distance = np.linalg.norm(offset, axis=1)
        far = distance > lim_p
        if np.any(far):
            ref[far, :3] = np.asarray(state.eta[:3], dtype=float) + offset[far] * (lim_p / distance[far])[:, None]
        ref[:, 3] = yaw0 + np.clip(ref[:, 3] - yaw0, -lim_yaw, lim_yaw)
        # world-frame velocity reference -> body axes along the reference heading
        c, s = np.cos(ref[:, 3]), np.sin(ref[:, 3])
        vx, vy = ref[:, 4].copy(), ref[:, 5].copy()
        ref[:, 4] = c * vx + s * vy
        ref[:, 5] = -s * vx + c * vy
        return ref

    def _initial_guess(self, x0: FloatArray, ref: FloatArray) -> FloatArray:
        n, nu = self._n, self._nu
        nx = self._nx
        w = np.zeros(nx * (n + 1) + nu * n)
        if self._w_guess is None or self._plan_age > 0:
            for k in range(n + 1):
                w[self._x_index(k) : self._x_index(k) + N_STATES] = ref[k]
                w[self._x_index(k) + N_STATES : self._x_index(k) + nx] = self._last_thrust
            for k in range(n):
                w[self._u_index(k) : self._u_index(k) + nu] = self._last_thrust
        else:
            # shift the previous solution by one interval, repeating the last one
            old, stride = self._w_guess, nx + nu
            w[: (n - 1) * stride] = old[stride : n * stride]
            w[(n - 1) * stride : (n - 1) * stride + nx] = old[n * stride :]
            w[(n - 1) * stride + nx : n * stride] = old[(n - 1) * stride + nx : n * stride]
            w[n * stride :] = old[n * stride :]
            # the estimate's yaw is wrapped: keep the guess on the same branch as x0
            yaw_index = np.arange(n + 1) * stride + 3
            w[yaw_index] += 2.0 * np.pi * np.round((x0[3] - w[3]) / (2.0 * np.pi))
        w[:nx] = x0
        return w

    def _solve(self, t: float, state: VehicleState, reference: ReferenceSample) -> FloatArray | None:
        st = self.status
        eta, nu_b = np.asarray(state.eta, float), np.asarray(state.nu, float)
        x0 = np.concatenate([[eta[0], eta[1], eta[2], eta[5], nu_b[0], nu_b[1], nu_b[2], nu_b[5]], self._last_thrust])
        current = np.asarray(state.current_ned, float) if self.settings.compensate_current else np.zeros(3)
        ref = self._reference(t, state, reference)
        p = np.concatenate([ref.reshape(-1), current])  # column k of the CasADi reshape = ref[k]
        lbw, ubw = self._lbw.copy(), self._ubw.copy()
        lbw[: self._nx] = x0
        ubw[: self._nx] = x0
        guess = self._initial_guess(x0, ref)
        st.solves += 1
        try:
            w, ok, elapsed, message = self._solver(guess, p, lbw, ubw)
        except Exception as exc:  # a solver crash must never stop the vehicle loop
            st.failures += 1
            logger.warning("MPC solve raised at t=%.3f s: %s", t, exc)
            return None
        st.last_solve_time = elapsed
        st.solve_times.append(elapsed)
        if ok and message in _USABLE_QP_STATUS:
            st.inexact += 1
        if not ok or not np.all(np.isfinite(w)):
            st.failures += 1
            logger.warning("MPC solve failed at t=%.3f s: %s", t, message)
            return None
        if self.settings.deadline is not None and elapsed > self.settings.deadline:
            st.overruns += 1
            logger.warning("MPC solve overran its deadline at t=%.3f s: %.1f ms", t, 1e3 * elapsed)
            return None
        self._w_guess = w
        self._plan = np.array([w[self._u_index(k) : self._u_index(k) + self._nu] for k in range(self._n)])
        self._plan_age = 0
        st.mode = "mpc"
        return np.clip(self._plan[0], self.model.thrust_min, self.model.thrust_max)

    def _with_tilt_damping(self, thrust: FloatArray, state: VehicleState) -> FloatArray:
        kp, kd = self.settings.tilt_gains
        eta, nu_b = np.asarray(state.eta, float), np.asarray(state.nu, float)
        moments = np.array([-kp * eta[3] - kd * nu_b[3], -kp * eta[4] - kd * nu_b[4]])
        return np.clip(thrust + self._tilt_map @ moments, self.model.thrust_min, self.model.thrust_max)

    def _station_keeping(self, state: VehicleState | None) -> FloatArray:
        """Holds the pose where station keeping began: PD plus current feed-forward."""
        st = self.status
        st.station_keeping_steps += 1
        st.mode = "station"
        self._plan = None
        self._w_guess = None
        if state is None:
            self._last_thrust = np.zeros(self._nu)
            return self._last_thrust
        eta, nu_b = np.asarray(state.eta, float), np.asarray(state.nu, float)
        if self._hold_pose is None:
            self._hold_pose = eta.copy()
            logger.warning("MPC fallback: station keeping at %s", np.round(eta[[0, 1, 2, 5]], 2))
        kp, kd = self.settings.station_gains
        m = np.diag(self.model.mass_matrix)
        yaw = eta[5]
        c, s = np.cos(yaw), np.sin(yaw)
        err_w = self._hold_pose[:3] - eta[:3]
        err_b = np.array([c * err_w[0] + s * err_w[1], -s * err_w[0] + c * err_w[1], err_w[2]])
        current = np.asarray(state.current_ned, float) if self.settings.compensate_current else np.zeros(3)
        cur_b = self.model.current_in_body(eta, current)
        drag = self.model.linear_damping.diagonal()[:3] * (-cur_b) + self.model.quadratic_damping[:3] * np.abs(
            cur_b
        ) * (-cur_b)
        wrench = np.zeros(6)
        wrench[:3] = m[:3] * (kp * err_b - kd * nu_b[:3]) + drag  # drag of the water streaming past
        wrench[2] += self.model.buoyancy - self.model.weight  # cancel net buoyancy
        wrench[3:5] = -self.settings.tilt_gains[0] * eta[3:5] - self.settings.tilt_gains[1] * nu_b[3:5]
        wrench[5] = m[5] * (kp * float(wrap_angle(self._hold_pose[5] - yaw)) - kd * nu_b[5])
        self._last_thrust = self._allocator.allocate(wrench).thrust
        return self._last_thrust


def _state_finite(state: VehicleState) -> bool:
    return bool(
        np.all(np.isfinite(state.eta)) and np.all(np.isfinite(state.nu)) and np.all(np.isfinite(state.current_ned))
    )


class _RtiSolver:
    """One real-time iteration: linearise at the guess, solve one structured QP."""

    def __init__(self, linearisation: ca.Function, hessian: ca.DM, qp_solver: str, n: int, nx: int, nu: int) -> None:
        self._lin = linearisation
        self._h = hessian
        jac_sparsity = linearisation.sparsity_out(2)
        opts: dict[str, bool | int | str | list[int] | dict[str, int | str]] = {
            "error_on_fail": False,
            "record_time": True,
        }
        if qp_solver == "hpipm":
            opts.update(
                {
                    "N": n,
                    "nx": [nx] * (n + 1),
                    "nu": [nu] * n + [0],
                    "ng": [0] * (n + 1),
                    "hpipm": {"iter_max": 50, "mode": "speed_abs"},
                }
            )
        else:
            opts.update({"print_iter": False, "print_header": False, "print_info": False})
        self._qp = ca.conic("mpc_qp", qp_solver, {"h": hessian.sparsity(), "a": jac_sparsity}, opts)

    def __call__(
        self, guess: FloatArray, p: FloatArray, lbw: FloatArray, ubw: FloatArray
    ) -> tuple[FloatArray, bool, float, str]:
        grad, g_dm, jac = self._lin(guess, p)
        g = np.asarray(g_dm).ravel()
        sol = self._qp(h=self._h, g=grad, a=jac, lba=-g, uba=-g, lbx=lbw - guess, ubx=ubw - guess)
        lin_stats, qp_stats = self._lin.stats(), self._qp.stats()
        elapsed = float(lin_stats.get("t_wall_total", 0.0)) + float(qp_stats.get("t_wall_total", 0.0))
        step = np.asarray(sol["x"], dtype=float).ravel()
        status = str(qp_stats.get("return_status", ""))
        # an interior-point iterate at the iteration limit is still a usable RTI step
        usable = bool(qp_stats.get("success", False)) or status in _USABLE_QP_STATUS
        return guess + step, usable, elapsed, status


class _IpoptSolver:
    """The converged reference solve with IPOPT."""

    def __init__(self, nlp: dict[str, ca.SX]) -> None:
        opts: dict[str, bool | int | str] = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.max_iter": 200,
            "error_on_fail": False,
        }
        self._solver = ca.nlpsol("mpc_ipopt", "ipopt", nlp, opts)

    def __call__(
        self, guess: FloatArray, p: FloatArray, lbw: FloatArray, ubw: FloatArray
    ) -> tuple[FloatArray, bool, float, str]:
        sol = self._solver(x0=guess, p=p, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
        stats = self._solver.stats()
        elapsed = sum(float(v) for k, v in stats.items() if k.startswith("t_wall_") and isinstance(v, float))
        ok = stats.get("return_status") in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        return np.asarray(sol["x"], dtype=float).ravel(), bool(ok), elapsed, str(stats.get("return_status"))


def _compiled(function: ca.Function, cache_dir: str | None) -> ca.Function:
    """``function`` compiled once per problem (see :mod:`merrow.control.compiled`)."""
    compiled = compile_function(function, cache_dir or Path.home() / ".cache" / "merrow" / "mpc", {"record_time": True})
    if compiled is None:
        logger.warning("no C compiler found: the MPC runs without compiled code")
        return function
    return compiled
