"""The scenario file (``kind: scenario``): water, bounds, structures, current and sensors."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import (
    Field,
    model_validator,
)

from merrow.config._base import NonNegativeFloat, PositiveFloat, Vec3, _Model
from merrow.config.vehicle import VehicleConfig
from merrow.types import Bounds, PoseSettings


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
    pose: PoseSettings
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
    mount: PoseSettings = PoseSettings(position=(0.2, 0.0, 0.0))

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
    initial_pose: PoseSettings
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


