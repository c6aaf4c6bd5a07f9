"""Builds controllers and estimators by name from a scenario's vehicle, for the CLI, benchmarks and tests.

All mapping from the launch configs to the parts' objects is here; the parts take their
own settings dataclasses, which the vehicle file composes (``mpc:``, ``pd:``,
``estimator:``), so nothing is copied field by field.

Known controllers: ``pd`` (:class:`merrow.control.pd.PdController` with the vehicle's
``pd:`` gains), ``mpc`` (:class:`merrow.control.mpc.MPCController` with the vehicle's
``mpc:`` settings). Known estimators: ``truth`` (no estimator: the controller sees the
simulator's true state), ``ekf`` (:class:`merrow.estimation.ekf.NavigationEkf` with the
vehicle's ``estimator:`` settings, started at the scenario's initial pose).

The one sensing distance (:attr:`merrow.config.MissionConfig.sensing_distance`, from the
scenario's depth camera) is set here into every autonomy setting that stands for it
(:func:`mission_autonomy`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

from merrow.config import MissionConfig, ScenarioConfig
from merrow.control.pd import PdController
from merrow.control.vehicle_model import VehicleModel
from merrow.estimation.settings import EkfSettings
from merrow.planner.settings import AutonomySettings
from merrow.types import Controller, Estimator


def _pd(scenario: ScenarioConfig, model: VehicleModel) -> Controller:
    return PdController(model, scenario.vehicle.pd)


def _mpc(scenario: ScenarioConfig, model: VehicleModel) -> Controller:
    from merrow.control.mpc import MPCController

    return MPCController(model, scenario.vehicle.mpc)


def _truth(scenario: ScenarioConfig, model: VehicleModel) -> Estimator | None:
    return None


def _ekf(scenario: ScenarioConfig, model: VehicleModel) -> Estimator | None:
    from merrow.estimation.ekf import ekf_at_start

    return ekf_at_start(scenario.initial_pose.pose, model, estimator_settings(scenario))


def estimator_settings(scenario: ScenarioConfig) -> EkfSettings:
    """The vehicle file's EKF settings for the scenario's sensing.

    With ``sensors.sensing: stereo`` the odometry is OpenCV's, which estimates each
    sample's covariance from its inliers (:mod:`merrow.vision.odometry`): the filter
    fuses that covariance (times ``visual_odometry.noise_scale``) instead of the vehicle
    file's fixed ``visual_odometry.noise_std``, which describes the simulated odometry's
    fixed noise. The other sensors keep the vehicle file's figures.
    """
    settings = scenario.vehicle.estimator
    if scenario.sensors.sensing != "stereo":
        return settings
    return replace(settings, visual_odometry=replace(settings.visual_odometry, noise_std=None))


CONTROLLERS: dict[str, Callable[[ScenarioConfig, VehicleModel], Controller]] = {"pd": _pd, "mpc": _mpc}
"""Controller factories by name (read-only registry); the names of ``control.controller``."""

ESTIMATORS: dict[str, Callable[[ScenarioConfig, VehicleModel], Estimator | None]] = {"truth": _truth, "ekf": _ekf}
"""Estimator factories by name (read-only registry); ``truth`` builds none; the names of ``control.estimator``."""


def controller_rate(name: str, scenario: ScenarioConfig) -> float:
    """Rate (Hz) the named controller runs at: the MPC at its own step, the PD at its ``rate``."""
    return 1.0 / scenario.vehicle.mpc.dt if name == "mpc" else scenario.vehicle.pd.rate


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


def mission_autonomy(config: MissionConfig) -> AutonomySettings:
    """The mission's autonomy settings with the one sensing distance filled in.

    It is the global viewpoints' dilation (``global_distance``), the simulated sensor's
    range (``sensor.max_range``) and the end of the utility's sensing-range term
    (``utility.sensing_range``). A mission file may leave those three out or give the
    distance itself (the loader refuses other values). To change it, change the camera's
    range (or the water's visibility).

    Raises:
        ValueError: when the utility's ``optimal_range`` is not below the distance.
    """
    distance = config.sensing_distance
    autonomy = config.autonomy
    return replace(
        autonomy,
        global_distance=distance,
        sensor=replace(autonomy.sensor, max_range=distance),
        utility=replace(autonomy.utility, sensing_range=distance),
    )
