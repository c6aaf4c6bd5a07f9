"""Settings of the ArduSub adapter (:class:`merrow.vehicle.ardusub.ArduSubVehicle`) and ArduSub's names."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Literal

# ArduSub speaks MAVLink 2, and ODOMETRY (id 331) exists only there.
os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from merrow import checks  # noqa: E402
from merrow.vehicle import mavlink_conversions as conv  # noqa: E402

__all__ = ["EXTERNAL_NAVIGATION_PARAMETERS", "MODES", "ArduSubSettings", "ImuMessage", "PressureMessage"]

MODES: dict[str, int] = {
    "STABILIZE": 0,
    "ACRO": 1,
    "ALT_HOLD": 2,
    "AUTO": 3,
    "GUIDED": 4,
    "CIRCLE": 7,
    "SURFACE": 9,
    "POSHOLD": 16,
    "MANUAL": 19,
    "MOTOR_DETECT": 20,
    "SURFTRAK": 21,
}
"""ArduSub's flight modes by name and ``custom_mode`` number."""


EXTERNAL_NAVIGATION_PARAMETERS: tuple[tuple[str, float], ...] = (
    ("GPS1_TYPE", 0),  # no GPS (reboot needed)
    ("VISO_TYPE", 1),  # visual odometry over MAVLink (reboot needed)
    ("EK3_SRC1_POSXY", 6),  # 6 = ExternalNav
    ("EK3_SRC1_VELXY", 6),
    ("EK3_SRC1_POSZ", 6),
    ("EK3_SRC1_VELZ", 6),
    ("EK3_SRC1_YAW", 6),
)
"""ArduSub parameters that make EKF3 take merrow's estimate as its navigation source.

``GPS1_TYPE`` and ``VISO_TYPE`` take effect after a reboot
(:meth:`~merrow.vehicle.ardusub.ArduSubVehicle.reboot`). Without GPS, EKF3 also needs an origin
(:meth:`~merrow.vehicle.ardusub.ArduSubVehicle.set_origin`).
"""

MANUAL_WRENCH_PARAMETERS: tuple[tuple[str, float], ...] = (
    ("JS_GAIN_DEFAULT", 1.0),
    ("JS_GAIN_MAX", 1.0),
)
"""ArduSub parameters for the ``manual`` command path: joystick gain 1, so a normalised
``MANUAL_CONTROL`` wrench is the thrust fraction (ArduSub scales pilot input by its gain)."""

_PRESSURE_IDS = {"SCALED_PRESSURE": 29, "SCALED_PRESSURE2": 137, "SCALED_PRESSURE3": 143}
_IMU_IDS = {"SCALED_IMU": 26, "RAW_IMU": 27, "SCALED_IMU2": 116, "SCALED_IMU3": 129}

ImuMessage = Literal["SCALED_IMU", "RAW_IMU", "SCALED_IMU2", "SCALED_IMU3"]
PressureMessage = Literal["SCALED_PRESSURE", "SCALED_PRESSURE2", "SCALED_PRESSURE3"]


