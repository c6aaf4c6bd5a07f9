"""Simulated stereo visual odometry: relative pose between keyframes.

Each keyframe reports the motion of the body since the previous keyframe, expressed
in the previous body frame, with independent errors per keyframe: per-axis
translation std ``translation_noise * distance + translation_noise_floor`` and
per-axis rotation std ``rotation_noise``. Integrated over ``N`` keyframes the errors
add as a random walk (std grows with ``sqrt(N)``), which is the drift the estimator
has to live with.

Tracking fails (``valid=False``) when the last depth frame shows too little
(valid-pixel fraction below ``min_valid_fraction``), when its median depth is below
``min_distance`` (too close to match), or at random with ``dropout_probability``.
After a failure the keyframe restarts at the failed frame: the next sample is
relative to it (its ``t_previous`` says so) and the motion across the failure is lost.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from merrow.frames import FloatArray, Pose, rotation_matrix
from merrow.sim.sensor_settings import VisualOdometrySettings
from merrow.types import DepthFrame, VisualOdometrySample


def _relative_pose(previous: FloatArray, current: FloatArray) -> Pose:
    """Pose of ``current`` (eta) expressed in the frame of ``previous`` (eta)."""
    rot_prev_t = rotation_matrix(previous[3:6]).T
    rot = rot_prev_t @ rotation_matrix(current[3:6])
    position = rot_prev_t @ (current[:3] - previous[:3])
    pitch = -math.asin(max(-1.0, min(1.0, rot[2, 0])))
    return Pose(position, np.array([math.atan2(rot[2, 1], rot[2, 2]), pitch, math.atan2(rot[1, 0], rot[0, 0])]))


class VisualOdometry:
    """A seeded visual-odometry model.

    Args:
        config: Rate, noise and failure settings.
        rng: Random generator (seeded by the caller).
    """

    def __init__(self, config: VisualOdometrySettings, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self._keyframe: FloatArray | None = None
        self._keyframe_t = 0.0
        self._stats_frame: DepthFrame | None = None
        self._stats = (0.0, math.nan)

    @property
    def period(self) -> float:
        """Nominal keyframe period (s)."""
        return 1.0 / self.config.rate

    def view_statistics(self, frame: DepthFrame) -> tuple[float, float]:
        """``(valid pixel fraction, median valid depth in m)`` of a depth frame.

        The median is ``nan`` for an empty frame. The last frame's result is kept, so
        asking again for the same frame costs nothing.
        """
        if self._stats_frame is not frame:
            depth = frame.depth
            valid = np.isfinite(depth)
            fraction = float(valid.mean()) if depth.size else 0.0
            median = float(np.median(depth[valid])) if fraction > 0 else math.nan
            self._stats_frame, self._stats = frame, (fraction, median)
        return self._stats

    def view_trackable(self, frame: DepthFrame | None) -> bool:
        """Whether a depth frame shows enough, far enough, for tracking (None: no view check)."""
        if frame is None:
            return True
        fraction, median = self.view_statistics(frame)
        return fraction >= self.config.min_valid_fraction and fraction > 0 and median >= self.config.min_distance

    def measure(self, t: float, eta: ArrayLike, depth_frame: DepthFrame | None = None) -> VisualOdometrySample | None:
        """A keyframe at time ``t`` for the true pose ``eta`` (NED).

        Args:
            t: Time (s).
            eta: True pose ``[x, y, z, roll, pitch, yaw]`` (m, rad).
            depth_frame: The last depth frame, used for the failure checks; None skips them.

        Returns:
            None for the very first keyframe (nothing to compare with), else the sample.
        """
        eta = np.asarray(eta, dtype=float).reshape(6)
        # Draw every random number every time so the stream does not depend on failures.
        dropout = self._rng.random() < self.config.dropout_probability
        noise = self._rng.standard_normal(6)
        previous, previous_t = self._keyframe, self._keyframe_t
        self._keyframe, self._keyframe_t = eta.copy(), t
        if previous is None:
            return None
        delta = _relative_pose(previous, eta)
        sigma_t = (
            self.config.translation_noise * float(np.linalg.norm(delta.position)) + self.config.translation_noise_floor
        )
        sigma_r = self.config.rotation_noise
        covariance = np.diag([sigma_t**2] * 3 + [sigma_r**2] * 3)
        valid = not dropout and self.view_trackable(depth_frame)
        measured = Pose(delta.position + sigma_t * noise[:3], delta.rpy + sigma_r * noise[3:])
        return VisualOdometrySample(t=t, t_previous=previous_t, delta=measured, covariance=covariance, valid=valid)
