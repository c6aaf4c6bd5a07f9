"""Launch configuration: YAML files under ``launch_configs/`` loaded into validated models.

Three kinds of file exist, recognised by their ``kind:`` key (or, when it is missing,
by their keys): ``vehicle`` (:class:`VehicleConfig`), ``scenario``
(:class:`ScenarioConfig`) and ``mission`` (:class:`MissionConfig`). All values are SI
units and radians unless the key name carries a unit suffix (``_deg``). Positions are
NED (z is depth, positive down), body vectors FRD, see :mod:`merrow.frames`.

Every problem is reported as a :class:`ConfigError` whose lines name the file, the key
and what was expected, e.g.::

    bluerov2.yaml: mass: expected a number > 0, got -1

Paths inside a file (a scenario's ``vehicle``, a mesh ``file``) are relative to that
file's folder; a path that does not exist there is also looked up in the launch
configs shipped with merrow, so ``vehicle: vehicles/bluerov2_heavy.yaml`` always works.
"""

from __future__ import annotations

from merrow.config._base import (
    ConfigError,
    NonNegativeFloat,
    PositiveFloat,
    Vec3,
    Vec4,
    Vec6,
)
from merrow.config.loader import (
    LAUNCH_CONFIGS_DIR,
    AnyConfig,
    default_mission_path,
    default_scenario_path,
    detect_kind,
    load_config,
    load_mission,
    load_scenario,
    load_vehicle,
    resolve_path,
)
from merrow.config.mission import (
    AutonomyConfig,
    ControlConfig,
    FleetConfig,
    FleetVehicleConfig,
    MappingConfig,
    MissionConfig,
    MotionConfig,
    OperatorConfig,
    UtilityWeightsConfig,
)
from merrow.config.scenario import (
    AhrsConfig,
    Bounds,
    ConstantCurrentConfig,
    CurrentConfig,
    DepthCameraConfig,
    DepthProfileCurrentConfig,
    GravityBaseConfig,
    GustCurrentConfig,
    HarbourWallConfig,
    ImuConfig,
    MeshConfig,
    MonopileConfig,
    PoseSettings,
    PressureConfig,
    QuarryFaceConfig,
    ScenarioConfig,
    SensorsConfig,
    SimulationConfig,
    StructureConfig,
    TestTankConfig,
    TidalCurrentConfig,
    VisualOdometryConfig,
    WaterConfig,
)
from merrow.config.vehicle import ThrusterSpec, VehicleConfig, VehicleLimits

__all__ = ['AhrsConfig', 'AnyConfig', 'AutonomyConfig', 'Bounds', 'ConfigError', 'ConstantCurrentConfig', 'ControlConfig', 'CurrentConfig', 'DepthCameraConfig', 'DepthProfileCurrentConfig', 'FleetConfig', 'FleetVehicleConfig', 'GravityBaseConfig', 'GustCurrentConfig', 'HarbourWallConfig', 'ImuConfig', 'LAUNCH_CONFIGS_DIR', 'MappingConfig', 'MeshConfig', 'MissionConfig', 'MonopileConfig', 'MotionConfig', 'NonNegativeFloat', 'OperatorConfig', 'PoseSettings', 'PositiveFloat', 'PressureConfig', 'QuarryFaceConfig', 'ScenarioConfig', 'SensorsConfig', 'SimulationConfig', 'StructureConfig', 'TestTankConfig', 'ThrusterSpec', 'TidalCurrentConfig', 'UtilityWeightsConfig', 'Vec3', 'Vec4', 'Vec6', 'VehicleConfig', 'VehicleLimits', 'VisualOdometryConfig', 'WaterConfig', 'default_mission_path', 'default_scenario_path', 'detect_kind', 'load_config', 'load_mission', 'load_scenario', 'load_vehicle', 'resolve_path']
