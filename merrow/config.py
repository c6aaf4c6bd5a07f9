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

import math
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from merrow.launch_configs import LAUNCH_CONFIGS_DIR

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]
Vec6 = tuple[float, float, float, float, float, float]
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]


class ConfigError(Exception):
    """One or more problems in launch configuration files.

    Attributes:
        problems: One line per problem, each naming file, key and expectation.
    """

    def __init__(self, problems: list[str]) -> None:
        super().__init__("\n".join(problems))
        self.problems = problems


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class VehicleLimits(_Model):
    """Motion limits used for trajectories, per axis ``[x, y, z, yaw]`` in the world frame.

    Attributes:
        velocity: Maximum speed (m/s, m/s, m/s, rad/s).
        acceleration: Maximum acceleration (m/s^2, rad/s^2).
        jerk: Maximum jerk (m/s^3, rad/s^3).
    """

    velocity: tuple[PositiveFloat, PositiveFloat, PositiveFloat, PositiveFloat]
    acceleration: tuple[PositiveFloat, PositiveFloat, PositiveFloat, PositiveFloat]
    jerk: tuple[PositiveFloat, PositiveFloat, PositiveFloat, PositiveFloat]


class ThrusterConfig(_Model):
    """One thruster.

    Attributes:
        name: Label used in logs.
        position: Position in the body frame, FRD (m).
        direction: Direction of positive thrust on the vehicle, FRD; normalised on load.
        max_forward: Largest positive thrust (N).
        max_reverse: Largest thrust in reverse, as a positive number (N).
    """

    name: str
    position: Vec3
    direction: Vec3
    max_forward: PositiveFloat
    max_reverse: PositiveFloat

    @field_validator("direction")
    @classmethod
    def _unit_direction(cls, value: Vec3) -> Vec3:
        norm = math.sqrt(sum(c * c for c in value))
        if norm < 1e-9:
            raise ValueError("expected a non-zero direction vector")
        return (value[0] / norm, value[1] / norm, value[2] / norm)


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


class VehicleConfig(_Model):
    """Hydrodynamic and actuator parameters of a vehicle (Fossen 6-DOF model).

    Attributes:
        kind: Always ``"vehicle"``.
        name: Human-readable name.
        source: Where the parameters come from (publication, estimate and reasoning).
        estimated: True when the parameter set is estimated rather than published.
        mass: Mass in air (kg).
        displaced_volume: Displaced water volume (m^3); buoyancy = density * g * volume.
        center_of_gravity: ``r_G`` in the body frame, FRD (m).
        center_of_buoyancy: ``r_B`` in the body frame, FRD (m); above CG means negative z.
        inertia: Principal moments about the body axes at the origin (kg m^2).
        added_mass: Diagonal added mass ``[X_udot, Y_vdot, Z_wdot, K_pdot, M_qdot, N_rdot]``
            as positive numbers (kg, kg m^2).
        linear_damping: Diagonal linear damping, positive (N s/m, N m s/rad).
        quadratic_damping: Diagonal quadratic damping, positive (N s^2/m^2, N m s^2/rad^2).
        size: Bounding box ``[length, width, height]`` of the vehicle (m), centred on the
            body origin; used for collision checking.
        thrusters: The thrusters.
        limits: Trajectory limits.
        mpc: Tuning of the model-predictive controller.
    """

    kind: Literal["vehicle"] = "vehicle"
    name: str
    source: str
    estimated: bool
    mass: PositiveFloat
    displaced_volume: PositiveFloat
    center_of_gravity: Vec3 = (0.0, 0.0, 0.0)
    center_of_buoyancy: Vec3
    inertia: tuple[PositiveFloat, PositiveFloat, PositiveFloat]
    added_mass: tuple[NonNegativeFloat, NonNegativeFloat, NonNegativeFloat, NonNegativeFloat, NonNegativeFloat, NonNegativeFloat]
    linear_damping: tuple[NonNegativeFloat, NonNegativeFloat, NonNegativeFloat, NonNegativeFloat, NonNegativeFloat, NonNegativeFloat]
    quadratic_damping: tuple[NonNegativeFloat, NonNegativeFloat, NonNegativeFloat, NonNegativeFloat, NonNegativeFloat, NonNegativeFloat]
    size: tuple[PositiveFloat, PositiveFloat, PositiveFloat]
    thrusters: list[ThrusterConfig] = Field(min_length=1)
    limits: VehicleLimits
    mpc: MpcConfig = MpcConfig()


