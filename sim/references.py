"""Analytic references implementing :class:`merrow.types.Trajectory` (4 DOF x, y, z, yaw).

Positions are NED (m), yaw in radians (wrapped to ``[-pi, pi)``), velocities and
accelerations are world-frame time derivatives. Outside ``[start_time, start_time +
duration]`` a reference holds its first or last position with zero velocity.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from merrow.frames import FloatArray, Pose, wrap_angle
from merrow.sim.primitives import Box, Cylinder
from merrow.sim.structure_geometry import structure_extent
from merrow.sim.structures import MeshFile
from merrow.sim.world import World
from merrow.types import ReferenceSample


class HoldPose:
    """Station keeping: a constant pose.

    Args:
        pose: The pose to hold (roll and pitch are ignored).
        start_time: Start of the reference (s).
        duration: Its length (s); infinite by default.
    """

    def __init__(self, pose: Pose, start_time: float = 0.0, duration: float = math.inf) -> None:
        if duration < 0:
            raise ValueError(f"expected a duration >= 0 s, got {duration}")
        self.pose = pose
        self._start = float(start_time)
        self._duration = float(duration)
        self._position = np.array([*pose.position, float(wrap_angle(pose.yaw))])

    @property
    def start_time(self) -> float:
        """Start time (s)."""
        return self._start

    @property
    def duration(self) -> float:
        """Length (s)."""
        return self._duration

    def sample(self, t: float) -> ReferenceSample:
        """The held pose at any time ``t`` (s)."""
        return ReferenceSample(t=t, position=self._position.copy(), velocity=np.zeros(4), acceleration=np.zeros(4))


class Orbit:
    """A horizontal circle at constant depth and speed, the vehicle facing the centre.

    The angle about the centre is ``theta(t) = start_angle + s * w (t - start_time)``
    with ``w = speed / radius`` and ``s = +1`` for clockwise seen from above (north
    towards east), ``-1`` otherwise; the heading is ``theta + pi`` (looking at the
    centre), so the yaw rate is ``s * w``.

    Args:
        center: Centre ``[north, east]`` (m); a third component is ignored.
        radius: Radius (m), > 0.
        depth: Depth of the circle (m).
        speed: Speed along the circle (m/s), > 0.
        start_angle: ``theta`` at the start (rad, 0 = due north of the centre).
        start_time: Start of the reference (s).
        revolutions: Number of turns, > 0.
        clockwise: Direction seen from above.
    """

    def __init__(
        self,
        center: ArrayLike,
        radius: float,
        depth: float,
        speed: float,
        start_angle: float = 0.0,
        start_time: float = 0.0,
        revolutions: float = 1.0,
        clockwise: bool = True,
    ) -> None:
        center = np.asarray(center, dtype=float).ravel()
        if center.size < 2:
            raise ValueError(f"expected a centre [north, east], got {center.tolist()}")
        if radius <= 0 or speed <= 0 or revolutions <= 0:
            raise ValueError(f"expected radius, speed and revolutions > 0, got {radius}, {speed}, {revolutions}")
        self.center = center[:2].copy()
        self.radius = float(radius)
        self.depth = float(depth)
        self.speed = float(speed)
        self.start_angle = float(start_angle)
        self.revolutions = float(revolutions)
        self.direction = 1.0 if clockwise else -1.0
        self._start = float(start_time)
        self._rate = self.direction * self.speed / self.radius
        self._duration = self.revolutions * 2.0 * math.pi * self.radius / self.speed

    @property
    def start_time(self) -> float:
        """Start time (s)."""
        return self._start

    @property
    def duration(self) -> float:
        """Time for the requested revolutions (s)."""
        return self._duration

    @property
    def angular_rate(self) -> float:
        """``d theta / dt`` (rad/s), signed."""
        return self._rate

    def sample(self, t: float) -> ReferenceSample:
        """Reference at time ``t`` (s)."""
        tau = min(max(t - self._start, 0.0), self._duration)
        moving = self._start <= t <= self._start + self._duration
        theta = self.start_angle + self._rate * tau
        c, s = math.cos(theta), math.sin(theta)
        r = self.radius
        position = np.array(
            [self.center[0] + r * c, self.center[1] + r * s, self.depth, float(wrap_angle(theta + math.pi))]
        )
        if not moving:
            return ReferenceSample(t=t, position=position, velocity=np.zeros(4), acceleration=np.zeros(4))
        w = self._rate
        velocity = np.array([-r * w * s, r * w * c, 0.0, w])
        acceleration = np.array([-r * w * w * c, -r * w * w * s, 0.0, 0.0])
        return ReferenceSample(t=t, position=position, velocity=velocity, acceleration=acceleration)


def structures_centroid(scenario: World) -> FloatArray:
    """Mean of the structures' placement positions ``[x, y, z]`` (NED, m); a cylinder's or box's is its centre."""
    positions = []
    for s in scenario.structures:
        if isinstance(s, MeshFile):
            positions.append(np.asarray(s.pose.position, dtype=float))
        elif isinstance(s, (Cylinder, Box)):
            low, high = structure_extent(s)
            positions.append(0.5 * (low + high))
        else:
            positions.append(np.asarray(s.position, dtype=float))
    return np.mean(positions, axis=0)


def default_orbit(scenario: World, speed: float = 0.3, revolutions: float = 1.0) -> Orbit:
    """The reference ``merrow sim`` follows when none is given.

    One revolution around the structures' centroid at the start pose's horizontal
    distance and depth (the depth clipped into the scenario bounds), starting where the
    vehicle starts, facing the centre. The speed is ``speed`` capped at 80 % of the
    vehicle's horizontal and yaw-rate limits.

    Args:
        scenario: The scenario.
        speed: Desired speed along the circle (m/s).
        revolutions: Number of turns.

    Returns:
        The orbit (start time 0).
    """
    centre = structures_centroid(scenario)
    start = np.asarray(scenario.initial_pose.position, dtype=float)
    offset = start[:2] - centre[:2]
    radius = float(np.linalg.norm(offset))
    if radius < 1.0:
        raise ValueError(
            f"default orbit: the start position {start.tolist()} is within 1 m "
            f"of the structures' centre {centre[:2].tolist()}; give a reference"
        )
    limits = scenario.vehicle.limits.velocity
    speed = min(float(speed), 0.8 * min(limits[0], limits[1]), 0.8 * limits[3] * radius)
    depth = float(np.clip(start[2], scenario.bounds.min[2], scenario.bounds.max[2]))
    return Orbit(
        centre[:2], radius, depth, speed, start_angle=math.atan2(offset[1], offset[0]), revolutions=revolutions
    )
