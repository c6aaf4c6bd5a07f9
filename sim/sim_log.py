"""What the simulator produces: the per-step result and the columnar log of a run.

:class:`StepResult` is what one :meth:`merrow.sim.simulator.Simulator.step` returns (and
what step listeners get); :class:`SimulationLog` keeps every step and sensor message
of a run in :class:`Table` columns, written by :mod:`merrow.sim.recording`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from merrow.estimation.sensors import DvlSample
from merrow.frames import FloatArray
from merrow.types import (
    AttitudeSample,
    CollisionEvent,
    DepthFrame,
    ImuSample,
    PressureDepthSample,
    ReferenceSample,
    StereoPair,
    VehicleState,
    VisualOdometrySample,
)

Message = ImuSample | PressureDepthSample | AttitudeSample | VisualOdometrySample | DepthFrame | DvlSample
"""A sensor message of the simulator."""


class Table:
    """Preallocated columnar storage that grows by doubling when full.

    Args:
        columns: Column name -> (shape of one row, dtype).
        capacity: Initial number of rows.
    """

    def __init__(self, columns: dict[str, tuple[tuple[int, ...], Any]], capacity: int = 1024) -> None:
        self._columns = columns
        self._data = {
            name: np.zeros((max(capacity, 1), *shape), dtype=dtype) for name, (shape, dtype) in columns.items()
        }
        self._arrays = list(self._data.values())
        self.size = 0

    def reserve(self, capacity: int) -> None:
        """Make room for ``capacity`` rows in total."""
        current = next(iter(self._data.values())).shape[0]
        if capacity <= current:
            return
        for name, array in self._data.items():
            grown = np.zeros((capacity, *array.shape[1:]), dtype=array.dtype)
            grown[: self.size] = array[: self.size]
            self._data[name] = grown
        self._arrays = list(self._data.values())

    def append(self, *values: Any) -> None:
        """Add one row: one value per column, in the order the columns were declared.

        Raises:
            ValueError: when the number of values does not match the columns.
        """
        if len(values) != len(self._arrays):
            raise ValueError(f"expected {len(self._arrays)} values ({', '.join(self._columns)}), got {len(values)}")
        i = self.size
        if i >= self._arrays[0].shape[0]:
            self.reserve(2 * self._arrays[0].shape[0])
        for array, value in zip(self._arrays, values, strict=True):
            array[i] = value
        self.size = i + 1

    def __getitem__(self, name: str) -> np.ndarray:
        """The filled rows of a column (a view)."""
        return self._data[name][: self.size]

    def names(self) -> list[str]:
        """Column names."""
        return list(self._columns)


@dataclass
class SimulationLog:
    """Everything a run produced, as columnar arrays (NED / FRD, SI units).

    Attributes:
        states: Per integration step: ``t`` (s), ``eta`` (6), ``nu`` (6), ``eta_estimate``
            and ``nu_estimate`` (what the controller last saw), ``thrust`` (n, N),
            ``current`` (3, m/s NED), ``in_contact`` (bool).
        imu: ``t``, ``angular_velocity`` (3), ``specific_force`` (3).
        pressure: ``t``, ``depth``.
        visual_odometry: ``t``, ``t_previous``, ``delta`` (6: x, y, z, roll, pitch, yaw
            of the relative pose), ``valid``.
        depth: ``t``, ``valid_fraction``, ``median_depth`` (m, nan when empty).
        collisions: One event per episode of contact.
        ahrs: ``t``, ``rpy`` (3, rad).
        dvl: Per ping: ``t``, ``velocity`` (3, m/s FRD, nan without lock), ``locked``.
    """

    states: Table
    imu: Table
    pressure: Table
    visual_odometry: Table
    depth: Table
    collisions: list[CollisionEvent] = field(default_factory=list)
    ahrs: Table = field(default_factory=lambda: Table({"t": ((), np.float64), "rpy": ((3,), np.float64)}, 256))
    dvl: Table = field(
        default_factory=lambda: Table(
            {"t": ((), np.float64), "velocity": ((3,), np.float64), "locked": ((), np.bool_)}, 256
        )
    )

    @classmethod
    def empty(cls, n_thrusters: int, capacity: int = 1024) -> SimulationLog:
        """A log with room for ``capacity`` steps."""
        f, b = np.float64, np.bool_
        states = Table(
            {
                "t": ((), f),
                "eta": ((6,), f),
                "nu": ((6,), f),
                "eta_estimate": ((6,), f),
                "nu_estimate": ((6,), f),
                "thrust": ((n_thrusters,), f),
                "current": ((3,), f),
                "in_contact": ((), b),
            },
            capacity,
        )
        imu = Table({"t": ((), f), "angular_velocity": ((3,), f), "specific_force": ((3,), f)}, capacity)
        pressure = Table({"t": ((), f), "depth": ((), f)}, 256)
        vo = Table({"t": ((), f), "t_previous": ((), f), "delta": ((6,), f), "valid": ((), b)}, 256)
        depth = Table({"t": ((), f), "valid_fraction": ((), f), "median_depth": ((), f)}, 256)
        return cls(states, imu, pressure, vo, depth)

    def arrays(self) -> dict[str, np.ndarray]:
        """Flat name -> array mapping (``t``, ``eta``, ..., ``imu_t``, ``vo_valid``, ...)."""
        out: dict[str, np.ndarray] = {name: self.states[name] for name in self.states.names()}
        for prefix, table in (
            ("imu", self.imu),
            ("pressure", self.pressure),
            ("ahrs", self.ahrs),
            ("vo", self.visual_odometry),
            ("depth", self.depth),
            ("dvl", self.dvl),
        ):
            for name in table.names():
                out[f"{prefix}_{name}"] = table[name]
        out["collision_t"] = np.array([c.t for c in self.collisions], dtype=float)
        out["collision_position"] = np.array([c.position for c in self.collisions], dtype=float).reshape(-1, 3)
        out["collision_penetration"] = np.array([c.penetration for c in self.collisions], dtype=float)
        out["collision_what"] = np.array([c.what for c in self.collisions], dtype=str)
        return out


@dataclass(frozen=True)
class ControlTick:
    """One controller update of a step.

    Attributes:
        t: Time (s).
        reference: The reference the controller followed.
        thrust: The thruster forces commanded (N, clipped to their limits).
        wrench: The body wrench of that thrust (N, N m), as the estimator's model update got it.
    """

    t: float
    reference: ReferenceSample
    thrust: FloatArray
    wrench: FloatArray


@dataclass(frozen=True)
class StepResult:
    """What one step produced (the state at the step's start time).

    Attributes:
        t: Time (s).
        eta: True pose (NED, m, rad).
        nu: True body velocity (FRD).
        estimate: The state the controller last saw (the estimator's latest output,
            taken once per controller period; the truth without an estimator).
        thrust: Thruster forces applied over the step (N).
        current: Water current at the vehicle (m/s, NED).
        messages: Sensor messages taken at ``t``.
        collision: A new contact episode that started at ``t``, if any.
        control: The controller update at ``t`` (after the step's sensor messages went to
            the estimator), if the controller ran.
        images: The stereo pair rendered at ``t`` (``sensing: stereo``), if any: what the
            depth frame and odometry sample among ``messages`` were computed from.
    """

    t: float
    eta: FloatArray
    nu: FloatArray
    estimate: VehicleState
    thrust: FloatArray
    current: FloatArray
    messages: tuple[Message, ...]
    collision: CollisionEvent | None
    control: ControlTick | None = None
    images: StereoPair | None = None
