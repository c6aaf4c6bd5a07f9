"""Simulated IMU: gyro and accelerometer with bias random walk and white noise.

The IMU sits at the body origin with its axes on the body frame (FRD). The
accelerometer measures specific force, the inertial acceleration minus gravity in
body axes: level and at rest it reads ``[0, 0, -9.81]`` plus its bias. Noise follows
the usual continuous-time model (Kalibr / Allan parameters): white noise of density
``sigma`` gives a per-sample std ``sigma * sqrt(rate)``, and the bias follows a random
walk whose increment over ``dt`` has std ``sigma_b * sqrt(dt)``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from merrow.control.vehicle_model import GRAVITY
from merrow.frames import FloatArray
from merrow.sim.sensor_settings import ImuSettings
from merrow.types import ImuSample


class Imu:
    """A seeded IMU model.

    Args:
        config: Noise parameters and rate.
        rng: Random generator (seeded by the caller) for biases and noise.

    Attributes:
        gyro_bias: Current gyro bias (rad/s), FRD.
        accel_bias: Current accelerometer bias (m/s^2), FRD.
    """

    _NOISE_BLOCK = 512

    def __init__(self, config: ImuSettings, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self.gyro_bias: FloatArray = config.gyro_bias_initial_std * rng.standard_normal(3)
        self.accel_bias: FloatArray = config.accel_bias_initial_std * rng.standard_normal(3)
        self._period = 1.0 / config.rate
        self._gyro_std = config.gyro_noise_density * math.sqrt(config.rate)
        self._accel_std = config.accel_noise_density * math.sqrt(config.rate)
        self._last_t: float | None = None
        self._noise = np.zeros((0, 12))
        self._noise_index = 0

    @property
    def period(self) -> float:
        """Nominal sample period (s)."""
        return self._period

    def measure(self, t: float, eta: ArrayLike, nu: ArrayLike, nu_dot: ArrayLike) -> ImuSample:
        """One reading at time ``t``.

        Args:
            t: Time (s); the bias walks over the time since the previous reading.
            eta: Pose ``[x, y, z, roll, pitch, yaw]`` (m, rad), NED.
            nu: Body velocity ``[u, v, w, p, q, r]`` (m/s, rad/s), FRD.
            nu_dot: Its time derivative (m/s^2, rad/s^2).

        Returns:
            The noisy sample.
        """
        pose = np.asarray(eta, dtype=float)
        roll, pitch = float(pose[3]), float(pose[4])
        u, v, w, p, q, r = np.asarray(nu, dtype=float).tolist()
        du, dv, dw = np.asarray(nu_dot, dtype=float)[0:3].tolist()
        noise = self._next_noise()
        if self._last_t is not None:
            root = math.sqrt(max(t - self._last_t, 0.0))
            self.gyro_bias = self.gyro_bias + (self.config.gyro_bias_random_walk * root) * noise[6:9]
            self.accel_bias = self.accel_bias + (self.config.accel_bias_random_walk * root) * noise[9:12]
        self._last_t = t
        sr, cr = math.sin(roll), math.cos(roll)
        sp, cp = math.sin(pitch), math.cos(pitch)
        # Inertial acceleration of the body origin in body axes, d/dt(v_b) + omega x v_b,
        # minus gravity in body axes R^T [0, 0, g] (ZYX Euler angles, written out).
        specific = np.array(
            [
                du + q * w - r * v + GRAVITY * sp,
                dv + r * u - p * w - GRAVITY * cp * sr,
                dw + p * v - q * u - GRAVITY * cp * cr,
            ]
        )
        specific += self.accel_bias + self._accel_std * noise[3:6]
        gyro = np.array([p, q, r]) + self.gyro_bias + self._gyro_std * noise[0:3]
        return ImuSample(t=t, angular_velocity=gyro, specific_force=specific)

    def _next_noise(self) -> FloatArray:
        # Standard normals drawn in fixed blocks: the same stream whatever the call pattern.
        if self._noise_index >= self._noise.shape[0]:
            self._noise = self._rng.standard_normal((self._NOISE_BLOCK, 12))
            self._noise_index = 0
        row = self._noise[self._noise_index]
        self._noise_index += 1
        return row
