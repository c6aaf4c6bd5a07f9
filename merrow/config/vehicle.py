"""The vehicle file (``kind: vehicle``): hydrodynamics, thrusters, limits and the tuning of the stack that flies it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from merrow.control.mpc import MPCSettings
from merrow.control.pd import PdGains
from merrow.control.vehicle_model import VehicleParameters
from merrow.estimation.settings import EkfSettings

__all__ = ["VehicleConfig"]


@dataclass(frozen=True, kw_only=True)
class VehicleConfig(VehicleParameters):
    """A vehicle file: the vehicle's parameters plus the tuning of the controllers and the estimator that fly it.

    The parameters are :class:`merrow.control.vehicle_model.VehicleParameters`.

    Attributes:
        kind: Always ``"vehicle"``.
        mpc: Tuning of the model-predictive controller (:class:`merrow.control.mpc.MPCSettings`).
        pd: Gains of the PD controller (:class:`merrow.control.pd.PdGains`).
        estimator: Tuning of the navigation EKF (:class:`merrow.estimation.ekf.EkfSettings`).
        provenance: Where tuned values came from, written by ``merrow tune --export``
            (the study, the trial, its objectives on the training and held-out suites,
            the seeds, the merrow version); never read by the stack.
    """

    kind: Literal["vehicle"] = "vehicle"
    mpc: MPCSettings = field(default_factory=MPCSettings)
    pd: PdGains = field(default_factory=PdGains)
    estimator: EkfSettings = field(default_factory=EkfSettings)
    provenance: dict[str, Any] | None = None
