"""The mission file (``kind: mission``): a scenario plus operator, autonomy, map, motion and control.

The ``autonomy``, ``mapping`` and ``motion`` sections are the autonomy engine's own
settings (:mod:`merrow.planner.settings`); this module only composes them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from merrow import checks
from merrow.config.scenario import ScenarioConfig
from merrow.config.vehicle import VehicleConfig
from merrow.planner.settings import AutonomySettings, MappingSettings, MotionSettings
from merrow.types import PoseSettings

__all__ = ["ControlConfig", "FleetConfig", "FleetVehicleConfig", "MissionConfig", "OperatorConfig"]


@dataclass(frozen=True)
class OperatorConfig:
    """Who commands the mission.

    Attributes:
        type: ``none`` (pure autonomy after each timeout), ``scripted`` (a timeline of
            commands) or ``console`` (the web console).
        timeline: For ``scripted``: a YAML or JSON file of commands, relative to the
            mission file.
    """

    type: Literal["none", "scripted", "console"] = "none"
    timeline: Path | None = None

    def __post_init__(self) -> None:
        checks.one_of(self, "type", ("none", "scripted", "console"))
        checks.require(self.type != "scripted" or self.timeline is not None, "timeline", "a scripted operator needs a timeline file")


@dataclass(frozen=True)
class ControlConfig:
    """Controller and estimator of the simulated vehicle, by the names :mod:`merrow.wiring` builds.

    Attributes:
        controller: ``mpc`` (CasADi MPC) or ``pd``.
        estimator: ``ekf`` (IMU + stereo VO + depth) or ``truth`` (the simulator's state).
    """

    controller: Literal["mpc", "pd"] = "mpc"
    estimator: Literal["ekf", "truth"] = "ekf"

    def __post_init__(self) -> None:
        checks.one_of(self, "controller", ("mpc", "pd"))
        checks.one_of(self, "estimator", ("ekf", "truth"))


@dataclass(frozen=True, kw_only=True)
class FleetVehicleConfig:
    """One vehicle of a fleet.

    Attributes:
        name: Unique vehicle name (the console lists it).
        initial_pose: Where it starts (NED); must lie inside the scenario's bounds.
        vehicle: Its vehicle (a path to a vehicle file, loaded on load); None uses the
            scenario's.
    """

    name: str
    initial_pose: PoseSettings
    vehicle: VehicleConfig | None = None

    def __post_init__(self) -> None:
        checks.require(len(self.name) >= 1, "name", "expected a non-empty name")


@dataclass(frozen=True, kw_only=True)
class FleetConfig:
    """Several vehicles in one scenario, each with its own autonomy and safe motion.

    Attributes:
        vehicles: The vehicles (at least one, names unique).
        shared_map: One occupancy map fed by every vehicle (else one map each).
        separation_margin: Smallest allowed gap between two vehicles' boxes (m); the
            other vehicles and their planned trajectories are obstacles grown by it.
        claim_radius: Viewpoints within this distance of another vehicle's active goal
            are not offered (m).
    """

    vehicles: tuple[FleetVehicleConfig, ...]
    shared_map: bool = True
    separation_margin: float = 1.0
    claim_radius: float = 4.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "separation_margin")
        checks.non_negative(self, "claim_radius")
        checks.require(len(self.vehicles) >= 1, "vehicles", "expected at least one vehicle")
        names = [v.name for v in self.vehicles]
        checks.require(len(set(names)) == len(names), "vehicles", f"vehicle names must be unique, got {names}")


@dataclass(frozen=True, kw_only=True)
class MissionConfig:
    """A simulated inspection mission on a scenario.

    Attributes:
        kind: Always ``"mission"``.
        name: Short name.
        scenario: The scenario (given as a path to a scenario file, loaded on load).
        time_limit: Mission time limit in simulated seconds (s).
        seed: Seed of the mission's own random sources (viewpoint sampling, planner).
        operator: Who commands the mission.
        autonomy: Viewpoints, utility, suggestions and arbitration.
        mapping: The occupancy map.
        motion: The safe motion layer.
        control: Controller and estimator.
        fleet: Several vehicles in the scenario; None is the scenario's one vehicle.
    """

    kind: Literal["mission"] = "mission"
    name: str
    scenario: ScenarioConfig
    time_limit: float = 1800.0
    seed: int = 0
    operator: OperatorConfig = OperatorConfig()
    autonomy: AutonomySettings = AutonomySettings()
    mapping: MappingSettings = MappingSettings()
    motion: MotionSettings = MotionSettings()
    control: ControlConfig = field(default_factory=ControlConfig)
    fleet: FleetConfig | None = None

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "kind", ("mission",))
        checks.positive(self, "time_limit")
        checks.non_negative(self, "seed")
        if self.fleet is not None:
            for index, vehicle in enumerate(self.fleet.vehicles):
                position = vehicle.initial_pose.position
                checks.require(self.scenario.bounds.contains(position), "fleet", f"vehicles[{index}].initial_pose.position {list(position)} lies outside the scenario bounds")
