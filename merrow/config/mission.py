"""The mission file (``kind: mission``): a scenario plus operator, autonomy, map, motion and control.

The ``autonomy``, ``mapping`` and ``motion`` sections are the autonomy engine's own
settings (:mod:`merrow.planner.settings`); this module only composes them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from merrow import checks
from merrow.config import resources
from merrow.config.scenario import ScenarioConfig
from merrow.config.vehicle import VehicleConfig
from merrow.planner.settings import AutonomySettings, MappingSettings, MotionSettings
from merrow.planner.work_shares import WorkShareSettings
from merrow.sim.structure_geometry import structure_contains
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
        checks.require(
            self.type != "scripted" or self.timeline is not None,
            "timeline",
            "a scripted operator needs a timeline file",
        )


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
        initial_pose: Where it starts (NED); inside the scenario's bounds, above the
            seabed, outside every structure, and clear of the other vehicles (centres
            at least half of each box's diagonal plus ``separation_margin`` apart).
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
        work_shares: Whether and how the remaining frontier of the shared map is
            divided among the vehicles (each is then offered viewpoints in its own
            share first).
    """

    vehicles: tuple[FleetVehicleConfig, ...]
    shared_map: bool = True
    separation_margin: float = 1.0
    claim_radius: float = 4.0
    work_shares: WorkShareSettings = WorkShareSettings()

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
            self._check_fleet(self.fleet)
        self._check_sensing_distance()
        self._check_memory()

    @property
    def sensing_distance(self) -> float:
        """The farthest (m) a depth return reaches the map: the paper's maximum sensing distance.

        The depth camera's ``max_range`` (with ``sensing: stereo`` the stereo head's range
        for the map, :attr:`merrow.sim.sensor_settings.SensorSuite.depth_range`), shortened
        by the water's ``visibility`` and by the map's ``max_range`` (points beyond it are
        not inserted) where those are shorter.
        The mission fills the three autonomy settings that stand for it
        (:func:`merrow.wiring.mission_autonomy`).
        """
        visibility = self.scenario.water.visibility
        return min(
            self.scenario.sensors.depth_range,
            math.inf if visibility is None else visibility,
            self.mapping.max_range,
        )

    def _check_sensing_distance(self) -> None:
        """Refuse a value of the one sensing distance that the mission would not fly.

        A key left at its default is filled from the camera; one set to anything but the
        sensing distance would be replaced without a word, so it is refused instead.
        """
        distance = self.sensing_distance
        defaults = AutonomySettings()
        given = self.autonomy
        for key, value, default in (
            ("autonomy.global_distance", given.global_distance, defaults.global_distance),
            ("autonomy.sensor.max_range", given.sensor.max_range, defaults.sensor.max_range),
            ("autonomy.utility.sensing_range", given.utility.sensing_range, defaults.utility.sensing_range),
        ):
            checks.require(
                value in (default, distance),
                key,
                f"expected {distance:g} m or no value: it is the one sensing distance, set from the "
                "scenario's sensors.depth_camera.max_range (the stereo head's range with sensing: "
                f"stereo; shortened by water.visibility and mapping.max_range), got {value:g} m",
            )

    def _check_fleet(self, fleet: FleetConfig) -> None:
        scenario = self.scenario
        for index, vehicle in enumerate(fleet.vehicles):
            position = vehicle.initial_pose.position
            where = f"vehicles[{index}].initial_pose.position {list(position)}"
            checks.require(scenario.bounds.contains(position), "fleet", f"{where} lies outside the scenario bounds")
            checks.require(
                position[2] < scenario.water.depth,
                "fleet",
                f"{where} is at or below the seabed (water.depth {scenario.water.depth} m)",
            )
            for number, structure in enumerate(scenario.structures):
                inside = bool(structure_contains(structure, position)[0])
                checks.require(
                    not inside,
                    "fleet",
                    f"{where} lies inside structure {structure.name!r} (scenario structures[{number}])",
                )
        radii = [0.5 * float(np.linalg.norm((v.vehicle or scenario.vehicle).size)) for v in fleet.vehicles]
        for i, a in enumerate(fleet.vehicles):
            for j in range(i + 1, len(fleet.vehicles)):
                b = fleet.vehicles[j]
                gap = float(np.linalg.norm(np.subtract(a.initial_pose.position, b.initial_pose.position)))
                needed = radii[i] + radii[j] + fleet.separation_margin
                checks.require(
                    gap >= needed,
                    "fleet",
                    f"vehicles[{i}] ({a.name}) and vehicles[{j}] ({b.name}) "
                    f"start {gap:.3g} m apart, expected at least {needed:.3g} m "
                    "(half of each vehicle's size diagonal plus separation_margin)",
                )

    def _check_memory(self) -> None:
        """Reject map and sensor sizes whose arrays would not fit the memory budget (before any is allocated)."""
        bounds = self.scenario.bounds
        maps = 1 if self.fleet is None or self.fleet.shared_map else len(self.fleet.vehicles)
        voxels = resources.map_voxels(bounds.min, bounds.max, self.mapping.resolution) * maps
        each = "" if maps == 1 else f" in each of {maps} maps"
        resources.check_memory(
            "mapping.resolution",
            f"{self.mapping.resolution} m over the bounds needs about {voxels:.2g} voxels{each}",
            voxels * resources.MAP_BYTES_PER_VOXEL,
        )
        sensor = self.autonomy.sensor
        candidates = self.autonomy.local_samples + self.autonomy.global_samples
        rays = resources.sensor_rays(sensor.columns, sensor.rows, candidates)
        resources.check_memory(
            "autonomy.sensor",
            f"{sensor.columns} x {sensor.rows} rays for each of {candidates} "
            f"candidate viewpoints need about {rays:.2g} rays in one batch",
            rays * resources.SENSOR_BYTES_PER_RAY,
        )
