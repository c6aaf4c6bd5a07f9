"""Simulated AHRS: roll and pitch from gravity, heading from a compass.

The reading is the true ZYX Euler attitude plus seeded white noise per sample, and a
constant heading bias drawn once (an uncompensated magnetic deviation). The reported
covariance holds the white part only; the bias std is in the config
(:attr:`merrow.sim.sensor_settings.AhrsSettings.heading_bias_deg`) for the estimator to model.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from merrow.frames import wrap_angle
from merrow.sim.sensor_settings import AhrsSettings
from merrow.types import AttitudeSample


class Ahrs:
    """A seeded AHRS model.

    Args:
        config: Rate, noise and bias figures.
        rng: Random generator (seeded by the caller) for the bias and the noise.

    Attributes:
        heading_bias: The constant heading bias of this unit (rad).
    """

    def __init__(self, config: AhrsSettings, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self.heading_bias: float = math.radians(config.heading_bias_deg) * float(rng.standard_normal())
        self._std = np.radians([config.roll_pitch_noise_deg, config.roll_pitch_noise_deg, config.heading_noise_deg])
        # a floor keeps the covariance positive definite for a noise-free config
        self._covariance = np.diag(np.maximum(self._std, 1e-6) ** 2)

    @property
    def period(self) -> float:
        """Nominal sample period (s)."""
        return 1.0 / self.config.rate

    def measure(self, t: float, eta: ArrayLike) -> AttitudeSample:
        """One reading at time ``t`` (s) for the true pose ``eta`` (NED, m and rad).

        Returns:
            ``[roll, pitch, yaw]`` (rad), each wrapped to ``[-pi, pi)``.
        """
        rpy = np.asarray(eta, dtype=float)[3:6] + self._std * self._rng.standard_normal(3)
        rpy[2] += self.heading_bias
        return AttitudeSample(t=t, rpy=wrap_angle(rpy), covariance=self._covariance.copy())
