"""Settings of the simulated sensors: noise figures, rates, ranges and mounts.

One frozen dataclass per sensor plus :class:`SensorSuite`, the suite a scenario
carries under ``sensors:``. They live apart from the sensor models so that a consumer
of the noise figures (the navigation filter) can read them without the ray caster.
Every sensor has defaults that describe a BlueROV2-class vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from merrow import checks
from merrow.types import PoseSettings
from merrow.vision.camera import StereoCameraSettings
from merrow.vision.settings import SgbmSettings, StereoVoSettings


@dataclass(frozen=True, kw_only=True)
class CameraTiltSettings:
    """The tilt servo the camera sits on (pitch about the body's y axis).

    The mount's own pitch (``DepthCameraSettings.mount``) is where the camera rests;
    the autonomy tilts it within these limits, e.g. up before a climb (a camera looking
    down 25 degrees never sees the water above the vehicle). Limits equal to the mount's
    pitch fix the camera.

    Attributes:
        pitch_min_deg: Lowest camera pitch in the body frame (degrees, negative looks down).
        pitch_max_deg: Highest camera pitch in the body frame (degrees). The defaults
            (+-45 degrees) describe a BlueROV2-class camera tilt; on ArduSub set the mount's
            ``MNT1_PITCH_MIN`` / ``MNT1_PITCH_MAX`` to the same limits (ArduPilot's own
            defaults differ).
        rate_deg_s: Slew rate of the servo (degrees/s).
    """

    pitch_min_deg: float = -45.0
    pitch_max_deg: float = 45.0
    rate_deg_s: float = 30.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "rate_deg_s")
        checks.in_range(self, "pitch_min_deg", -90.0, 90.0)
        checks.in_range(self, "pitch_max_deg", -90.0, 90.0)
        checks.require(
            self.pitch_min_deg <= self.pitch_max_deg,
            "pitch_min_deg",
            f"expected pitch_min_deg <= pitch_max_deg, got {self.pitch_min_deg} and {self.pitch_max_deg}",
        )

    @property
    def pitch_limits(self) -> tuple[float, float]:
        """Lowest and highest camera pitch (rad)."""
        return math.radians(self.pitch_min_deg), math.radians(self.pitch_max_deg)


@dataclass(frozen=True, kw_only=True)
class DepthCameraSettings:
    """Stereo depth camera (pinhole).

    Attributes:
        rate: Frame rate (Hz).
        width: Image width (px), at least 2.
        height: Image height (px), at least 2.
        horizontal_fov_deg: Horizontal field of view (degrees), in (0, 180).
        min_range: Closest measurable depth (m).
        max_range: Farthest measurable depth (m), beyond ``min_range``.
        depth_noise_coeff: Stereo depth noise ``sigma = coeff * z^2`` (1/m).
        mount: Camera pose in the body frame, FRD (its x axis is the viewing direction),
            at rest: its pitch must lie within the tilt's limits.
        tilt: The tilt servo (None: the camera is fixed at ``mount``).
    """

    rate: float = 5.0
    width: int = 160
    height: int = 120
    horizontal_fov_deg: float = 80.0
    min_range: float = 0.3
    max_range: float = 10.0
    depth_noise_coeff: float = 0.002
    mount: PoseSettings = field(default_factory=lambda: PoseSettings(position=(0.2, 0.0, 0.0)))
    tilt: CameraTiltSettings | None = CameraTiltSettings()

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "rate", "max_range")
        if self.tilt is not None:
            pitch = self.mount.rpy_deg[1]
            checks.require(
                self.tilt.pitch_min_deg <= pitch <= self.tilt.pitch_max_deg,
                "tilt",
                f"expected the mount's pitch ({pitch} degrees) within the tilt's limits "
                f"[{self.tilt.pitch_min_deg}, {self.tilt.pitch_max_deg}]",
            )
        checks.in_range(self, "width", 2)
        checks.in_range(self, "height", 2)
        checks.in_range(self, "horizontal_fov_deg", 0.0, 180.0, low_open=True, high_open=True)
        checks.non_negative(self, "min_range", "depth_noise_coeff")
        checks.require(
            self.min_range < self.max_range,
            "min_range",
            f"expected min_range < max_range, got {self.min_range} and {self.max_range}",
        )


@dataclass(frozen=True, kw_only=True)
class ImuSettings:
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

    rate: float = 100.0
    gyro_noise_density: float = 1.7e-4
    gyro_bias_random_walk: float = 2.0e-5
    gyro_bias_initial_std: float = 1.0e-3
    accel_noise_density: float = 2.0e-3
    accel_bias_random_walk: float = 3.0e-4
    accel_bias_initial_std: float = 2.0e-2

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "rate")
        checks.non_negative(
            self,
            "gyro_noise_density",
            "gyro_bias_random_walk",
            "gyro_bias_initial_std",
            "accel_noise_density",
            "accel_bias_random_walk",
            "accel_bias_initial_std",
        )


@dataclass(frozen=True, kw_only=True)
class VisualOdometrySettings:
    """Stereo visual odometry between keyframes.

    Attributes:
        rate: Keyframe rate (Hz).
        translation_noise: Translation error std as a fraction of the distance moved
            between keyframes (plus ``translation_noise_floor``).
        translation_noise_floor: Translation error std per keyframe (m).
        rotation_noise: Rotation error std per keyframe (rad).
        min_valid_fraction: Fraction of valid depth pixels below which tracking fails, in [0, 1].
        min_distance: Mean scene depth below which tracking fails (m, too close).
        dropout_probability: Chance that a keyframe fails for no visible reason, in [0, 1].
    """

    rate: float = 5.0
    translation_noise: float = 0.005
    translation_noise_floor: float = 0.002
    rotation_noise: float = 0.002
    min_valid_fraction: float = 0.05
    min_distance: float = 0.4
    dropout_probability: float = 0.01

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "rate")
        checks.non_negative(self, "translation_noise", "translation_noise_floor", "rotation_noise", "min_distance")
        checks.in_range(self, "min_valid_fraction", 0.0, 1.0)
        checks.in_range(self, "dropout_probability", 0.0, 1.0)


@dataclass(frozen=True, kw_only=True)
class PressureSettings:
    """Pressure depth sensor.

    Attributes:
        rate: Sample rate (Hz).
        noise_std: Depth noise (m, std).
    """

    rate: float = 10.0
    noise_std: float = 0.02

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "rate")
        checks.non_negative(self, "noise_std")


@dataclass(frozen=True, kw_only=True)
class AhrsSettings:
    """Attitude and heading reference system (roll and pitch from gravity, compass heading).

    Attributes:
        rate: Sample rate (Hz).
        roll_pitch_noise_deg: White noise of roll and pitch (deg, std).
        heading_noise_deg: White noise of the heading (deg, std).
        heading_bias_deg: Std of a constant heading bias drawn once per run (deg), e.g.
            an uncompensated magnetic deviation.
    """

    rate: float = 10.0
    roll_pitch_noise_deg: float = 0.5
    heading_noise_deg: float = 2.0
    heading_bias_deg: float = 1.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "rate")
        checks.non_negative(self, "roll_pitch_noise_deg", "heading_noise_deg", "heading_bias_deg")


@dataclass(frozen=True, kw_only=True)
class DvlSettings:
    """Doppler velocity log (four Janus beams, bottom lock on the seabed).

    Attributes:
        rate: Ping rate (Hz).
        beam_angle_deg: Tilt of each beam from straight down (degrees), in (0, 60).
        min_range: Shortest slant range of a beam to the seabed that locks (m).
        max_range: Longest slant range that locks (m), beyond ``min_range``.
        noise_std: Velocity noise along each beam (m/s, std).
        noise_fraction: Extra beam noise std as a fraction of the speed.
        dropout_probability: Chance that a ping gives nothing although in range, in [0, 1].
        min_beams: Locked beams needed for a velocity (3 or 4).
    """

    rate: float = 5.0
    beam_angle_deg: float = 22.5
    min_range: float = 0.05
    max_range: float = 50.0
    noise_std: float = 0.005
    noise_fraction: float = 0.005
    dropout_probability: float = 0.02
    min_beams: int = 3

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "rate", "max_range")
        checks.in_range(self, "beam_angle_deg", 0.0, 60.0, low_open=True, high_open=True)
        checks.non_negative(self, "min_range", "noise_std", "noise_fraction")
        checks.in_range(self, "dropout_probability", 0.0, 1.0)
        checks.in_range(self, "min_beams", 3, 4)
        checks.require(
            self.min_range < self.max_range,
            "min_range",
            f"expected min_range < max_range, got {self.min_range} and {self.max_range}",
        )


# Contrast threshold of the visibility definition (2 %): c = ln(1 / 0.02) / V.
_CONTRAST_THRESHOLD = 0.02


@dataclass(frozen=True, kw_only=True)
class StereoRenderSettings:
    """How the simulated stereo camera sees the scene.

    Attributes:
        visibility: Range at which contrast falls to 2 % (m), > 0; sets the attenuation
            ``c = ln(50) / visibility``. About 10-20 m is clear coastal water, 4 m turbid.
        backscatter: Veiling-light intensity (0..1 of full scale), what open water looks like.
        max_range: Farthest surface rendered (m); beyond it the ray sees open water.
        texture_scale: Wavelength of the coarsest texture octave (m), > 0.
        texture_octaves: Number of octaves (each half the wavelength of the previous), >= 1.
        texture_persistence: Amplitude ratio between successive octaves, in (0, 1].
        spot_scale: Wavelength of the noise whose level set draws sharp-edged spots
            (marine growth, stains) over the texture (m), > 0.
        spot_cover: About the fraction of the surface the spots cover, in [0, 1].
        albedo_min: Darkest surface albedo (0..1).
        albedo_max: Brightest surface albedo (0..1), above ``albedo_min``.
        texture_seed: Seed of the texture lattice (the same seed gives the same world).
        read_noise: Standard deviation of the additive sensor noise (0..1 of full scale).
        shot_noise: Signal-dependent noise: standard deviation ``shot_noise * sqrt(I)``.
    """

    visibility: float = 12.0
    backscatter: float = 0.35
    max_range: float = 30.0
    texture_scale: float = 0.8
    texture_octaves: int = 5
    texture_persistence: float = 0.8
    spot_scale: float = 0.25
    spot_cover: float = 0.3
    albedo_min: float = 0.05
    albedo_max: float = 0.95
    texture_seed: int = 0
    read_noise: float = 0.008
    shot_noise: float = 0.01

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "visibility", "max_range", "texture_scale", "spot_scale")
        checks.in_range(self, "spot_cover", 0.0, 1.0)
        checks.in_range(self, "backscatter", 0.0, 1.0)
        checks.in_range(self, "texture_octaves", 1, 12)
        checks.in_range(self, "texture_persistence", 0.0, 1.0, low_open=True)
        checks.in_range(self, "albedo_min", 0.0, 1.0)
        checks.in_range(self, "albedo_max", 0.0, 1.0)
        checks.require(
            self.albedo_min < self.albedo_max,
            "albedo_min",
            f"expected albedo_min < albedo_max, got {self.albedo_min} and {self.albedo_max}",
        )
        checks.non_negative(self, "read_noise", "shot_noise", "texture_seed")

    @property
    def attenuation(self) -> float:
        """Beam attenuation coefficient ``c`` (1/m)."""
        return math.log(1.0 / _CONTRAST_THRESHOLD) / self.visibility


@dataclass(frozen=True, kw_only=True)
class StereoSettings:
    """The stereo camera of ``sensing: stereo``: rendered pairs through OpenCV depth and odometry.

    The stereo head is the depth camera: it shares the depth camera's field of view,
    mount, tilt servo and range (``depth_camera``), and its images are ``factor`` times
    the depth camera's size on each axis (the depth image of SGBM is reduced to the
    depth camera's size for the map, each pixel the median of its block).

    Attributes:
        rate: Pair rate (Hz), > 0: the odometry runs on every pair, the map gets a
            depth frame every ``depth_every`` pairs.
        factor: Image size over the depth camera's (320x240 on the default 160x120), >= 1.
        baseline: Distance between the two optical centres (m), > 0.
        depth_every: A depth frame every this many pairs, >= 1.
        max_depth_std: Largest depth standard deviation (m) of a pixel the map gets, > 0.
            A stereo depth's error grows with its square (``sigma = z^2 / (fx b) *
            disparity_std``), so this sets the head's range for the map
            (:meth:`map_range`): about 6.3 m for the defaults (a 25 cm baseline,
            320x240 over 80 degrees). Farther pixels become
            "nothing up to that range" when even their depth minus three sigma lies
            beyond it, else they carry no information.
        render: How the simulator draws the pairs (texture, backscatter, noise); its
            ``visibility`` is replaced by the water's when the scenario gives one.
        sgbm: The stereo matcher.
        odometry: The visual odometry.
    """

    rate: float = 5.0
    factor: int = 2
    baseline: float = 0.25
    depth_every: int = 1
    max_depth_std: float = 0.25
    render: StereoRenderSettings = field(default_factory=StereoRenderSettings)
    sgbm: SgbmSettings = field(default_factory=SgbmSettings)
    odometry: StereoVoSettings = field(default_factory=StereoVoSettings)

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "rate", "baseline", "max_depth_std")
        checks.in_range(self, "factor", 1, 8)
        checks.in_range(self, "depth_every", 1)

    def camera(self, depth_camera: DepthCameraSettings) -> StereoCameraSettings:
        """The stereo head on ``depth_camera``: its field of view and mount, ``factor`` times its size."""
        return StereoCameraSettings(
            width=depth_camera.width * self.factor,
            height=depth_camera.height * self.factor,
            horizontal_fov_deg=depth_camera.horizontal_fov_deg,
            baseline=self.baseline,
            mount=depth_camera.mount,
        )

    def depth_std_per_z2(self, depth_camera: DepthCameraSettings) -> float:
        """``sigma(z) / z^2`` (1/m) of a matched depth: ``disparity_std / (fx * baseline)``."""
        return self.sgbm.disparity_std / self.camera(depth_camera).focal_baseline

    def map_range(self, depth_camera: DepthCameraSettings) -> float:
        """The farthest depth (m) whose standard deviation is within ``max_depth_std``."""
        return math.sqrt(self.max_depth_std / self.depth_std_per_z2(depth_camera))


@dataclass(frozen=True, kw_only=True)
class SensorSuite:
    """The sensor suite; every sensor has defaults.

    Attributes:
        depth_camera: Stereo depth camera.
        imu: Inertial measurement unit.
        visual_odometry: Stereo visual odometry.
        pressure: Pressure depth sensor.
        ahrs: Attitude and heading reference system.
        dvl: Doppler velocity log; None for none.
        sensing: Where the map's depth and the odometry come from: ``ideal`` (the depth
            camera's ray cast and the simulated odometry: fast, for studies) or
            ``stereo`` (rendered stereo pairs through OpenCV: SGBM depth and stereo
            visual odometry, :mod:`merrow.vision`, as on a vehicle).
        stereo: The stereo camera of ``sensing: stereo``.
    """

    depth_camera: DepthCameraSettings = field(default_factory=DepthCameraSettings)
    imu: ImuSettings = field(default_factory=ImuSettings)
    visual_odometry: VisualOdometrySettings = field(default_factory=VisualOdometrySettings)
    pressure: PressureSettings = field(default_factory=PressureSettings)
    ahrs: AhrsSettings = field(default_factory=AhrsSettings)
    dvl: DvlSettings | None = None
    sensing: Literal["ideal", "stereo"] = "ideal"
    stereo: StereoSettings = field(default_factory=StereoSettings)

    def __post_init__(self) -> None:
        checks.one_of(self, "sensing", ["ideal", "stereo"])

    @property
    def depth_range(self) -> float:
        """The farthest depth (m) the map gets.

        The depth camera's ``max_range``; with ``sensing: stereo`` the stereo head's
        :meth:`StereoSettings.map_range` where that is shorter.
        """
        camera = self.depth_camera
        if self.sensing == "stereo":
            return min(camera.max_range, self.stereo.map_range(camera))
        return camera.max_range
