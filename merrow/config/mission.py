"""The mission file (``kind: mission``): a scenario plus operator, autonomy, map, motion and control."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    Field,
    model_validator,
)

from merrow.config._base import NonNegativeFloat, PositiveFloat, _Model
from merrow.config.scenario import PoseSettings, ScenarioConfig
from merrow.config.vehicle import VehicleConfig


class OperatorConfig(_Model):
    """Who commands the mission.

    Attributes:
        type: ``none`` (pure autonomy after each timeout), ``scripted`` (a timeline of
            commands) or ``console`` (the web console).
        timeline: For ``scripted``: a YAML or JSON file of commands, relative to the
            mission file.
    """

    type: Literal["none", "scripted", "console"] = "none"
    timeline: Path | None = None

    @model_validator(mode="after")
    def _timeline_needed(self) -> OperatorConfig:
        if self.type == "scripted" and self.timeline is None:
            raise ValueError("a scripted operator needs a timeline file")
        return self


class UtilityWeightsConfig(_Model):
    """Weights of the paper's five utility scores (normalised to sum 1).

    Attributes:
        frontier: Frontier voxels seen.
        occupied: Occupied voxels seen.
        distance_current: Closeness to the vehicle.
        distance_visited: Distance from previously visited positions.
        sensing_range: Closest occupied distance near the optimal sensing range.
    """

    frontier: NonNegativeFloat = 0.4
    occupied: NonNegativeFloat = 0.1
    distance_current: NonNegativeFloat = 0.2
    distance_visited: NonNegativeFloat = 0.15
    sensing_range: NonNegativeFloat = 0.15


class AutonomyConfig(_Model):
    """The autonomy engine: viewpoints, utility, suggestions, arbitration.

    Attributes:
        strategy: ``shared_autonomy`` (the paper's), or a baseline: ``classic_frontier``
            (nearest frontier cluster, Yamauchi) or ``greedy_nbv`` (best single sampled
            view by information gain).
        timeout: Seconds of idle shared mode before the robot goes autonomous.
        cycle_period: Seconds between suggestion cycles.
        suggestions_per_set: ``n``: suggestions kept per viewpoint set.
        local_box: Size ``[x, y, z]`` of the local sampling box around the vehicle (m).
        local_samples: Viewpoints sampled in the local box per cycle.
        global_samples: Occupied voxels sampled for global viewpoints per cycle.
        global_distance: Dilation of the occupied map for global viewpoints (m).
        frontier_distance: Stand-off along a frontier cluster's normal (m).
        optimal_range: Best viewing distance to the structure (m).
        travel_scale: Distance at which closeness to the vehicle falls to 1/e (m).
        novelty_scale: Distance from visited positions at which novelty reaches 1 - 1/e (m).
        sensor_rays: Rays ``[columns, rows]`` of the simulated sensor per viewpoint.
        sensor_range: Range of the simulated sensor (m).
        min_frontier_seen: Least frontier voxels a suggestion must see to count as informative.
        low_information_cycles: Consecutive uninformative cycles that end the mission.
        current_margin: Thrust margin regarded as comfortable in the current (fraction).
        weights: Utility weights.
    """

    strategy: Literal["shared_autonomy", "classic_frontier", "greedy_nbv"] = "shared_autonomy"
    timeout: NonNegativeFloat = 20.0
    cycle_period: PositiveFloat = 2.0
    suggestions_per_set: Annotated[int, Field(ge=1)] = 3
    local_box: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = (8.0, 8.0, 4.0)
    local_samples: Annotated[int, Field(ge=0)] = 350
    global_samples: Annotated[int, Field(ge=0)] = 150
    global_distance: PositiveFloat = 6.0
    frontier_distance: PositiveFloat = 3.0
    optimal_range: PositiveFloat = 3.0
    travel_scale: PositiveFloat = 15.0
    novelty_scale: PositiveFloat = 3.0
    sensor_rays: tuple[Annotated[int, Field(ge=1)], Annotated[int, Field(ge=1)]] = (10, 7)
    sensor_range: PositiveFloat = 8.0
    min_frontier_seen: Annotated[int, Field(ge=0)] = 3
    low_information_cycles: Annotated[int, Field(ge=1)] = 4
    current_margin: Annotated[float, Field(gt=0, le=1)] = 0.2
    weights: UtilityWeightsConfig = UtilityWeightsConfig()


class MappingConfig(_Model):
    """The occupancy map.

    Attributes:
        resolution: Voxel size (m).
        max_range: Depth beyond this is not inserted (m).
        frontier_rule: ``surface`` (occupied/unknown, the paper's) or ``classic``
            (free/unknown).
        insert_every: Insert every k-th depth frame (1 = all).
        pixel_stride: Use every k-th pixel of a depth frame in each direction.
    """

    resolution: PositiveFloat = 0.2
    max_range: PositiveFloat = 10.0
    frontier_rule: Literal["surface", "classic"] = "surface"
    insert_every: Annotated[int, Field(ge=1)] = 1
    pixel_stride: Annotated[int, Field(ge=1)] = 2


class MotionConfig(_Model):
    """The safe motion layer.

    Attributes:
        margin: Safety margin around the vehicle box (m).
        unknown_is_obstacle: Treat unknown voxels near the structure as obstacles.
        unknown_margin: How near (m) to a mapped surface unknown voxels are obstacles.
        planner: ``rrtstar``, ``informed_rrtstar`` or ``bitstar``.
        planner_iterations: Iteration cap of each plan without a solution (keeps missions
            reproducible).
        planner_refinement: Iterations the planner keeps improving a path once it has one.
        collision_update_period: Seconds between rebuilds of the collision octree.
        goal_tolerance: Distance to the goal that counts as arrived (m).
        face_travel_distance: Paths at least this long (m) are flown facing the
            direction of travel (the camera sees where the vehicle goes), turning to the
            goal heading at the end; 0 keeps the interpolated headings.
    """

    margin: NonNegativeFloat = 0.5
    unknown_is_obstacle: bool = True
    unknown_margin: NonNegativeFloat = 1.5
    planner: Literal["rrtstar", "informed_rrtstar", "bitstar"] = "rrtstar"
    planner_iterations: Annotated[int, Field(ge=1)] = 3000
    planner_refinement: Annotated[int, Field(ge=0)] = 300
    collision_update_period: PositiveFloat = 2.0
    goal_tolerance: PositiveFloat = 0.5
    face_travel_distance: NonNegativeFloat = 3.0


class ControlConfig(_Model):
    """Controller and estimator of the simulated vehicle.

    Attributes:
        controller: ``mpc`` (CasADi MPC) or ``pd``.
        estimator: ``ekf`` (IMU + stereo VO + depth) or ``truth`` (the simulator's state).
    """

    controller: Literal["mpc", "pd"] = "mpc"
    estimator: Literal["ekf", "truth"] = "ekf"


class FleetVehicleConfig(_Model):
    """One vehicle of a fleet.

    Attributes:
        name: Unique vehicle name (the console lists it).
        initial_pose: Where it starts (NED); must lie inside the scenario's bounds.
        vehicle: Its vehicle (a path to a vehicle file, loaded on load); None uses the
            scenario's.
    """

    name: Annotated[str, Field(min_length=1)]
    initial_pose: PoseSettings
    vehicle: VehicleConfig | None = None


class FleetConfig(_Model):
    """Several vehicles in one scenario, each with its own autonomy and safe motion.

    Attributes:
        vehicles: The vehicles (at least one, names unique).
        shared_map: One occupancy map fed by every vehicle (else one map each).
        separation_margin: Smallest allowed gap between two vehicles' boxes (m); the
            other vehicles and their planned trajectories are obstacles grown by it.
        claim_radius: Viewpoints within this distance of another vehicle's active goal
            are not offered (m).
    """

    vehicles: Annotated[list[FleetVehicleConfig], Field(min_length=1)]
    shared_map: bool = True
    separation_margin: PositiveFloat = 1.0
    claim_radius: NonNegativeFloat = 4.0

    @model_validator(mode="after")
    def _unique_names(self) -> FleetConfig:
        names = [v.name for v in self.vehicles]
        if len(set(names)) != len(names):
            raise ValueError(f"vehicle names must be unique, got {names}")
        return self


class MissionConfig(_Model):
    """A simulated inspection mission on a scenario.

    Attributes:
        kind: Always ``"mission"``.
        name: Short name.
        scenario: The scenario (given as a path to a scenario file, loaded on load).
        time_limit: Mission time limit in simulated seconds.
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
    time_limit: PositiveFloat = 1800.0
    seed: int = 0
    operator: OperatorConfig = OperatorConfig()
    autonomy: AutonomyConfig = AutonomyConfig()
    mapping: MappingConfig = MappingConfig()
    motion: MotionConfig = MotionConfig()
    control: ControlConfig = ControlConfig()
    fleet: FleetConfig | None = None

    @model_validator(mode="after")
    def _fleet_inside_bounds(self) -> MissionConfig:
        if self.fleet is not None:
            for index, vehicle in enumerate(self.fleet.vehicles):
                if not self.scenario.bounds.contains(vehicle.initial_pose.position):
                    raise ValueError(f"fleet.vehicles[{index}].initial_pose.position {list(vehicle.initial_pose.position)} lies outside the scenario bounds")
        return self


