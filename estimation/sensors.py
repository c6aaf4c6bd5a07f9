"""Per-sensor measurement models of the EKF: one interface for every sensor.

Each model turns a message and the filter state into a :class:`Measurement` (the
measured value, its prediction, the Jacobian, the noise and which components are
angles), which :class:`merrow.estimation.ekf.NavigationEkf` gates and fuses the same
way for every sensor. The state layout is :data:`merrow.estimation.state.STATE_LAYOUT` (NED position, ZYX
Euler angles, FRD body velocity, IMU biases, NED water current, the pose cloned at
the last visual-odometry keyframe, then the AHRS heading bias).

Besides the simulator's messages (:mod:`merrow.types`) two optional sensors are
defined here: a Doppler velocity log (:class:`DvlSample`) and an absolute position
fix such as USBL (:class:`PositionFixSample`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from merrow.control.vehicle_model import CASADI, GRAVITY, VehicleModel
from merrow.estimation.settings import SensorSettings
from merrow.estimation.state import (
    ACCEL_BIAS,
    ATTITUDE,
    CLONE_ATTITUDE,
    CLONE_POSITION,
    CURRENT,
    DAMPING_SCALE,
    DEPTH,
    FORCE_BIAS,
    GYRO_BIAS,
    HEADING_BIAS,
    N_CORE,
    N_STATE,
    POSITION,
    VELOCITY,
    state_span,
)
from merrow.frames import FloatArray
from merrow.types import AttitudeSample, PressureDepthSample, VisualOdometrySample

_CONSTANT_IN_PREDICTION = state_span("gyro_bias", "current")
_VO_ANGLES = np.array([False, False, False, True, True, True])


@dataclass(frozen=True)
class DvlSample:
    """A Doppler velocity log reading: velocity over ground in body axes.

    Attributes:
        t: Time (s).
        velocity: ``[u, v, w]`` (m/s), FRD.
        variance: Per-axis variance (m^2/s^2), shape (3,).
    """

    t: float
    velocity: FloatArray
    variance: FloatArray


@dataclass(frozen=True)
class PositionFixSample:
    """An absolute position fix (USBL, GNSS at the surface).

    Attributes:
        t: Time (s).
        position: ``[x, y, z]`` (m), NED.
        covariance: 3x3 covariance (m^2).
    """

    t: float
    position: FloatArray
    covariance: FloatArray


@dataclass(frozen=True)
class Measurement:
    """One linearised measurement, ready for gating and the update.

    Attributes:
        name: Sensor name (for counters and logs).
        z: Measured values, shape (m,).
        predicted: ``h(x)`` at the current state, shape (m,).
        jacobian: ``dh/dx``, shape (m, N_STATE).
        noise: Measurement covariance, shape (m, m).
        angles: Mask of the components that are angles (their residual is wrapped).
    """

    name: str
    z: FloatArray
    predicted: FloatArray
    jacobian: FloatArray
    noise: FloatArray
    angles: np.ndarray


def _rotation(rpy: ca.SX) -> ca.SX:
    """Body-to-NED rotation for ZYX Euler angles as a CasADi matrix."""
    cr, sr = ca.cos(rpy[0]), ca.sin(rpy[0])
    cp, sp = ca.cos(rpy[1]), ca.sin(rpy[1])
    cy, sy = ca.cos(rpy[2]), ca.sin(rpy[2])
    rz = ca.vertcat(ca.horzcat(cy, -sy, 0), ca.horzcat(sy, cy, 0), ca.horzcat(0, 0, 1))
    ry = ca.vertcat(ca.horzcat(cp, 0, sp), ca.horzcat(0, 1, 0), ca.horzcat(-sp, 0, cp))
    rx = ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, cr, -sr), ca.horzcat(0, sr, cr))
    return ca.mtimes([rz, ry, rx])


def _rpy(m: ca.SX) -> ca.SX:
    return ca.vertcat(
        ca.atan2(m[2, 1], m[2, 2]), ca.atan2(-m[2, 0], ca.sqrt(m[0, 0] ** 2 + m[1, 0] ** 2)), ca.atan2(m[1, 0], m[0, 0])
    )


def inertial_prediction() -> ca.Function:
    """``f(x[18], gyro[3], specific_force[3], dt) -> (x_next[18], F[18x18])``.

    Strapdown propagation over ``dt`` (s) with the IMU reading held: position by the
    rotated body velocity, Euler angles by the bias-corrected rates, body velocity by
    specific force plus gravity minus ``omega x v``; biases and current constant.
    """
    x = ca.SX.sym("x", N_CORE)
    gyro = ca.SX.sym("gyro", 3)
    accel = ca.SX.sym("specific_force", 3)
    dt = ca.SX.sym("dt")
    rpy, v = x[ATTITUDE], x[VELOCITY]
    rot = _rotation(rpy)
    omega = gyro - x[GYRO_BIAS]
    sr, cr = ca.sin(rpy[0]), ca.cos(rpy[0])
    cp, tp = ca.cos(rpy[1]), ca.tan(rpy[1])
    euler_rates = ca.vertcat(
        omega[0] + sr * tp * omega[1] + cr * tp * omega[2],
        cr * omega[1] - sr * omega[2],
        sr / cp * omega[1] + cr / cp * omega[2],
    )
    gravity_body = ca.mtimes(rot.T, ca.vertcat(0, 0, GRAVITY))
    v_dot = accel - x[ACCEL_BIAS] + gravity_body - ca.cross(omega, v)
    # position with the mid-interval velocity: second order in dt at no extra cost
    x_next = ca.vertcat(
        x[POSITION] + dt * ca.mtimes(rot, v + 0.5 * dt * v_dot),
        rpy + dt * euler_rates,
        v + dt * v_dot,
        x[_CONSTANT_IN_PREDICTION],
    )
    return ca.Function("ekf_predict", [x, gyro, accel, dt], [x_next, ca.jacobian(x_next, x)])


def relative_pose_model() -> ca.Function:
    """``h(x[N_STATE]) -> (delta[6], H[6xN_STATE])``: the pose now in the frame of the cloned keyframe pose."""
    x = ca.SX.sym("x", N_STATE)
    rot = _rotation(x[ATTITUDE])
    rot_c = _rotation(x[CLONE_ATTITUDE])
    delta = ca.vertcat(ca.mtimes(rot_c.T, x[POSITION] - x[CLONE_POSITION]), _rpy(ca.mtimes(rot_c.T, rot)))
    return ca.Function("ekf_relative_pose", [x], [delta, ca.jacobian(delta, x)])


def model_acceleration_model(model: VehicleModel) -> ca.Function:
    """``h(x[N_STATE], gyro[3], tau[6]) -> (specific_force[3], H[3xN_STATE])``.

    The accelerometer reading that the shared vehicle model predicts for the commanded
    wrench ``tau`` (N, N m): ``nu_dot + omega x v - R^T g + b_a`` with the water current
    of the state in the hydrodynamics. This makes the current observable. The model's
    own errors enter as two more forces: the surge, sway and heave damping scaled by
    ``damping_scale`` and the NED ``force_bias``.
    """
    x = ca.SX.sym("x", N_STATE)
    gyro = ca.SX.sym("gyro", 3)
    tau = ca.SX.sym("tau", 6)
    omega = gyro - x[GYRO_BIAS]
    eta = ca.vertcat(x[POSITION], x[ATTITUDE])
    nu = ca.vertcat(x[VELOCITY], omega)
    nu_dot = model.acceleration(eta, nu, tau, x[CURRENT], CASADI)
    rot = _rotation(x[ATTITUDE])
    relative = x[VELOCITY] - ca.mtimes(rot.T, x[CURRENT])
    linear, quadratic = np.diag(model.linear_damping)[:3], model.quadratic_damping[:3]
    damping = linear * relative + quadratic * ca.fabs(relative) * relative
    error_force = ca.vertcat(-x[DAMPING_SCALE] * damping + ca.mtimes(rot.T, x[FORCE_BIAS]), 0, 0, 0)
    nu_dot += ca.mtimes(model.mass_matrix_inv, error_force)
    h = nu_dot[0:3] + ca.cross(omega, x[VELOCITY]) - ca.mtimes(rot.T, ca.vertcat(0, 0, GRAVITY)) + x[ACCEL_BIAS]
    return ca.Function("ekf_model_acceleration", [x, gyro, tau], [h, ca.jacobian(h, x)])


def _selector(rows: slice, size: int = N_STATE) -> FloatArray:
    h = np.zeros((rows.stop - rows.start, size))
    h[:, rows] = np.eye(rows.stop - rows.start)
    return h


PRESSURE_JACOBIAN: FloatArray = _selector(DEPTH)
"""Jacobian of the pressure depth (the NED z of the body origin)."""

DVL_JACOBIAN: FloatArray = _selector(VELOCITY)
"""Jacobian of a DVL reading (body velocity)."""

POSITION_JACOBIAN: FloatArray = _selector(POSITION)
"""Jacobian of an absolute position fix."""

ATTITUDE_JACOBIAN: FloatArray = _selector(ATTITUDE)
ATTITUDE_JACOBIAN[2, HEADING_BIAS] = 1.0
ATTITUDE_JACOBIAN.setflags(write=False)
"""Jacobian of an AHRS reading ``[roll, pitch, yaw + heading_bias]``."""


def pressure_measurement(sample: PressureDepthSample, cfg: SensorSettings, x: FloatArray) -> Measurement | str:
    """The pressure depth as a measurement of the NED z at the state ``x``, or why it is rejected."""
    var = (cfg.noise_std[0] ** 2) if cfg.noise_std else float(sample.variance) * cfg.noise_scale**2
    if not (math.isfinite(sample.depth) and math.isfinite(var) and var > 0):
        return "pressure_bad"
    return Measurement(
        "pressure",
        np.array([sample.depth]),
        x[DEPTH].copy(),
        PRESSURE_JACOBIAN,
        np.array([[var]]),
        np.zeros(1, dtype=bool),
    )


def ahrs_measurement(sample: AttitudeSample, cfg: SensorSettings, x: FloatArray) -> Measurement | str:
    """The AHRS angles (yaw through the heading bias) at the state ``x``, or why they are rejected."""
    predicted = ATTITUDE_JACOBIAN @ x
    return absolute_measurement(
        "ahrs", cfg, sample.rpy, sample.covariance, predicted, ATTITUDE_JACOBIAN, np.ones(3, dtype=bool)
    )


def position_fix_measurement(sample: PositionFixSample, cfg: SensorSettings, x: FloatArray) -> Measurement | str:
    """An absolute position fix at the state ``x``, or why it is rejected."""
    return absolute_measurement(
        "position_fix",
        cfg,
        sample.position,
        sample.covariance,
        x[POSITION].copy(),
        POSITION_JACOBIAN,
        np.zeros(3, dtype=bool),
    )


def dvl_measurement(sample: DvlSample, cfg: SensorSettings, x: FloatArray) -> Measurement | str:
    """A DVL body velocity (its configured components) at the state ``x``, or why it is rejected."""
    z = np.asarray(sample.velocity, dtype=float)
    var = np.square(cfg.noise_std) if cfg.noise_std else np.asarray(sample.variance, dtype=float) * cfg.noise_scale**2
    if z.shape != (3,) or not np.all(np.isfinite(z)) or not np.all(np.asarray(var) > 0):
        return "dvl_bad"
    mask = np.ones(3, dtype=bool) if cfg.components is None else np.asarray(cfg.components, dtype=bool)
    return Measurement(
        "dvl",
        z[mask],
        x[VELOCITY][mask],
        DVL_JACOBIAN[mask],
        np.diag(np.broadcast_to(var, (3,))[mask]),
        np.zeros(int(mask.sum()), dtype=bool),
    )


def visual_odometry_measurement(
    sample: VisualOdometrySample, cfg: SensorSettings, relative_pose: PackedFunction, x: FloatArray
) -> Measurement | str:
    """The keyframe-to-now motion of a VO sample (its configured components), or why it is rejected.

    Args:
        sample: A valid VO sample whose previous keyframe is the filter's clone.
        cfg: Use and noise of the visual odometry.
        relative_pose: :func:`relative_pose_model` packed.
        x: The filter state.
    """
    cov = np.asarray(sample.covariance, dtype=float)
    z = np.concatenate([sample.delta.position, sample.delta.rpy])
    if cfg.noise_std is not None:
        cov = np.diag(np.square(np.asarray(cfg.noise_std, dtype=float)))
    else:
        cov = cov * cfg.noise_scale**2
    if cov.shape != (6, 6) or not positive_definite(cov) or not np.all(np.isfinite(z)):
        return "vo_bad_covariance"
    h, jac = relative_pose(x)
    if cfg.components is None:
        return Measurement("visual_odometry", z, h, jac, cov, _VO_ANGLES)
    mask = np.asarray(cfg.components, dtype=bool)
    return Measurement("visual_odometry", z[mask], h[mask], jac[mask], cov[np.ix_(mask, mask)], _VO_ANGLES[mask])


def absolute_measurement(
    name: str,
    cfg: SensorSettings,
    measured: ArrayLike,
    covariance: ArrayLike,
    predicted: FloatArray,
    jacobian: FloatArray,
    angles: NDArray[np.bool_],
) -> Measurement | str:
    """A checked 3-component absolute measurement with its configured components, or why it is rejected."""
    z = np.asarray(measured, dtype=float)
    cov = (
        np.diag(np.square(cfg.noise_std)) if cfg.noise_std else np.asarray(covariance, dtype=float) * cfg.noise_scale**2
    )
    if z.shape != (3,) or not np.all(np.isfinite(z)) or cov.shape != (3, 3) or not positive_definite(cov):
        return f"{name}_bad"
    mask = np.ones(3, dtype=bool) if cfg.components is None else np.asarray(cfg.components, dtype=bool)
    return Measurement(name, z[mask], predicted[mask], jacobian[mask], cov[np.ix_(mask, mask)], angles[mask])


def positive_definite(matrix: FloatArray) -> bool:
    """Whether ``matrix`` is finite, symmetric and positive definite (a usable covariance)."""
    if not np.all(np.isfinite(matrix)) or np.abs(matrix - matrix.T).max() > 1e-9 * max(1.0, np.abs(matrix).max()):
        return False
    try:
        chol = np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError:
        return False
    return bool(np.min(np.diag(chol)) > 1e-12)


class PackedFunction:
    """A CasADi function called through numpy buffers, without per-call conversions.

    The function's inputs are packed into one vector and its outputs (densified,
    matrices column-major) into another; calling it costs a few microseconds instead
    of tens for CasADi's generic Python call path.

    Args:
        function: The CasADi function (SX or MX), any number of inputs and outputs.
    """

    def __init__(self, function: ca.Function) -> None:
        ins = [ca.SX.sym(function.name_in(i), function.sparsity_in(i)) for i in range(function.n_in())]
        called = function(*ins)
        outs = called if isinstance(called, (list, tuple)) else [called]
        self.shapes_in = [function.size_in(i) for i in range(function.n_in())]
        self.shapes_out = [function.size_out(i) for i in range(function.n_out())]
        packed = ca.Function(
            function.name() + "_packed",
            [ca.vertcat(*[ca.vec(a) for a in ins])],
            [ca.densify(ca.vertcat(*[ca.vec(o) for o in outs]))],
        )
        self._input = np.zeros(packed.size1_in(0))
        self._output = np.zeros(packed.size1_out(0))
        self._buffer, self._evaluate = packed.buffer()
        # casadi's stubs want a size and a Buffer; at run time any numpy buffer does
        self._buffer.set_arg(0, memoryview(self._input))  # type: ignore[call-arg, arg-type]
        self._buffer.set_res(0, memoryview(self._output))  # type: ignore[call-arg, arg-type]
        self._function = packed
        offsets = np.cumsum([0] + [r * c for r, c in self.shapes_out])
        self._slices = [slice(int(a), int(b)) for a, b in zip(offsets[:-1], offsets[1:], strict=True)]

    def __call__(self, *args: FloatArray | float) -> list[FloatArray]:
        """Evaluates with numpy inputs; returns copies of the outputs (vectors as 1-D arrays)."""
        i = 0
        for a, (r, c) in zip(args, self.shapes_in, strict=True):
            n = r * c
            self._input[i : i + n] = a if c == 1 else np.asarray(a, dtype=float).reshape(-1, order="F")
            i += n
        self._evaluate()
        result = []
        for sl, (r, c) in zip(self._slices, self.shapes_out, strict=True):
            block = self._output[sl]
            result.append(block.copy() if c == 1 else block.reshape((r, c), order="F").copy())
        return result
