"""Where a camera on a tilt servo looks: where the vehicle goes, vertically too.

The forward camera is pitched down to see the structure below it, so on its own it
never sees the water above the vehicle; with unknown water an obstacle, a vehicle
whose camera cannot look up can never climb. Heading turns the camera towards the
horizontal direction of travel (:mod:`merrow.planner.lookahead`); the tilt servo does
the same in the vertical:

* while a trajectory is flown, the camera aims at the reference ``look_ahead`` seconds
  ahead;
* once it has ended at a stepping stone, at the viewpoint the stone leads to (the
  camera then clears the water on the way there);
* otherwise it rests at its mount's pitch, the pitch the viewpoints were scored with.

The camera turns no further than needed to bring the aim ``view_margin`` inside its
vertical field of view, within the servo's limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from merrow import checks
from merrow.frames import FloatArray

__all__ = ["CameraAim", "CameraAimSettings"]


@dataclass(frozen=True)
class CameraAimSettings:
    """How the autonomy points a camera on a tilt servo.

    Attributes:
        enabled: Tilt the camera (False keeps it at its mount's pitch).
        look_ahead: How far ahead along the trajectory (s) the camera aims while flying.
        min_distance: Least distance (m) from the vehicle to the aim for the camera to
            follow it (closer aims leave it at rest).
        view_margin: Angle (rad) by which the aim is brought inside the camera's
            vertical field of view.
    """

    enabled: bool = True
    look_ahead: float = 3.0
    min_distance: float = 0.5
    view_margin: float = 0.35

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.non_negative(self, "look_ahead", "min_distance", "view_margin")


@dataclass(frozen=True)
class CameraAim:
    """The camera pitch that brings an aim into view.

    Attributes:
        settings: The aiming rules.
        rest_pitch: The mount's pitch in the body frame (rad, positive looks up).
        half_fov: Half the camera's vertical field of view (rad).
        limits: Lowest and highest pitch the servo reaches (rad).
    """

    settings: CameraAimSettings
    rest_pitch: float
    half_fov: float
    limits: tuple[float, float]

    @property
    def fixed(self) -> bool:
        """True when the camera cannot tilt (or aiming is off)."""
        return not self.settings.enabled or self.limits[1] - self.limits[0] < 1e-9

    def pitch_towards(self, offset: FloatArray | None) -> float:
        """Camera pitch (rad) that sees along ``offset`` (NED, m, from the vehicle), or rest without one."""
        if offset is None or self.fixed or float(np.linalg.norm(offset)) < self.settings.min_distance:
            return self.rest_pitch
        elevation = math.atan2(-float(offset[2]), math.hypot(float(offset[0]), float(offset[1])))
        reach = max(0.0, self.half_fov - self.settings.view_margin)
        pitch = self.rest_pitch
        if elevation > self.rest_pitch + reach:
            pitch = elevation - reach
        elif elevation < self.rest_pitch - reach:
            pitch = elevation + reach
        low, high = self.limits
        return min(max(pitch, low), high)
