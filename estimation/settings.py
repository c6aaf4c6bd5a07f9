"""Settings of the navigation EKF: process noise, sensor use, gates and initial uncertainty.

They belong to the vehicle (its ``estimator:`` key): they describe how much the filter
trusts the vehicle's sensors and model, not what the sensors really do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from merrow import checks
from merrow.estimation.state import CONSIDERED, STATE_LAYOUT


@dataclass(frozen=True, kw_only=True)
class SensorSettings:
    """How one aiding sensor is used.

    Attributes:
        enabled: Fuse this sensor at all.
        components: Which measured components are used (e.g. 6 flags ``[dx, dy, dz,
            droll, dpitch, dyaw]`` for VO, 1 for pressure, 3 for the others); None uses all.
        noise_scale: Factor on the standard deviation the message reports (above 1
            trusts the sensor less).
        noise_std: Per-component standard deviation that replaces the message's own
            (sensor units); None trusts the message.
    """

    enabled: bool = True
    components: tuple[bool, ...] | None = None
    noise_scale: float = 1.0
    noise_std: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "noise_scale", "noise_std")
        checks.require(
            self.components is None or any(self.components),
            "components",
            "expected at least one component used (or null for all)",
        )


@dataclass(frozen=True, kw_only=True)
class InitialUncertainty:
    """Initial standard deviations of the state (all > 0).

    Attributes:
        position: Position (m).
        attitude: Roll, pitch, yaw (rad).
        velocity: Body velocity (m/s).
        gyro_bias: Gyro bias (rad/s).
        accel_bias: Accelerometer bias (m/s^2).
        current: NED water current ``[north, east, down]`` (m/s).
        heading_bias: Constant heading bias of the AHRS compass (rad); with the AHRS
            fused, the heading is never known better than this.
    """

    position: float = 0.05
    attitude: float = 0.02
    velocity: float = 0.05
    gyro_bias: float = 1e-3
    accel_bias: float = 2e-2
    current: tuple[float, float, float] = (0.3, 0.3, 0.05)
    heading_bias: float = math.radians(1.0)

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.length(self, "current", 3)
        checks.positive(self, "position", "attitude", "velocity", "gyro_bias", "accel_bias", "current", "heading_bias")


@dataclass(frozen=True, kw_only=True)
class EkfSettings:
    """Settings of :class:`NavigationEkf` (the vehicle file's ``estimator:`` section).

    The noise figures are the filter's tuning, not the sensors' truth: they start at
    the data-sheet values of the default IMU and AHRS and may be set apart from them.

    Attributes:
        gyro_noise_density: Gyro white noise (rad/s/sqrt(Hz)).
        accel_noise_density: Accelerometer white noise (m/s^2/sqrt(Hz)).
        gyro_bias_random_walk: Gyro bias random walk (rad/s^2/sqrt(Hz)).
        accel_bias_random_walk: Accelerometer bias random walk (m/s^3/sqrt(Hz)).
        velocity_noise_density: Extra velocity process noise for unmodelled motion
            (m/s^2/sqrt(Hz)).
        current_random_walk: Random walk of the water current (m/s/sqrt(s)).
        use_model: Fuse the vehicle-model acceleration (needs :meth:`NavigationEkf.control_input`);
            without it the current is not observable.
        model_accel_std: Error of the model-predicted acceleration (m/s^2).
        model_thrust_lag: First-order time constant (s) of the thrusters as the model
            update sees them: it predicts the acceleration from the commanded wrench
            passed through this lag (the thrusters start at rest); 0: the command acts
            at once; None: the vehicle's ``thruster_lag``.
        model_damping_uncertainty: Relative error (1 sigma) of the vehicle file's surge,
            sway and heave damping, one factor per axis on its linear and quadratic
            terms together; published and identified damping is seldom better than
            30 %. A consider state: never estimated, it widens the covariance of what
            it is confused with (the current).
        model_force_uncertainty: Constant force (1 sigma per NED axis) the model does not
            know of, as a fraction of the vehicle's weight: a ballast or trim error, a
            tether's pull. A consider state like the damping's.
        model_iterations: Linearisations of the model update (1 = plain EKF).
        model_rate: Rate of the model update (Hz), at most the IMU rate; its error is
            correlated in time, so fusing it at every IMU sample would overweight it.
        model_corrects: State blocks (names of ``STATE_LAYOUT``) the model update may
            change; the others are considered (Schmidt update) so that model error does
            not leak into the attitude or the IMU biases.
        model_corrects_without_vo: The blocks it may change once no VO update has been
            fused for ``vo_timeout``; the velocity then comes from the model.
        vo_timeout: Time (s) without a fused VO update after which
            ``model_corrects_without_vo`` applies.
        pressure: Pressure depth sensor use.
        ahrs: AHRS use (3 components ``[roll, pitch, yaw]``).
        visual_odometry: Stereo VO use (6 components ``[dx, dy, dz, droll, dpitch, dyaw]``).
        dvl: DVL use (3 components).
        position_fix: Absolute position fix use (3 components).
        gate_probability: Chi-square probability of the Mahalanobis gate, in (0, 1).
        history_length: How far back (s) a late measurement is still fused at its time.
        max_imu_gap: Longest IMU interval (s) that is integrated; longer gaps are counted,
            not integrated, and only grow the covariance.
        keyframe_tolerance: Largest mismatch (s) between a VO sample's ``t_previous`` and
            the clone's time.
        initial: Initial uncertainty.
    """

    gyro_noise_density: float = 1.7e-4
    accel_noise_density: float = 2.0e-3
    gyro_bias_random_walk: float = 2.0e-5
    accel_bias_random_walk: float = 3.0e-4
    velocity_noise_density: float = 2.0e-3
    current_random_walk: float = 2.0e-3
    use_model: bool = True
    model_accel_std: float = 0.1
    model_thrust_lag: float | None = None
    model_damping_uncertainty: float = 0.3
    model_force_uncertainty: float = 0.01
    model_iterations: int = 3
    model_rate: float = 20.0
    model_corrects: tuple[str, ...] = ("current",)
    model_corrects_without_vo: tuple[str, ...] = ("current", "velocity")
    vo_timeout: float = 1.0
    pressure: SensorSettings = field(default_factory=SensorSettings)
    ahrs: SensorSettings = field(default_factory=SensorSettings)
    visual_odometry: SensorSettings = field(default_factory=SensorSettings)
    dvl: SensorSettings = field(default_factory=SensorSettings)
    position_fix: SensorSettings = field(default_factory=SensorSettings)
    gate_probability: float = 0.999
    history_length: float = 1.0
    max_imu_gap: float = 0.25
    keyframe_tolerance: float = 1e-3
    initial: InitialUncertainty = field(default_factory=InitialUncertainty)

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.non_negative(
            self,
            "gyro_noise_density",
            "accel_noise_density",
            "gyro_bias_random_walk",
            "accel_bias_random_walk",
            "velocity_noise_density",
            "current_random_walk",
            "model_damping_uncertainty",
            "model_force_uncertainty",
        )
        checks.non_negative(self, "vo_timeout", "history_length", "keyframe_tolerance", "model_thrust_lag")
        checks.positive(self, "model_accel_std", "model_rate", "max_imu_gap")
        checks.in_range(self, "model_iterations", 1)
        checks.in_range(self, "gate_probability", 0.0, 1.0, low_open=True, high_open=True)
        for name in ("model_corrects", "model_corrects_without_vo"):
            for block in getattr(self, name):
                checks.require(
                    block in STATE_LAYOUT and block not in CONSIDERED,
                    name,
                    f"expected names from {sorted(set(STATE_LAYOUT) - set(CONSIDERED))}, got {block!r}",
                )
        for name, n in (("ahrs", 3), ("visual_odometry", 6), ("dvl", 3), ("position_fix", 3), ("pressure", 1)):
            sensor: SensorSettings = getattr(self, name)
            checks.require(
                sensor.components is None or len(sensor.components) == n,
                name,
                f"components: expected {n} flags, got {sensor.components and len(sensor.components)}",
            )
            checks.require(
                sensor.noise_std is None or len(sensor.noise_std) == n,
                name,
                f"noise_std: expected {n} values, got {sensor.noise_std and len(sensor.noise_std)}",
            )
