"""Simulated Doppler velocity log: four Janus beams, bottom lock on the flat seabed.

Each beam ``b_i`` (body frame, FRD, tilted ``beam_angle_deg`` from straight down,
at azimuths 45, 135, 225 and 315 deg) measures the velocity over ground along itself,
``b_i . v + noise``, when its slant range to the seabed lies within
``[min_range, max_range]`` (the seabed plane ``z = water.depth``; structures do not
give bottom lock). With at least ``min_beams`` beams locked the body velocity is the
least-squares solution and its variance ``diag((B^T B)^-1) sigma^2``; otherwise, and at
random with ``dropout_probability``, the ping gives nothing. The DVL sits at the body
origin (no lever arm).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from merrow.estimation.sensors import DvlSample
from merrow.frames import FloatArray, rotation_matrix
from merrow.sim.sensor_settings import DvlSettings


def beam_directions(beam_angle_deg: float) -> FloatArray:
    """The four beam unit vectors (4, 3) in the body frame (FRD), pointing down and out."""
    tilt = math.radians(beam_angle_deg)
    azimuths = np.radians([45.0, 135.0, 225.0, 315.0])
    return np.column_stack(
        [math.sin(tilt) * np.cos(azimuths), math.sin(tilt) * np.sin(azimuths), np.full(4, math.cos(tilt))]
    )


class Dvl:
    """A seeded DVL over a flat seabed.

    Args:
        config: Rate, geometry, range, noise and dropouts.
        seabed_depth: Depth of the seabed (m, NED z); None for no seabed (never locks).
        rng: Random generator (seeded by the caller).
    """

    def __init__(self, config: DvlSettings, seabed_depth: float | None, rng: np.random.Generator) -> None:
        self.config = config
        self.seabed_depth = seabed_depth
        self._rng = rng
        self.beams = beam_directions(config.beam_angle_deg)
        self.pings = 0
        self.locked = 0

    def beam_ranges(self, eta: ArrayLike) -> FloatArray:
        """Slant range (m) of each beam to the seabed from the pose ``eta``; inf when it never reaches it."""
        eta = np.asarray(eta, dtype=float)
        if self.seabed_depth is None:
            return np.full(4, math.inf)
        down = (rotation_matrix(eta[3:6]) @ self.beams.T)[2]
        height = self.seabed_depth - eta[2]
        with np.errstate(divide="ignore"):
            ranges = np.where(down > 1e-6, height / np.maximum(down, 1e-12), math.inf)
        return np.where(ranges >= 0.0, ranges, math.inf)

    def measure(self, t: float, eta: ArrayLike, nu: ArrayLike) -> DvlSample | None:
        """A ping at time ``t`` for the true pose ``eta`` (NED) and body velocity ``nu`` (FRD).

        Returns:
            The body velocity over ground, or None without bottom lock or on a dropout.
        """
        c = self.config
        # draw every random number every time so the stream does not depend on lock
        dropout = self._rng.random() < c.dropout_probability
        noise = self._rng.standard_normal(4)
        self.pings += 1
        velocity = np.asarray(nu, dtype=float)[:3]
        ranges = self.beam_ranges(eta)
        locked = (ranges >= c.min_range) & (ranges <= c.max_range)
        if dropout or int(locked.sum()) < c.min_beams:
            return None
        beams = self.beams[locked]
        sigma = c.noise_std + c.noise_fraction * float(np.linalg.norm(velocity))
        along = beams @ velocity + sigma * noise[locked]
        normal = beams.T @ beams
        solution = np.linalg.solve(normal, beams.T @ along)
        variance = np.diag(np.linalg.inv(normal)) * sigma**2
        self.locked += 1
        return DvlSample(t=t, velocity=solution, variance=variance)
