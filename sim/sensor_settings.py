"""Settings of the simulated sensors: noise figures, rates, ranges and mounts.

One frozen dataclass per sensor plus :class:`SensorSuite`, the suite a scenario
carries under ``sensors:``. They live apart from the sensor models so that a consumer
of the noise figures (the navigation filter) can read them without the ray caster.
Every sensor has defaults that describe a BlueROV2-class vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from merrow import checks
from merrow.types import PoseSettings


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
    """

    depth_camera: DepthCameraSettings = field(default_factory=DepthCameraSettings)
    imu: ImuSettings = field(default_factory=ImuSettings)
    visual_odometry: VisualOdometrySettings = field(default_factory=VisualOdometrySettings)
    pressure: PressureSettings = field(default_factory=PressureSettings)
    ahrs: AhrsSettings = field(default_factory=AhrsSettings)
    dvl: DvlSettings | None = None