class Bounds(_Model):
    """An axis-aligned box in NED (m).

    Attributes:
        min: Lowest corner ``[x, y, z]``.
        max: Highest corner ``[x, y, z]``; every component must exceed ``min``.
    """

    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> Bounds:
        if any(lo >= hi for lo, hi in zip(self.min, self.max)):
            raise ValueError(f"expected min < max on every axis, got min={list(self.min)} max={list(self.max)}")
        return self

    def contains(self, point: Any, margin: float = 0.0) -> bool:
        """True when ``point`` lies inside the box shrunk by ``margin``."""
        p = np.asarray(point, dtype=float)
        return bool(np.all(p >= np.asarray(self.min) + margin) and np.all(p <= np.asarray(self.max) - margin))


class PoseConfig(_Model):
    """A pose in NED.

    Attributes:
        position: ``[x, y, z]`` (m).
        rpy_deg: ``[roll, pitch, yaw]`` (degrees, ZYX order).
    """

    position: Vec3
    rpy_deg: Vec3 = (0.0, 0.0, 0.0)


class WaterConfig(_Model):
    """The water body.

    Attributes:
        density: Water density (kg/m^3); 1025 for sea water, 1000 fresh.
        depth: Depth of the flat seabed below the surface (m).
        seabed: Whether the seabed is part of the scene (rendered, sensed, collidable).
    """

    density: Annotated[float, Field(ge=900, le=1100)] = 1025.0
    depth: PositiveFloat
    seabed: bool = True


class GravityBaseConfig(_Model):
    """A gravity-base wind-turbine foundation: base slab, cone, shaft to the surface.

    Attributes:
        type: ``"gravity_base"``.
        name: Label of the structure.
        position: Centre of the slab's underside, NED (m); usually on the seabed.
        slab_radius: Radius of the circular base slab (m).
        slab_height: Height of the slab (m).
        cone_base_radius: Radius of the cone where it sits on the slab (m).
        cone_top_radius: Radius at the top of the cone (m).
        cone_height: Height of the cone (m).
        shaft_radius: Radius of the shaft above the cone (m).
        top_depth: Depth of the top of the shaft (m); 0 reaches the surface.
    """

    type: Literal["gravity_base"]
    name: str = "gravity_base"
    position: Vec3
    slab_radius: PositiveFloat = 8.0
    slab_height: PositiveFloat = 2.0
    cone_base_radius: PositiveFloat = 6.0
    cone_top_radius: PositiveFloat = 2.5
    cone_height: PositiveFloat = 8.0
    shaft_radius: PositiveFloat = 2.5
    top_depth: NonNegativeFloat = 0.0


class MonopileConfig(_Model):
    """A monopile with a transition piece.

    Attributes:
        type: ``"monopile"``.
        name: Label of the structure.
        position: Centre of the pile where it meets the seabed, NED (m).
        pile_radius: Radius of the pile (m).
        transition_piece_radius: Radius of the transition piece (m), larger than the pile.
        transition_piece_bottom_depth: Depth of the transition piece's lower end (m).
        top_depth: Depth of the top of the structure (m); 0 reaches the surface.
        scour_protection_radius: Radius of the rock berm around the foot (m), 0 for none.
    """

    type: Literal["monopile"]
    name: str = "monopile"
    position: Vec3
    pile_radius: PositiveFloat = 3.0
    transition_piece_radius: PositiveFloat = 3.4
    transition_piece_bottom_depth: NonNegativeFloat = 10.0
    top_depth: NonNegativeFloat = 0.0
    scour_protection_radius: NonNegativeFloat = 0.0


class HarbourWallConfig(_Model):
    """A straight quay or harbour wall rising from the seabed.

    Attributes:
        type: ``"harbour_wall"``.
        name: Label of the structure.
        position: Centre of the wall's foot on its water side, NED (m).
        yaw_deg: Heading of the wall's outward normal (towards the water), degrees.
        length: Length along the wall (m).
        height: Height above its foot (m).
        thickness: Thickness (m).
    """

    type: Literal["harbour_wall"]
    name: str = "harbour_wall"
    position: Vec3
    yaw_deg: float = 0.0
    length: PositiveFloat = 30.0
    height: PositiveFloat = 10.0
    thickness: PositiveFloat = 2.0