@dataclass(frozen=True)
class ArduSubSettings:
    """How merrow talks to ArduSub.

    Attributes:
        connection: pymavlink connection string (``tcp:127.0.0.1:5760``,
            ``udpin:0.0.0.0:14550``, ``/dev/ttyACM0``).
        baud: Serial baud rate (only for a serial device).
        system_id: merrow's own MAVLink system id (255 is a GCS, which ArduSub's
            GCS failsafe watches).
        component_id: merrow's MAVLink component id (191 = onboard computer).
        target_system: ArduSub's system id.
        command_path: ``guided`` (setpoints as position targets in GUIDED) or
            ``manual`` (wrenches as MANUAL_CONTROL).
        imu_message: Which IMU stream becomes :class:`~merrow.types.ImuSample`.
        pressure_message: Which pressure stream is the depth sensor (the BlueROV2's
            external Bar30 is ``SCALED_PRESSURE2``).
        imu_rate_hz: Requested rate of the IMU stream (Hz).
        attitude_rate_hz: Requested rate of ``ATTITUDE`` (Hz).
        pressure_rate_hz: Requested rate of the pressure stream (Hz).
        local_position_rate_hz: Requested rate of ``LOCAL_POSITION_NED`` (Hz, 0 = leave).
        status_rate_hz: Requested rate of ``SYS_STATUS`` (Hz).
        extra_message_rates: Further ``(message name, Hz)`` streams to request.
        water_density: Water density for depth from pressure (kg/m^3).
        surface_pressure_hpa: Absolute pressure at the surface (hPa).
        depth_variance: Variance of a depth reading (m^2).
        attitude_variance: Variance of each ``ATTITUDE`` angle (rad^2).
        heartbeat_rate_hz: Rate of merrow's own HEARTBEAT (Hz).
        heartbeat_timeout_s: ArduSub's heartbeat missing this long means the link is lost (s).
        command_timeout_s: How long arming, mode changes and parameter writes wait for
            their confirmation (s).
        reconnect_interval_s: Time between attempts to reopen a closed TCP link (s).
        timesync_interval_s: Time between ``TIMESYNC`` requests (s).
        navigation_message: ``vision`` (VISION_POSITION_ESTIMATE + VISION_SPEED_ESTIMATE)
            or ``odometry`` (ODOMETRY) for :meth:`~merrow.vehicle.ardusub.ArduSubVehicle.send_navigation`.
        navigation_position_variance: Position variance sent when the estimate has no
            covariance (m^2).
        navigation_velocity_variance: Velocity variance sent with the estimate ((m/s)^2).
        navigation_attitude_variance: Attitude variance sent with the estimate (rad^2).
        target_acceleration: Let the position target's acceleration be used
            (ArduSub 4.7 drops such targets; keep False for ArduSub).
        wrench_limits: Wrench of full stick per axis for the ``manual`` path.
        parameters: ArduSub parameters ``(name, value)`` written on every connect.
    """

    connection: str = "udpin:0.0.0.0:14550"
    baud: int = 115200
    system_id: int = 255
    component_id: int = 191
    target_system: int = 1
    command_path: Literal["guided", "manual"] = "guided"
    imu_message: ImuMessage = "SCALED_IMU"
    pressure_message: PressureMessage = "SCALED_PRESSURE2"
    imu_rate_hz: float = 50.0
    attitude_rate_hz: float = 20.0
    pressure_rate_hz: float = 10.0
    local_position_rate_hz: float = 10.0
    status_rate_hz: float = 2.0
    extra_message_rates: tuple[tuple[str, float], ...] = ()
    water_density: float = 1025.0
    surface_pressure_hpa: float = 1013.25
    depth_variance: float = 1e-4
    attitude_variance: float = 1e-4
    heartbeat_rate_hz: float = 1.0
    heartbeat_timeout_s: float = 3.0
    command_timeout_s: float = 5.0
    reconnect_interval_s: float = 1.0
    timesync_interval_s: float = 1.0
    navigation_message: Literal["vision", "odometry"] = "vision"
    navigation_position_variance: float = 0.01
    navigation_velocity_variance: float = 0.01
    navigation_attitude_variance: float = 1e-3
    target_acceleration: bool = False
    wrench_limits: conv.WrenchLimits = field(default_factory=conv.WrenchLimits)
    parameters: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.require(bool(self.connection.strip()), "connection", "expected a pymavlink connection string")
        for name in ("system_id", "component_id", "target_system"):
            checks.in_range(self, name, 1, 255)
        checks.one_of(self, "command_path", ("guided", "manual"))
        checks.one_of(self, "imu_message", tuple(_IMU_IDS))
        checks.one_of(self, "pressure_message", tuple(_PRESSURE_IDS))
        checks.one_of(self, "navigation_message", ("vision", "odometry"))
        checks.positive(
            self,
            "baud",
            "water_density",
            "surface_pressure_hpa",
            "depth_variance",
            "attitude_variance",
            "heartbeat_rate_hz",
            "heartbeat_timeout_s",
            "command_timeout_s",
            "reconnect_interval_s",
            "timesync_interval_s",
            "navigation_position_variance",
            "navigation_velocity_variance",
            "navigation_attitude_variance",
        )
        checks.non_negative(
            self, "imu_rate_hz", "attitude_rate_hz", "pressure_rate_hz", "local_position_rate_hz", "status_rate_hz"
        )
        for name, rate in self.extra_message_rates:
            checks.require(hasattr(mav, f"MAVLINK_MSG_ID_{name}"), "extra_message_rates", f"unknown message {name!r}")
            checks.require(rate >= 0, "extra_message_rates", f"expected a rate >= 0 for {name}, got {rate}")
        for name, _ in self.parameters:
            checks.require(0 < len(name) <= 16, "parameters", f"expected a parameter name of 1-16 characters: {name!r}")

    def message_rates(self) -> dict[str, float]:
        """Every stream to request, by message name (Hz)."""
        rates = {
            self.imu_message: self.imu_rate_hz,
            "ATTITUDE": self.attitude_rate_hz,
            self.pressure_message: self.pressure_rate_hz,
            "SYS_STATUS": self.status_rate_hz,
        }
        if self.local_position_rate_hz > 0:
            rates["LOCAL_POSITION_NED"] = self.local_position_rate_hz
        rates.update(dict(self.extra_message_rates))
        return rates
