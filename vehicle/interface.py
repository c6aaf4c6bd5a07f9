"""What merrow needs of a vehicle, and what it sends it.

:class:`VehicleInterface` is the one seam between the stack and a vehicle. The
simulator implements it (software in the loop) and so does the ArduSub adapter
(MAVLink to a real or SITL autopilot), so the vehicle runtime runs unchanged on either.

Messages in are the sensor dataclasses of :mod:`merrow.types` (each with the time of
the vehicle's clock at which it was measured, converted to the runtime's monotonic
clock by the interface), commands out are :class:`WrenchCommand` (the MPC's body
wrench) or :class:`SetpointCommand` (a reference for the autopilot's own position
controller). Frames and units follow :mod:`merrow.frames` (NED world, FRD body, SI).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Protocol, Union, runtime_checkable

import numpy as np

from merrow import checks
from merrow.frames import FloatArray
from merrow.types import (
    AttitudeSample,
    DepthFrame,
    ImuSample,
    PressureDepthSample,
    ReferenceSample,
    VisualOdometrySample,
)

__all__ = [
    "SensorMessage",
    "SetpointCommand",
    "VehicleCommand",
    "VehicleInterface",
    "VehicleStatus",
    "WrenchCommand",
]

SensorMessage = Union[ImuSample, PressureDepthSample, AttitudeSample, VisualOdometrySample, DepthFrame]
"""Any sensor message a vehicle delivers."""


@dataclass(frozen=True)
class WrenchCommand:
    """A body wrench for the vehicle's thrusters.

    Attributes:
        t: Time (s, runtime clock) the command was computed for.
        wrench: ``[X, Y, Z, K, M, N]`` in the body frame FRD (N, N m).
    """

    t: float
    wrench: FloatArray

    def __post_init__(self) -> None:
        wrench = np.asarray(self.wrench, dtype=float)
        checks.require(wrench.shape == (6,), "wrench", f"expected 6 values, got shape {wrench.shape}")
        checks.require(bool(np.all(np.isfinite(wrench))) and math.isfinite(self.t), "wrench", "expected finite numbers")
        object.__setattr__(self, "wrench", wrench)


@dataclass(frozen=True)
class SetpointCommand:
    """A reference for the autopilot's position controller.

    Attributes:
        t: Time (s, runtime clock) of the reference.
        reference: Position, velocity and acceleration ``[x, y, z, yaw]`` NED
            (m, rad and their derivatives).
    """

    t: float
    reference: ReferenceSample

    def __post_init__(self) -> None:
        ref = self.reference
        values = np.concatenate([ref.position, ref.velocity, ref.acceleration, [self.t]])
        checks.require(bool(np.all(np.isfinite(values))), "reference", "expected finite numbers")


@dataclass(frozen=True)
class CameraPitchCommand:
    """A pitch for the camera's tilt servo (the vehicle keeps it until the next).

    Attributes:
        t: Time (s, runtime clock) of the command.
        pitch: Camera pitch in the body frame (rad, positive looks up).
    """

    t: float
    pitch: float

    def __post_init__(self) -> None:
        checks.require(math.isfinite(self.pitch) and math.isfinite(self.t), "pitch", "expected finite numbers")


VehicleCommand = Union[WrenchCommand, SetpointCommand, CameraPitchCommand]
"""Any command the runtime sends a vehicle."""

LinkState = Literal["connected", "lost", "closed"]


@dataclass(frozen=True)
class VehicleStatus:
    """The vehicle's own view of itself.

    Attributes:
        t: Time (s, runtime clock) of the status.
        link: ``connected`` while the vehicle's heartbeats arrive, ``lost`` when they
            stopped, ``closed`` after :meth:`VehicleInterface.close`.
        armed: Whether the thrusters are enabled.
        mode: The vehicle's flight mode by name (``MANUAL``, ``GUIDED``, ...; ``SIM``
            for the simulator).
        failsafe: A failsafe the vehicle reports (e.g. ``"heartbeat lost"``,
            ``"leak"``, ``"battery"``), or None.
        battery_voltage: Battery voltage (V), None when unknown.
        leak: True when a leak detector fired.
    """

    t: float
    link: LinkState
    armed: bool
    mode: str
    failsafe: str | None = None
    battery_voltage: float | None = None
    leak: bool = False


@runtime_checkable
class VehicleInterface(Protocol):
    """A vehicle as the runtime sees it.

    The runtime calls :meth:`poll` often (at least at the IMU rate), :meth:`send`
    from its control loop and :meth:`status` from its supervision; all calls come
    from one thread. ``now`` is the runtime's monotonic clock (s).
    """

    def poll(self, now: float) -> list[SensorMessage]:
        """Sensor messages that arrived since the last call, oldest first."""
        ...

    def send(self, command: VehicleCommand) -> None:
        """Send a command (the vehicle keeps the last one until the next)."""
        ...

    def arm(self, armed: bool) -> bool:
        """Enable or disable the thrusters; True when the vehicle confirmed it."""
        ...

    def set_mode(self, mode: str) -> bool:
        """Change the flight mode by name; True when the vehicle confirmed it."""
        ...

    def status(self, now: float) -> VehicleStatus:
        """The vehicle's status at ``now``."""
        ...

    def close(self) -> None:
        """Release the link (the vehicle's own failsafes take over)."""
        ...