class TestTankConfig(_Model):
    """A rectangular test tank: four walls and a floor (the floor replaces the seabed).

    Attributes:
        type: ``"test_tank"``.
        name: Label of the structure.
        position: Centre of the tank floor, NED (m).
        size: Inner ``[length (north), width (east), depth]`` (m).
        wall_thickness: Thickness of walls and floor (m).
    """

    type: Literal["test_tank"]
    name: str = "test_tank"
    position: Vec3
    size: tuple[PositiveFloat, PositiveFloat, PositiveFloat]
    wall_thickness: PositiveFloat = 0.3


class QuarryFaceConfig(_Model):
    """A rough, near-vertical rock face (as in a flooded quarry).

    Attributes:
        type: ``"quarry_face"``.
        name: Label of the structure.
        position: Centre of the face's foot, NED (m).
        yaw_deg: Heading of the face's outward normal, degrees.
        width: Width along the face (m).
        height: Height above the foot (m).
        roughness: Standard deviation of the face relief (m).
        seed: Seed of the relief.
    """

    type: Literal["quarry_face"]
    name: str = "quarry_face"
    position: Vec3
    yaw_deg: float = 0.0
    width: PositiveFloat = 25.0
    height: PositiveFloat = 12.0
    roughness: NonNegativeFloat = 0.4
    seed: int = 0


class MeshConfig(_Model):
    """Any triangle mesh file (STL, OBJ, PLY) placed with a pose.

    Attributes:
        type: ``"mesh"``.
        name: Label of the structure.
        file: Path of the mesh, relative to the scenario file (resolved on load).
        pose: Placement of the mesh's frame in NED; the mesh's own axes are taken as NED.
        scale: Uniform scale applied to the mesh's vertices.
    """

    type: Literal["mesh"]
    name: str = "mesh"
    file: Path
    pose: PoseConfig
    scale: PositiveFloat = 1.0


StructureConfig = Annotated[
    Union[GravityBaseConfig, MonopileConfig, HarbourWallConfig, TestTankConfig, QuarryFaceConfig, MeshConfig],
    Field(discriminator="type"),
]


class ConstantCurrentConfig(_Model):
    """Uniform, steady current.

    Attributes:
        type: ``"constant"``.
        velocity: Water velocity ``[north, east, down]`` (m/s).
    """

    type: Literal["constant"]
    velocity: Vec3


class DepthProfileCurrentConfig(_Model):
    """Current varying with depth, linearly interpolated, held beyond the ends.

    Attributes:
        type: ``"depth_profile"``.
        depths: Increasing depths (m).
        velocities: Water velocity ``[n, e, d]`` at each depth (m/s).
    """

    type: Literal["depth_profile"]
    depths: list[float] = Field(min_length=2)
    velocities: list[Vec3] = Field(min_length=2)

    @model_validator(mode="after")
    def _consistent(self) -> DepthProfileCurrentConfig:
        if len(self.depths) != len(self.velocities):
            raise ValueError(f"expected as many velocities as depths, got {len(self.velocities)} and {len(self.depths)}")
        if any(b <= a for a, b in zip(self.depths, self.depths[1:])):
            raise ValueError("expected strictly increasing depths")
        return self


class TidalCurrentConfig(_Model):
    """A tidal current: speed varies sinusoidally, direction may rotate (tidal ellipse).

    Attributes:
        type: ``"tidal"``.
        max_speed: Speed along the major axis at peak flow (m/s).
        minor_axis_ratio: Minor/major axis of the tidal ellipse; 0 for a rectilinear tide.
        direction_deg: Heading of the major axis (flood direction), degrees.
        period: Tidal period (s); 44712 for the M2 constituent.
        phase_deg: Phase at t = 0, degrees (90 starts at peak flow).
    """

    type: Literal["tidal"]
    max_speed: NonNegativeFloat
    minor_axis_ratio: Annotated[float, Field(ge=0, le=1)] = 0.0
    direction_deg: float = 0.0
    period: PositiveFloat = 44712.0
    phase_deg: float = 90.0


