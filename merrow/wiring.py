"""Builds controllers and estimators by name, for the CLI, benchmarks and tests.

Known controllers: ``pd`` (:class:`merrow.control.pd.PdController`), ``mpc``
(:class:`merrow.control.mpc.MPCController`, default settings). Known estimators:
``truth`` (no estimator: the controller sees the simulator's true state), ``ekf``
(:class:`merrow.estimation.ekf.NavigationEkf` started at the scenario's initial pose,
with its IMU's noise figures and the AHRS fused).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

from merrow.config import ScenarioConfig
from merrow.control.pd import PdController
from merrow.control.vehicle_model import VehicleModel
from merrow.types import Controller, Estimator


def _pd(scenario: ScenarioConfig, model: VehicleModel) -> Controller:
    return PdController(model)


def _mpc(scenario: ScenarioConfig, model: VehicleModel) -> Controller:
    from merrow.control.mpc import MPCController, MPCSettings

    tuning = scenario.vehicle.mpc
    settings = MPCSettings(
        horizon=tuning.horizon,
        dt=tuning.dt,
        position_weight=tuning.position_weight,
        velocity_weight=tuning.velocity_weight,
        thrust_weight=tuning.thrust_weight,
        thrust_rate_weight=tuning.thrust_rate_weight,
        solver=tuning.solver,
        compensate_current=tuning.compensate_current,
        deadline=tuning.deadline,
    )
    return MPCController(model, settings)


def _truth(scenario: ScenarioConfig, model: VehicleModel) -> Estimator | None:
    return None


def _ekf(scenario: ScenarioConfig, model: VehicleModel) -> Estimator | None:
    from merrow.estimation.ekf import EkfSettings, SensorSettings, ekf_for_scenario

    config = scenario.estimator
    settings = replace(
        EkfSettings().with_imu(scenario.sensors.imu).with_ahrs(scenario.sensors.ahrs),
        pressure=SensorSettings(enabled=config.pressure.enabled, noise_scale=config.pressure.noise_scale),
        ahrs=SensorSettings(enabled=config.ahrs.enabled, noise_scale=config.ahrs.noise_scale),
        visual_odometry=SensorSettings(enabled=config.visual_odometry.enabled, noise_scale=config.visual_odometry.noise_scale),
        gate_probability=config.gate_probability,
        history_length=config.history_length,
        use_model=config.use_model,
    )
    return ekf_for_scenario(scenario, model, settings)


CONTROLLERS: dict[str, Callable[[ScenarioConfig, VehicleModel], Controller]] = {"pd": _pd, "mpc": _mpc}
"""Controller factories by name (read-only registry)."""

ESTIMATORS: dict[str, Callable[[ScenarioConfig, VehicleModel], Estimator | None]] = {"truth": _truth, "ekf": _ekf}
"""Estimator factories by name (read-only registry); ``truth`` builds none."""


def controller_rate(name: str, scenario: ScenarioConfig) -> float:
    """Rate (Hz) the named controller runs at: the MPC at its own step, others at 20 Hz."""
    return 1.0 / scenario.vehicle.mpc.dt if name == "mpc" else 20.0


def make_controller(name: str, scenario: ScenarioConfig, model: VehicleModel) -> Controller:
    """Build the controller called ``name`` for a scenario's vehicle.

    Raises:
        ValueError: for an unknown name, listing the known ones.
    """
    try:
        factory = CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"controller: expected one of {sorted(CONTROLLERS)}, got {name!r}") from None
    return factory(scenario, model)


def make_estimator(name: str, scenario: ScenarioConfig, model: VehicleModel) -> Estimator | None:
    """Build the estimator called ``name``; None for ``truth`` (the controller sees the true state).

    Raises:
        ValueError: for an unknown name, listing the known ones.
    """
    try:
        factory = ESTIMATORS[name]
    except KeyError:
        raise ValueError(f"estimator: expected one of {sorted(ESTIMATORS)}, got {name!r}") from None
    return factory(scenario, model)
