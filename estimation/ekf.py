"""Navigation EKF: IMU-driven prediction, stereo-VO / depth / AHRS / DVL / fix updates, water current.

State (see :data:`merrow.estimation.state.STATE_LAYOUT`, 31 values): NED position,
ZYX Euler attitude, FRD body velocity, gyro and accelerometer biases, the NED water
current, a stochastic clone of the pose at the last visual-odometry keyframe, the
constant heading bias of the AHRS compass, and two errors of the vehicle model that are
considered, never estimated (damping scale, a constant force).

* Prediction: every IMU sample propagates the state with the strapdown equations (a
  CasADi function giving the next state and its Jacobian); filterpy's prediction is
  linear, so the covariance is propagated here as ``F P F^T + Q``.
* Visual odometry reports the motion between two keyframes. It is fused as a
  relative measurement between the cloned keyframe pose and the pose now (stochastic
  cloning), never as an absolute pose; after every VO message the clone is reset to
  the pose at that keyframe.
* The AHRS (roll and pitch from gravity, heading from a compass) is fused as a direct
  measurement of the Euler angles, the heading through the heading-bias state: the
  compass's constant deviation is not white, and fusing it as white noise at 10 Hz
  would make the filter believe its heading far better than the compass is. It bounds
  roll and pitch when nothing else observes them (VO dropouts).
* The current is observable through the shared vehicle model: with the commanded
  wrench (:meth:`NavigationEkf.control_input`) the model predicts the accelerometer
  reading, which depends on the velocity relative to the water. This model-aided
  pseudo-measurement (noise ``model_accel_std``) is fused at every IMU sample. It
  reuses the accelerometer reading of the prediction, so its noise must include
  the model's own error, not only the sensor's. The wrench it uses is the command
  passed through the thrusters' first-order lag (``model_thrust_lag``): with the
  command itself, every step of the controller's output is an acceleration error of
  the model, which the current state would take up. The vehicle file's damping and
  buoyancy are never exact either: their errors (``model_damping_uncertainty``,
  ``model_force_uncertainty``) are Schmidt consider states, so the current the model
  update infers carries their uncertainty in its covariance (on a vehicle 30 % off its
  file the current's error is several times what the model noise alone would allow).
  While VO is fused it only corrects
  the current; after ``vo_timeout`` without a fused VO update it also corrects the
  body velocity (dead reckoning on the model): without any velocity aiding, an
  accelerometer bias of 0.02 m/s^2 alone makes the position error grow with t^2.
* Every update goes through the same path: a :class:`Measurement` is gated with the
  Mahalanobis distance against the chi-square quantile ``gate_probability`` and then
  fused (:func:`merrow.estimation.update.gated_update`: filterpy's update, or a Schmidt
  update in Joseph form that leaves the considered states alone).
  Sensor updates beyond the gate are rejected (``status.gated``); the model update is
  fused with its noise inflated onto the gate instead (``status.inflated``).
* Messages older than the filter's time but within ``history_length`` are fused at
  their own time: the filter rewinds to the snapshot before that time and replays the
  later messages.
* Bad input (non-finite values, negative time steps, IMU gaps longer than
  ``max_imu_gap``, non-positive-definite covariances) is rejected and counted in
  :attr:`NavigationEkf.status`; the state stays finite.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Union

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import ArrayLike
from scipy.stats import chi2

from merrow.control.vehicle_model import VehicleModel
from merrow.estimation.history import Entry, Snapshot, insertion_index, trim
from merrow.estimation.sensors import (
    DvlSample,
    Measurement,
    PackedFunction,
    PositionFixSample,
    ahrs_measurement,
    dvl_measurement,
    inertial_prediction,
    model_acceleration_model,
    position_fix_measurement,
    pressure_measurement,
    relative_pose_model,
    visual_odometry_measurement,
)
from merrow.estimation.settings import EkfSettings, SensorSettings
from merrow.estimation.state import (
    ACCEL_BIAS,
    ATTITUDE,
    CLONE,
    CLONE_ATTITUDE,
    CONSIDERED,
    CURRENT,
    DAMPING_SCALE,
    FORCE_BIAS,
    GYRO_BIAS,
    HEADING_BIAS,
    N_CORE,
    N_STATE,
    POSE,
    POSITION,
    VELOCITY,
    state_mask,
)
from merrow.estimation.update import gated_update
from merrow.frames import FloatArray, Pose, wrap_angle
from merrow.types import AttitudeSample, DepthFrame, ImuSample, PressureDepthSample, VehicleState, VisualOdometrySample

logger = logging.getLogger(__name__)

EkfMessage = Union[
    ImuSample, VisualOdometrySample, PressureDepthSample, AttitudeSample, DvlSample, PositionFixSample, DepthFrame
]
"""Everything :meth:`NavigationEkf.process` accepts (depth frames are ignored)."""

_ANGLES = np.zeros(N_STATE, dtype=bool)
_ANGLES[ATTITUDE] = True
_ANGLES[CLONE_ATTITUDE] = True
_ESTIMATED = ~state_mask(CONSIDERED)
_ITERATE_ABOVE = float(chi2.ppf(0.99, 3))  # squared Mahalanobis distance that triggers re-linearisation
# What an IMU gap may hide, per axis (one sigma): a BlueROV2-class speed and turn rate.
_GAP_SPEED = 0.5  # m/s
_GAP_TURN_RATE = 0.3  # rad/s


@dataclass
class EkfStatus:
    """Counters of a running :class:`NavigationEkf`.

    Attributes:
        imu_samples: IMU samples integrated.
        rejected: Messages rejected as bad input, by reason.
        accepted: Updates fused, by sensor.
        gated: Updates rejected by the Mahalanobis gate, by sensor.
        inflated: Updates beyond the gate fused with their noise scaled up to the gate
            instead (the model pseudo-measurement, never rejected), by name.
        vo_invalid: VO samples flagged invalid by the tracker.
        vo_unmatched: VO samples whose previous keyframe was not the clone.
        late_fused: Late messages fused at their own time (with a replay).
        too_late: Messages older than the history, dropped.
        ignored: Messages of a kind the filter does not use (depth frames) or whose
            sensor is disabled.
    """

    imu_samples: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    accepted: dict[str, int] = field(default_factory=dict)
    gated: dict[str, int] = field(default_factory=dict)
    inflated: dict[str, int] = field(default_factory=dict)
    vo_invalid: int = 0
    vo_unmatched: int = 0
    late_fused: int = 0
    too_late: int = 0
    ignored: int = 0


def _bump(counter: dict[str, int], key: str) -> None:
    counter[key] = counter.get(key, 0) + 1


class NavigationEkf:
    """The EKF; implements the :class:`merrow.types.Estimator` protocol.

    Args:
        model: Shared vehicle model (for the model-aided current estimate).
        settings: Noise, sensor use, gating and history settings.
        initial_eta: Initial pose ``[x, y, z, roll, pitch, yaw]`` (m, rad), NED.
        t0: Time of the initial state (s).
        initial_current: Initial current guess (m/s), NED.
    """

    def __init__(
        self,
        model: VehicleModel,
        settings: EkfSettings | None = None,
        initial_eta: ArrayLike = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        t0: float = 0.0,
        initial_current: ArrayLike = (0.0, 0.0, 0.0),
    ) -> None:
        self.model = model
        self.settings = settings or EkfSettings()
        self.status = EkfStatus()
        s = self.settings
        eta = np.asarray(initial_eta, dtype=float)
        current = np.asarray(initial_current, dtype=float)
        if eta.shape != (6,) or not np.all(np.isfinite(eta)) or current.shape != (3,):
            raise ValueError(f"expected a finite initial pose of 6 values and a current of 3, got {eta}, {current}")
        self._kf = ExtendedKalmanFilter(dim_x=N_STATE, dim_z=1)
        x = np.zeros(N_STATE)
        x[POSE] = eta
        x[CURRENT] = current
        x[CLONE] = eta
        self._kf.x = x
        i = s.initial
        std = np.zeros(N_CORE)
        std[POSITION] = i.position
        std[ATTITUDE] = i.attitude
        std[VELOCITY] = i.velocity
        std[GYRO_BIAS] = i.gyro_bias
        std[ACCEL_BIAS] = i.accel_bias
        std[CURRENT] = i.current
        p = np.pad(np.diag(np.square(std)), (0, N_STATE - N_CORE))
        p[HEADING_BIAS, HEADING_BIAS] = i.heading_bias**2
        p[DAMPING_SCALE, DAMPING_SCALE] = np.eye(3) * s.model_damping_uncertainty**2
        p[FORCE_BIAS, FORCE_BIAS] = np.eye(3) * (s.model_force_uncertainty * model.weight) ** 2
        self._thrust_lag = model.config.thruster_lag if s.model_thrust_lag is None else s.model_thrust_lag
        self._considers = s.use_model and (s.model_damping_uncertainty > 0.0 or s.model_force_uncertainty > 0.0)
        self._kf.P = self._with_clone(p)
        q = np.zeros(N_CORE)
        q[POSITION] = 1e-8
        q[ATTITUDE] = s.gyro_noise_density**2
        q[VELOCITY] = s.accel_noise_density**2 + s.velocity_noise_density**2
        q[GYRO_BIAS] = s.gyro_bias_random_walk**2
        q[ACCEL_BIAS] = s.accel_bias_random_walk**2
        q[CURRENT] = s.current_random_walk**2
        self._q_rate = q
        self._predict_fn = PackedFunction(inertial_prediction())
        self._vo_fn = PackedFunction(relative_pose_model())
        self._model_fn = PackedFunction(model_acceleration_model(model))
        self._t = float(t0)
        self._t_imu: float | None = None
        self._t_model = -math.inf
        self._model_corrects = state_mask(s.model_corrects)
        self._model_corrects_without_vo = state_mask(s.model_corrects_without_vo)
        # the start counts as a VO fix: the initial pose and velocity are known
        self._t_vo = float(t0)
        self._gyro = np.zeros(3)
        self._accel = np.zeros(3)
        self._tau: FloatArray | None = None
        self._tau_lagged: FloatArray | None = None
        self._clone_t: float | None = None
        self._log: list[Entry] = []
        self._order = 0
        self._gates: dict[int, float] = {}

    # ---- public face ----------------------------------------------------------
    @property
    def t(self) -> float:
        """Time (s) of the latest message taken into account."""
        return self._t

    @property
    def x(self) -> FloatArray:
        """A copy of the state vector (31 values, layout ``STATE_LAYOUT``)."""
        return self._kf.x.copy()

    @property
    def P(self) -> FloatArray:  # noqa: N802 - the usual name of the covariance
        """A copy of the state covariance (31 x 31)."""
        return self._kf.P.copy()

    def estimate(self, t: float) -> VehicleState:
        """The latest estimate, stamped ``t`` (s).

        Pose, body velocity with the bias-corrected gyro rates, the NED current and the
        position covariance.
        """
        x = self._kf.x
        nu = np.concatenate([x[VELOCITY], self._gyro - x[GYRO_BIAS]])
        return VehicleState(
            t=float(t),
            eta=x[POSE].copy(),
            nu=nu,
            current_ned=x[CURRENT].copy(),
            position_covariance=self._kf.P[POSITION, POSITION].copy(),
        )

    def control_input(self, t: float, wrench: FloatArray) -> None:
        """The body wrench ``[X, Y, Z, K, M, N]`` (N, N m) commanded from ``t`` (s) on."""
        tau = np.asarray(wrench, dtype=float)
        if tau.shape != (6,) or not np.all(np.isfinite(tau)):
            _bump(self.status.rejected, "control_input")
            logger.warning("EKF: rejected a control input at t=%.3f s that is not 6 finite values: %s", t, tau)
            return
        self._record(float(t), ("tau", float(t), tau.copy()))

    def process(self, message: EkfMessage) -> None:
        """Take one sensor message into account at its own time ``message.t`` (s)."""
        if isinstance(message, DepthFrame):
            self.status.ignored += 1
            return
        if not isinstance(
            message,
            (ImuSample, VisualOdometrySample, PressureDepthSample, AttitudeSample, DvlSample, PositionFixSample),
        ):
            raise TypeError(f"EKF.process: expected a sensor message, got {type(message).__name__}")
        t = float(message.t)
        if not math.isfinite(t):
            _bump(self.status.rejected, "non_finite_time")
            return
        self._record(t, message)

    # ---- history and replay ---------------------------------------------------
    def _snapshot(self) -> Snapshot:
        return Snapshot(
            self._kf.x.copy(),
            self._kf.P.copy(),
            self._t,
            self._t_imu,
            self._gyro.copy(),
            self._accel.copy(),
            None if self._tau is None else self._tau.copy(),
            None if self._tau_lagged is None else self._tau_lagged.copy(),
            self._clone_t,
            self._t_model,
            self._t_vo,
        )

    def _restore(self, snap: Snapshot) -> None:
        self._kf.x = snap.x.copy()
        self._kf.P = snap.P.copy()
        self._accel = snap.accel.copy()
        self._t, self._t_imu, self._gyro, self._tau, self._clone_t, self._t_model, self._t_vo = (
            snap.t,
            snap.t_imu,
            snap.gyro.copy(),
            snap.tau,
            snap.clone_t,
            snap.t_model,
            snap.t_vo,
        )
        self._tau_lagged = None if snap.tau_lagged is None else snap.tau_lagged.copy()

    def _record(self, t: float, message: object) -> None:
        late = t < self._t - 1e-9
        if late and isinstance(message, ImuSample):
            _bump(self.status.rejected, "imu_out_of_order")
            logger.warning("EKF: rejected an IMU sample at t=%.3f s older than the filter time %.3f s", t, self._t)
            return
        self._order += 1
        if not late:
            entry = Entry(t, self._order, message, self._snapshot())
            self._log.append(entry)
            self._apply(message, entry.before)
        else:
            i = insertion_index(self._log, t)
            if i == 0 or i >= len(self._log) or t < self._t - self.settings.history_length:
                self.status.too_late += 1
                logger.warning(
                    "EKF: dropped a message at t=%.3f s older than the history (filter at %.3f s)", t, self._t
                )
                return
            self._restore(self._log[i].before)
            entry = Entry(t, self._order, message, self._snapshot())
            later = self._log[i:]
            self._log = self._log[:i] + [entry]
            self._apply(message, entry.before)
            for old in later:
                old.before = self._snapshot()
                self._log.append(old)
                self._apply(old.message, old.before)
            self.status.late_fused += 1
        trim(self._log, self._t - self.settings.history_length)

    def _apply(self, message: object, before: Snapshot) -> None:
        t: float | None = getattr(message, "t", None)
        if isinstance(message, tuple):
            t, self._tau = message[1], message[2]
        elif isinstance(message, ImuSample):
            self._apply_imu(message)
        elif isinstance(message, VisualOdometrySample):
            self._apply_vo(message)
        elif isinstance(message, PressureDepthSample):
            self._apply_sensor(self.settings.pressure, pressure_measurement, message)
        elif isinstance(message, AttitudeSample):
            self._apply_sensor(self.settings.ahrs, ahrs_measurement, message)
        elif isinstance(message, DvlSample):
            self._apply_sensor(self.settings.dvl, dvl_measurement, message)
        elif isinstance(message, PositionFixSample):
            self._apply_sensor(self.settings.position_fix, position_fix_measurement, message)
        if t is not None:
            self._t = max(self._t, float(t))
        if not (_finite(self._kf.x) and _finite(self._kf.P)):
            # never keep a non-finite state: undo the step
            self._kf.x, self._kf.P = before.x.copy(), before.P.copy()
            _bump(self.status.rejected, "non_finite_result")
            logger.warning("EKF: a %s made the state non-finite; undone", type(message).__name__)

    # ---- prediction -----------------------------------------------------------
    def _apply_imu(self, sample: ImuSample) -> None:
        gyro = np.asarray(sample.angular_velocity, dtype=float)
        accel = np.asarray(sample.specific_force, dtype=float)
        if gyro.shape != (3,) or accel.shape != (3,) or not (_finite(gyro) and _finite(accel)):
            _bump(self.status.rejected, "imu_non_finite")
            logger.warning("EKF: rejected a non-finite IMU sample at t=%.3f s", sample.t)
            return
        t = float(sample.t)
        if self._t_imu is None:
            self._t_imu, self._gyro, self._accel = t, gyro, accel
            return
        dt = t - self._t_imu
        if dt < 0:
            _bump(self.status.rejected, "imu_negative_dt")
            return
        if dt > self.settings.max_imu_gap:
            _bump(self.status.rejected, "imu_time_jump")
            logger.warning("EKF: IMU gap of %.3f s at t=%.3f s not integrated; covariance grown", dt, t)
            # nothing is known about the motion in the gap: the position may have moved at
            # the vehicle's speed, the velocity changed by as much and the attitude turned
            guess = np.zeros(N_CORE)
            guess[POSITION] = dt * _GAP_SPEED
            guess[VELOCITY] = _GAP_SPEED
            guess[ATTITUDE] = min(dt * _GAP_TURN_RATE, math.pi)
            self._kf.P[:N_CORE, :N_CORE] += np.diag(self._q_rate * dt) + np.diag(guess) ** 2
            self._t_imu, self._gyro, self._accel = t, gyro, accel
            self._tau_lagged = None if self._tau is None else self._tau.copy()  # settled over the gap
            return
        x = self._kf.x
        # the readings are the rates at the interval's two ends: integrate their mean
        # (trapezoid); holding one end's over the interval is half a sample out of step,
        # about 1 mrad per 0.2 s in a roll oscillation, ten times a stereo keyframe's error
        x_next, f = self._predict_fn(x[:N_CORE], 0.5 * (gyro + self._gyro), 0.5 * (accel + self._accel), dt)
        x[:N_CORE] = x_next
        x[ATTITUDE] = wrap_angle(x[ATTITUDE])
        p = self._kf.P
        p_cc = f @ p[:N_CORE, :N_CORE] @ f.T
        p_cc[np.diag_indices(N_CORE)] += self._q_rate * dt
        p_cx = f @ p[:N_CORE, N_CORE:]
        p[:N_CORE, :N_CORE] = p_cc
        p[:N_CORE, N_CORE:] = p_cx
        p[N_CORE:, :N_CORE] = p_cx.T
        self._t_imu, self._gyro, self._accel = t, gyro, accel
        self.status.imu_samples += 1
        if self._tau is None:
            return
        self._lag_thrust(dt)
        if self.settings.use_model and t - self._t_model >= 1.0 / self.settings.model_rate - 1e-9:
            self._t_model = t
            corrects = (
                self._model_corrects if t - self._t_vo <= self.settings.vo_timeout else self._model_corrects_without_vo
            )
            assert self._tau_lagged is not None
            self._fuse_model(accel, gyro, self._tau_lagged, dt, corrects)

    def _lag_thrust(self, dt: float) -> None:
        """Advance the wrench the thrusters give by ``dt`` (s) towards the command.

        One first-order lag on the wrench is the thrusters' common lag exactly: the
        allocation is linear, so it commutes with the same lag on every thruster.
        """
        assert self._tau is not None
        lag = self._thrust_lag
        if lag <= 0.0:
            self._tau_lagged = self._tau
            return
        start = np.zeros(6) if self._tau_lagged is None else self._tau_lagged  # the thrusters start at rest
        self._tau_lagged = self._tau + (start - self._tau) * math.exp(-dt / lag)

    def _fuse_model(
        self, accel: FloatArray, gyro: FloatArray, tau: FloatArray, dt: float, corrects: np.ndarray
    ) -> None:
        """The model-aided acceleration, as an iterated EKF update when far off.

        Quadratic damping makes the prediction strongly nonlinear in the relative
        velocity (flat at zero), so a measurement beyond the 99 % chi-square distance is
        re-linearised at the updated state a few times (Gauss-Newton); filterpy's
        update then applies the final step.
        """
        x0 = self._kf.x.copy()
        p = self._kf.P
        noise = np.eye(3) * (self.settings.model_accel_std**2 + self.settings.accel_noise_density**2 / dt)
        h, jac = self._model_fn(x0, gyro, tau)
        predicted = h
        for _ in range(self.settings.model_iterations - 1):
            pht = p @ jac.T
            s = jac @ pht + noise
            y = accel - predicted
            if float(y @ np.linalg.solve(s, y)) < _ITERATE_ABOVE:
                break
            xi = x0 + pht @ np.linalg.solve(s, y)
            h, jac = self._model_fn(xi, gyro, tau)
            predicted = h + jac @ (x0 - xi)
        self._fuse(
            Measurement("model", accel, predicted, jac, noise, np.zeros(3, dtype=bool)), inflate=True, corrects=corrects
        )

    # ---- updates --------------------------------------------------------------
    def _apply_sensor(
        self, cfg: SensorSettings, model: Callable[[Any, SensorSettings, FloatArray], Measurement | str], sample: object
    ) -> None:
        """Fuse ``sample`` through its sensor's measurement ``model`` (pressure, AHRS, DVL, position fix)."""
        if not cfg.enabled:
            self.status.ignored += 1
            return
        self._fuse_checked(model(sample, cfg, self._kf.x))

    def _apply_vo(self, sample: VisualOdometrySample) -> None:
        cfg = self.settings.visual_odometry
        try:
            if not cfg.enabled:
                self.status.ignored += 1
                return
            if not sample.valid:
                self.status.vo_invalid += 1
                return
            if (
                self._clone_t is None
                or abs(float(sample.t_previous) - self._clone_t) > self.settings.keyframe_tolerance
            ):
                self.status.vo_unmatched += 1
                return
            m = visual_odometry_measurement(sample, cfg, self._vo_fn, self._kf.x)
            if isinstance(m, str):
                logger.warning(
                    "EKF: rejected a VO sample at t=%.3f s with a non-positive-definite or non-finite covariance",
                    sample.t,
                )
            if self._fuse_checked(m):
                self._t_vo = max(self._t_vo, float(sample.t))
        finally:
            if cfg.enabled and math.isfinite(float(sample.t)):
                self._clone(float(sample.t))

    def _fuse_checked(self, m: Measurement | str) -> bool:
        """Fuse a measurement, or count the reason a sensor model rejected its message."""
        if isinstance(m, str):
            _bump(self.status.rejected, m)
            return False
        return self._fuse(m)

    def _clone(self, t: float) -> None:
        x, p = self._kf.x, self._kf.P
        x[CLONE] = x[POSE]
        p[CLONE, :] = p[POSE, :]
        p[:, CLONE] = p[:, POSE]
        self._clone_t = t

    @staticmethod
    def _with_clone(p: FloatArray) -> FloatArray:
        p = p.copy()
        p[CLONE, :] = p[POSE, :]
        p[:, CLONE] = p[:, POSE]
        return p

    def _gate(self, dof: int) -> float:
        if dof not in self._gates:
            self._gates[dof] = float(chi2.ppf(self.settings.gate_probability, dof))
        return self._gates[dof]

    def _fuse(self, m: Measurement, inflate: bool = False, corrects: np.ndarray | None = None) -> bool:
        """Gate and fuse ``m`` (:func:`merrow.estimation.update.gated_update`), counting what became of it.

        ``corrects`` (a mask over the state) limits the states the update may change;
        the considered model errors never change.
        """
        if self._considers:
            corrects = _ESTIMATED if corrects is None else corrects & _ESTIMATED
        outcome = gated_update(self._kf, m, self._gate(len(m.z)), inflate, corrects)
        if outcome == "singular":
            _bump(self.status.rejected, f"{m.name}_singular_innovation")
            return False
        if outcome == "gated":
            _bump(self.status.gated, m.name)
            logger.debug("EKF: %s gated out", m.name)
            return False
        if outcome == "inflated":
            _bump(self.status.inflated, m.name)
        x = self._kf.x
        x[_ANGLES] = wrap_angle(x[_ANGLES])
        _bump(self.status.accepted, m.name)
        return True


def _finite(a: FloatArray) -> bool:
    # one reduction instead of an elementwise test: a NaN or inf anywhere makes the sum so
    return math.isfinite(float(np.sum(a)))


def ekf_at_start(start: Pose, model: VehicleModel, settings: EkfSettings | None = None) -> NavigationEkf:
    """An EKF started at rest at the pose ``start`` (NED, radians), the current at zero (unknown).

    Args:
        start: The initial pose (for a launch config, its ``initial_pose.pose``).
        model: The shared vehicle model.
        settings: The filter's tuning; None uses :class:`EkfSettings` defaults.
    """
    eta = np.concatenate([np.asarray(start.position, dtype=float), np.asarray(start.rpy, dtype=float)])
    return NavigationEkf(model, settings, initial_eta=eta)