class GustCurrentConfig(_Model):
    """A mean current with seeded random gusts (Ornstein-Uhlenbeck per axis).

    Attributes:
        type: ``"gusts"``.
        mean: Mean water velocity ``[n, e, d]`` (m/s).
        std: Stationary standard deviation of the gusts, per horizontal axis (m/s);
            the vertical component uses a quarter of it.
        time_constant: Correlation time of the gusts (s).
        seed: Seed of the random process.
    """

    type: Literal["gusts"]
    mean: Vec3
    std: NonNegativeFloat
    time_constant: PositiveFloat = 20.0
    seed: int = 0


CurrentConfig = Annotated[
    Union[ConstantCurrentConfig, DepthProfileCurrentConfig, TidalCurrentConfig, GustCurrentConfig],
    Field(discriminator="type"),
]


class DepthCameraConfig(_Model):
    """Stereo depth camera (pinhole).

    Attributes:
        rate: Frame rate (Hz).
        width: Image width (px).
        height: Image height (px).
        horizontal_fov_deg: Horizontal field of view (degrees).
        min_range: Closest measurable depth (m).
        max_range: Farthest measurable depth (m).
        depth_noise_coeff: Stereo depth noise ``sigma = coeff * z^2`` (1/m).
        mount: Camera pose in the body frame (its x axis is the viewing direction).
    """

    rate: PositiveFloat = 5.0
    width: Annotated[int, Field(ge=2)] = 160
    height: Annotated[int, Field(ge=2)] = 120
    horizontal_fov_deg: Annotated[float, Field(gt=0, lt=180)] = 80.0
    min_range: NonNegativeFloat = 0.3
    max_range: PositiveFloat = 10.0
    depth_noise_coeff: NonNegativeFloat = 0.002
    mount: PoseConfig = PoseConfig(position=(0.2, 0.0, 0.0))

    @model_validator(mode="after")
    def _ranges(self) -> DepthCameraConfig:
        if self.min_range >= self.max_range:
            raise ValueError(f"expected min_range < max_range, got {self.min_range} and {self.max_range}")
        return self


class ImuConfig(_Model):
    """Inertial measurement unit (continuous-time noise parameters).

    Attributes:
        rate: Sample rate (Hz).
        gyro_noise_density: Gyro white noise (rad/s/sqrt(Hz)).
        gyro_bias_random_walk: Gyro bias random walk (rad/s^2/sqrt(Hz)).
        gyro_bias_initial_std: Standard deviation of the initial gyro bias (rad/s).
        accel_noise_density: Accelerometer white noise (m/s^2/sqrt(Hz)).
        accel_bias_random_walk: Accelerometer bias random walk (m/s^3/sqrt(Hz)).
        accel_bias_initial_std: Standard deviation of the initial accelerometer bias (m/s^2).
    """

    rate: PositiveFloat = 100.0
    gyro_noise_density: NonNegativeFloat = 1.7e-4
    gyro_bias_random_walk: NonNegativeFloat = 2.0e-5
    gyro_bias_initial_std: NonNegativeFloat = 1.0e-3
    accel_noise_density: NonNegativeFloat = 2.0e-3
    accel_bias_random_walk: NonNegativeFloat = 3.0e-4
    accel_bias_initial_std: NonNegativeFloat = 2.0e-2


class VisualOdometryConfig(_Model):
    """Stereo visual odometry between keyframes.

    Attributes:
        rate: Keyframe rate (Hz).
        translation_noise: Translation error std as a fraction of the distance moved
            between keyframes (plus ``translation_noise_floor``).
        translation_noise_floor: Translation error std per keyframe (m).
        rotation_noise: Rotation error std per keyframe (rad).
        min_valid_fraction: Fraction of valid depth pixels below which tracking fails.
        min_distance: Mean scene depth below which tracking fails (m, too close).
        dropout_probability: Chance that a keyframe fails for no visible reason.
    """

    rate: PositiveFloat = 5.0
    translation_noise: NonNegativeFloat = 0.005
    translation_noise_floor: NonNegativeFloat = 0.002
    rotation_noise: NonNegativeFloat = 0.002
    min_valid_fraction: Annotated[float, Field(ge=0, le=1)] = 0.05
    min_distance: NonNegativeFloat = 0.4
    dropout_probability: Annotated[float, Field(ge=0, le=1)] = 0.01


