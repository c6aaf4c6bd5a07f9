"""Simulated pressure depth sensor (at the body origin)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from merrow.sim.sensor_settings import PressureSettings
from merrow.types import PressureDepthSample


class PressureSensor:
    """Depth from pressure with seeded white noise.

    Args:
        config: Rate and noise std (m).
        rng: Random generator (seeded by the caller).
    """

    def __init__(self, config: PressureSettings, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self._variance = config.noise_std**2

    @property
    def period(self) -> float:
        """Nominal sample period (s)."""
        return 1.0 / self.config.rate

    def measure(self, t: float, eta: ArrayLike) -> PressureDepthSample:
        """Depth reading (m, positive down) at time ``t`` (s) for the pose ``eta`` (NED)."""
        depth = float(np.asarray(eta, dtype=float)[2]) + self.config.noise_std * float(self._rng.standard_normal())
        return PressureDepthSample(t=t, depth=depth, variance=self._variance)
