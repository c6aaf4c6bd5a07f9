"""The vehicle file (``kind: vehicle``): hydrodynamics, thrusters, limits and tuning."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

import numpy as np
from pydantic import (
    Field,
)

from merrow import checks
from merrow.config._base import NonNegativeFloat, PositiveFloat, _Model
from merrow.control.trajectory import VehicleLimits
from merrow.control.vehicle_model import ThrusterSpec, VehicleParameters

__all__ = ["MpcConfig", "ThrusterSpec", "VehicleConfig", "VehicleLimits", "controllable_axes_rank"]

CONTROLLED_AXES = ("surge", "sway", "heave", "yaw")
"""The body axes the controllers command; the thrusters must drive each independently."""


class MpcConfig(_Model):
    """Tuning of the model-predictive controller for this vehicle (see
    :class:`merrow.control.mpc.MPCSettings` for the exact cost).

    Attributes:
        horizon: Prediction steps.
        dt: Step length (s); the controller runs at ``1 / dt``.
        position_weight: Weights on the ``[x, y, z, yaw]`` error.
        velocity_weight: Weights on the ``[x, y, z, yaw]`` rate error.
        thrust_weight: Weight on the thruster forces (1/N^2).
        thrust_rate_weight: Weight on the change of thruster forces between steps.
        solver: ``rti`` (one SQP step per tick, fast) or ``ipopt`` (converged, reference).
        compensate_current: Give the model the estimated water current.
        deadline: Longest solve (s) before the shifted previous plan is used; None
            waits (deterministic, for simulation), set it on the vehicle.
    """

    horizon: Annotated[int, Field(ge=2, le=200)] = 20
    dt: Annotated[float, Field(gt=0, le=1)] = 0.1
    position_weight: tuple[NonNegativeFloat, NonNegativeFloat, NonNegativeFloat, NonNegativeFloat] = (200.0, 200.0, 200.0, 50.0)
    velocity_weight: tuple[NonNegativeFloat, NonNegativeFloat, NonNegativeFloat, NonNegativeFloat] = (10.0, 10.0, 10.0, 2.0)
    thrust_weight: NonNegativeFloat = 1e-4
    thrust_rate_weight: NonNegativeFloat = 2e-3
    solver: Literal["rti", "ipopt"] = "rti"
    compensate_current: bool = True
    deadline: PositiveFloat | None = None


@dataclass(frozen=True, kw_only=True)
class VehicleConfig(VehicleParameters):
    """A vehicle file: the vehicle's parameters (:class:`merrow.control.vehicle_model.VehicleParameters`)
    plus the tuning of the stack that flies it.

    Attributes:
        kind: Always ``"vehicle"``.
        mpc: Tuning of the model-predictive controller.
    """

    kind: Literal["vehicle"] = "vehicle"
    mpc: MpcConfig = field(default_factory=MpcConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        rank = controllable_axes_rank(self.thrusters)
        checks.require(
            rank == len(CONTROLLED_AXES),
            "thrusters",
            f"the {len(self.thrusters)} thruster(s) can drive only {rank} of {', '.join(CONTROLLED_AXES)} independently "
            "(rank of the surge, sway, heave and yaw rows of the thruster matrix), the controllers need all 4",
        )


def controllable_axes_rank(thrusters: tuple[ThrusterSpec, ...]) -> int:
    """Rank of the surge, sway, heave and yaw rows (0, 1, 2, 5) of the thruster matrix.

    The matrix maps thruster forces to the body wrench: a thruster contributes its
    direction to the forces and ``position x direction`` to the moments (as
    :class:`merrow.control.vehicle_model.VehicleModel` builds it).
    """
    if not thrusters:
        return 0
    positions = np.array([t.position for t in thrusters], dtype=float)
    directions = np.array([t.direction for t in thrusters], dtype=float)
    rows = np.vstack([directions.T, np.cross(positions, directions)[:, 2]])
    return int(np.linalg.matrix_rank(rows, tol=1e-6 * max(1.0, float(np.abs(rows).max()))))