class PressureConfig(_Model):
    """Pressure depth sensor.

    Attributes:
        rate: Sample rate (Hz).
        noise_std: Depth noise (m).
    """

    rate: PositiveFloat = 10.0
    noise_std: NonNegativeFloat = 0.02


class AhrsConfig(_Model):
    """Attitude and heading reference system (roll and pitch from gravity, compass heading).

    Attributes:
        rate: Sample rate (Hz).
        roll_pitch_noise_deg: White noise of roll and pitch (deg, std).
        heading_noise_deg: White noise of the heading (deg, std).
        heading_bias_deg: Std of a constant heading bias drawn once per run (deg), e.g.
            an uncompensated magnetic deviation.
    """

    rate: PositiveFloat = 10.0
    roll_pitch_noise_deg: NonNegativeFloat = 0.5
    heading_noise_deg: NonNegativeFloat = 2.0
    heading_bias_deg: NonNegativeFloat = 1.0


class SensorsConfig(_Model):
    """The sensor suite; every sensor has sensible defaults.

    Attributes:
        depth_camera: Stereo depth camera.
        imu: Inertial measurement unit.
        visual_odometry: Stereo visual odometry.
        pressure: Pressure depth sensor.
        ahrs: Attitude and heading reference system.
    """

    depth_camera: DepthCameraConfig = DepthCameraConfig()
    imu: ImuConfig = ImuConfig()
    visual_odometry: VisualOdometryConfig = VisualOdometryConfig()
    pressure: PressureConfig = PressureConfig()
    ahrs: AhrsConfig = AhrsConfig()


class EstimatorSensorConfig(_Model):
    """How the estimator uses one sensor.

    Attributes:
        enabled: Fuse this sensor at all.
        noise_scale: Factor on the sensor's own noise figures (above 1 trusts it less).
    """

    enabled: bool = True
    noise_scale: PositiveFloat = 1.0


class EstimatorConfig(_Model):
    """The navigation filter (EKF) settings.

    Attributes:
        pressure: Use of the pressure depth sensor.
        visual_odometry: Use of stereo visual odometry.
        ahrs: Use of the attitude and heading reference system.
        gate_probability: Chi-square probability of the Mahalanobis outlier gate.
        history_length: How far back (s) a late measurement is still fused at its time.
        use_model: Fuse the vehicle model with the commanded thrust (makes the water
            current observable).
    """

    pressure: EstimatorSensorConfig = EstimatorSensorConfig()
    visual_odometry: EstimatorSensorConfig = EstimatorSensorConfig()
    ahrs: EstimatorSensorConfig = EstimatorSensorConfig()
    gate_probability: Annotated[float, Field(gt=0, lt=1)] = 0.999
    history_length: NonNegativeFloat = 1.0
    use_model: bool = True


class SimulationConfig(_Model):
    """Integration settings.

    Attributes:
        dt: Integration step of the vehicle dynamics (s), RK4.
    """

    dt: Annotated[float, Field(gt=0, le=0.1)] = 0.01


class ScenarioConfig(_Model):
    """A structure in the water, a vehicle, a current and the sensors.

    Attributes:
        kind: Always ``"scenario"``.
        name: Short name.
        description: What the scenario is for.
        vehicle: The vehicle (given as a path to a vehicle file, loaded on load).
        seed: Seed of every random source of the scenario's sensors.
        water: The water body and seabed.
        bounds: The exploration volume (NED box); coverage counts only the structure
            surface inside it.
        initial_pose: Where the vehicle starts.
        structures: The structures in the scene.
        current: The water current.
        sensors: The sensor suite.
        estimator: How the navigation filter uses the sensors.
        simulation: Integration settings.
    """

    kind: Literal["scenario"] = "scenario"
    name: str
    description: str = ""
    vehicle: VehicleConfig
    seed: int = 0
    water: WaterConfig
    bounds: Bounds
    initial_pose: PoseConfig
    structures: list[StructureConfig] = Field(min_length=1)
    current: CurrentConfig = ConstantCurrentConfig(type="constant", velocity=(0.0, 0.0, 0.0))
    sensors: SensorsConfig = SensorsConfig()
    estimator: EstimatorConfig = EstimatorConfig()
    simulation: SimulationConfig = SimulationConfig()

    @model_validator(mode="after")
    def _start_inside(self) -> ScenarioConfig:
        if not self.bounds.contains(self.initial_pose.position):
            raise ValueError(f"initial_pose.position {list(self.initial_pose.position)} lies outside bounds")
        if self.initial_pose.position[2] >= self.water.depth:
            raise ValueError(f"initial_pose.position is at or below the seabed (water.depth {self.water.depth} m)")
        return self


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

    controller: str = "mpc"
    estimator: str = "ekf"


