"""Launch configuration: YAML files under ``launch_configs/`` loaded into validated models.

Five kinds of file exist, recognised by their ``kind:`` key (or, when it is missing,
by their keys): ``vehicle`` (:class:`VehicleConfig`), ``scenario``
(:class:`ScenarioConfig`), ``mission`` (:class:`MissionConfig`), ``runtime``
(:class:`RuntimeConfig`, a mission flown by ``merrow vehicle``) and ``suite``
(:class:`SuiteConfig`, cases checked offline; :func:`merrow.check.suite.load_suite`
expands them). All values are SI
units and radians unless the key name carries a unit suffix (``_deg``). Positions are
NED (z is depth, positive down), body vectors FRD, see :mod:`merrow.frames`.

Every problem is reported as a :class:`ConfigError` whose lines name the file, the key
and what was expected, e.g.::

    bluerov2.yaml: mass: expected numbers > 0, got -1.0

The settings themselves are the parts' frozen dataclasses (declared once, beside the
code that uses them); the schema modules here compose them, and :mod:`.overrides`
applies ``--set KEY.PATH=VALUE`` and writes the fully resolved config of a run.

Paths inside a file (a scenario's ``vehicle``, a mesh ``file``) are relative to that
file's folder; a path that does not exist there is also looked up in the launch
configs shipped with merrow, so ``vehicle: vehicles/bluerov2_heavy.yaml`` always works.
"""

from __future__ import annotations

from merrow.config.errors import ConfigError
from merrow.config.loader import (
    LAUNCH_CONFIGS_DIR,
    AnyConfig,
    default_mission_path,
    default_scenario_path,
    detect_kind,
    load_config,
    load_mission,
    load_runtime,
    load_scenario,
    load_suite_config,
    load_vehicle,
    resolve_path,
)
from merrow.config.mission import ControlConfig, FleetConfig, FleetVehicleConfig, MissionConfig, OperatorConfig
from merrow.config.runtime import RuntimeConfig, RuntimeVehicleConfig
from merrow.config.scenario import CurrentConfig, ScenarioConfig, StructureConfig
from merrow.config.suite import SuiteConfig
from merrow.config.vehicle import VehicleConfig

__all__ = [
    "LAUNCH_CONFIGS_DIR",
    "AnyConfig",
    "ConfigError",
    "ControlConfig",
    "CurrentConfig",
    "FleetConfig",
    "FleetVehicleConfig",
    "MissionConfig",
    "OperatorConfig",
    "RuntimeConfig",
    "RuntimeVehicleConfig",
    "ScenarioConfig",
    "StructureConfig",
    "SuiteConfig",
    "VehicleConfig",
    "default_mission_path",
    "default_scenario_path",
    "detect_kind",
    "load_config",
    "load_mission",
    "load_runtime",
    "load_scenario",
    "load_suite_config",
    "load_vehicle",
    "resolve_path",
]