class FleetVehicleConfig(_Model):
    """One vehicle of a fleet.

    Attributes:
        name: Unique vehicle name (the console lists it).
        initial_pose: Where it starts (NED); must lie inside the scenario's bounds.
        vehicle: Its vehicle (a path to a vehicle file, loaded on load); None uses the
            scenario's.
    """

    name: Annotated[str, Field(min_length=1)]
    initial_pose: PoseConfig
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


AnyConfig = Union[VehicleConfig, ScenarioConfig, MissionConfig]
_MODELS: dict[str, type[_Model]] = {"vehicle": VehicleConfig, "scenario": ScenarioConfig, "mission": MissionConfig}
# Keys that identify a file's kind when it has no ``kind:`` key.
_KIND_HINTS = (("thrusters", "vehicle"), ("structures", "scenario"), ("scenario", "mission"))


def resolve_path(reference: str | Path, relative_to: Path) -> Path:
    """Resolve a path written inside a config file.

    Args:
        reference: The path as written.
        relative_to: Folder of the file it was written in.

    Returns:
        The path relative to ``relative_to`` if it exists there, else the path inside
        the shipped launch configs if that exists, else the first candidate.
    """
    reference = Path(reference).expanduser()
    if reference.is_absolute():
        return reference
    local = (relative_to / reference).resolve()
    if local.exists():
        return local
    shipped = (LAUNCH_CONFIGS_DIR / reference).resolve()
    return shipped if shipped.exists() else local


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError([f"{path}: cannot read file ({exc.strerror or exc})"]) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError([f"{path}:{where}: not valid YAML ({getattr(exc, 'problem', exc)})"]) from None
    if not isinstance(data, dict):
        raise ConfigError([f"{path}: expected a mapping of keys at the top level, got {type(data).__name__}"])
    return data


def detect_kind(data: dict[str, Any], path: Path) -> str:
    """The kind of a loaded config file (``vehicle``, ``scenario`` or ``mission``)."""
    kind = data.get("kind")
    if kind is not None:
        if kind not in _MODELS:
            raise ConfigError([f"{path}: kind: expected one of {sorted(_MODELS)}, got {kind!r}"])
        return str(kind)
    for key, hinted in _KIND_HINTS:
        if key in data:
            return hinted
    raise ConfigError([f"{path}: kind: missing, and the keys do not tell whether this is a vehicle, scenario or mission"])


def _format_location(loc: tuple[int | str, ...]) -> str:
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        elif item in {"gravity_base", "monopile", "harbour_wall", "test_tank", "quarry_face", "mesh", "constant", "depth_profile", "tidal", "gusts"} and parts:
            continue  # discriminator tags add nothing for the reader
        else:
            parts.append(("." if parts else "") + str(item))
    return "".join(parts) or "(top level)"


def _format_errors(path: Path, exc: ValidationError) -> list[str]:
    problems = []
    short_sequences: dict[tuple[int | str, ...], list[int]] = {}
    for error in exc.errors():
        loc = tuple(error["loc"])
        if error["type"] == "missing" and loc and isinstance(loc[-1], int):
            short_sequences.setdefault(loc[:-1], []).append(loc[-1])
            continue
        where = _format_location(tuple(error["loc"]))
        message = error["msg"]
        if message.startswith("Value error, "):
            message = message[len("Value error, ") :]
        if error["type"] == "extra_forbidden":
            message = "unknown key"
        elif error["type"] == "missing":
            message = "required key is missing"
        elif "input" in error and error["type"] not in {"union_tag_invalid"}:
            got = error["input"]
            if not isinstance(got, (dict, list)):
                message = f"{message}, got {got!r}"
        problems.append(f"{path}: {where}: {message}")
    for loc, missing in short_sequences.items():
        problems.append(f"{path}: {_format_location(loc)}: expected {max(missing) + 1} values, got {min(missing)}")
    return problems


def _load_nested(data: dict[str, Any], key: str, kind: str, path: Path, problems: list[str]) -> None:
    """Replace ``data[key]`` (a path or an inline mapping) by the loaded nested model."""
    value = data.get(key)
    if isinstance(value, (str, Path)):
        nested_path = resolve_path(value, path.parent)
        try:
            nested = load_config(nested_path)
        except ConfigError as exc:
            problems.extend(exc.problems)
            data.pop(key)
            return
        if nested.kind != kind:
            problems.append(f"{path}: {key}: expected a {kind} file, {nested_path} is a {nested.kind}")
            data.pop(key)
            return
        data[key] = nested


def _check_meshes(data: dict[str, Any], path: Path, problems: list[str]) -> None:
    import trimesh

    for index, structure in enumerate(data.get("structures") or []):
        if not isinstance(structure, dict) or structure.get("type") != "mesh" or "file" not in structure:
            continue
        mesh_path = resolve_path(structure["file"], path.parent)
        structure["file"] = mesh_path
        try:
            mesh = trimesh.load(mesh_path, force="mesh")
            if len(mesh.faces) == 0:
                raise ValueError("no triangles")
        except Exception as exc:  # trimesh raises many types for unreadable files
            problems.append(f"{path}: structures[{index}].file: expected a readable STL/OBJ/PLY mesh, {mesh_path} failed ({exc})")


def load_config(path: str | Path, expected_kind: str | None = None) -> AnyConfig:
    """Load and validate one launch configuration file.

    Args:
        path: The YAML file.
        expected_kind: If given, the kind the file must be.

    Returns:
        The validated model.

    Raises:
        ConfigError: listing every problem found (in this file and the files it names).
    """
    path = Path(path)
    data = _read_yaml(path)
    kind = detect_kind(data, path)
    if expected_kind is not None and kind != expected_kind:
        raise ConfigError([f"{path}: kind: expected a {expected_kind} file, got a {kind} file"])
    problems: list[str] = []
    if kind == "scenario":
        _load_nested(data, "vehicle", "vehicle", path, problems)
        _check_meshes(data, path, problems)
    elif kind == "mission":
        _load_nested(data, "scenario", "scenario", path, problems)
        operator = data.get("operator")
        if isinstance(operator, dict) and isinstance(operator.get("timeline"), str):
            timeline = resolve_path(operator["timeline"], path.parent)
            if not timeline.is_file():
                problems.append(f"{path}: operator.timeline: expected a readable timeline file, {timeline} does not exist")
            operator["timeline"] = timeline
        fleet = data.get("fleet")
        if isinstance(fleet, dict) and isinstance(fleet.get("vehicles"), list):
            for entry in fleet["vehicles"]:
                if isinstance(entry, dict):
                    _load_nested(entry, "vehicle", "vehicle", path, problems)
    try:
        model = _MODELS[kind].model_validate(data)
    except ValidationError as exc:
        problems.extend(p for p in _format_errors(path, exc) if not _is_consequence(p, data))
    if problems:
        raise ConfigError(problems)
    return model  # type: ignore[return-value]


def _is_consequence(problem: str, data: dict[str, Any]) -> bool:
    """Drop 'missing' errors for nested files whose own errors were already reported."""
    return problem.endswith("required key is missing") and any(f": {key}: " in problem for key in ("vehicle", "scenario") if key not in data)


def load_vehicle(path: str | Path) -> VehicleConfig:
    """Load a vehicle file (see :func:`load_config`)."""
    return load_config(path, "vehicle")  # type: ignore[return-value]


def load_scenario(path: str | Path) -> ScenarioConfig:
    """Load a scenario file (see :func:`load_config`)."""
    return load_config(path, "scenario")  # type: ignore[return-value]


def load_mission(path: str | Path) -> MissionConfig:
    """Load a mission file (see :func:`load_config`)."""
    return load_config(path, "mission")  # type: ignore[return-value]


def default_mission_path() -> Path:
    """The built-in default mission: autonomous inspection of the gravity-base foundation."""
    return LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_inspection.yaml"


def default_scenario_path() -> Path:
    """The built-in default scenario: a gravity-base foundation in 45 m of water."""
    return LAUNCH_CONFIGS_DIR / "scenarios" / "gravity_base.yaml"
