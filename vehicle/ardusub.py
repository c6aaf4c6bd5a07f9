"""ArduSub over MAVLink (pymavlink) as a :class:`merrow.vehicle.interface.VehicleInterface`.

One link, used from the runtime's thread only: :meth:`ArduSubVehicle.poll` reads every
waiting message, converts the sensor streams to merrow's messages, sends the 1 Hz
heartbeat and the ``TIMESYNC`` requests, and reconnects a lost TCP link. Heartbeats
deliberately come from ``poll`` and not from a thread of their own: a runtime that
hangs stops them, and ArduSub's GCS failsafe (``FS_GCS_ENABLE``) then acts as it would
for a lost tether.

Time: every message the autopilot stamps (``time_boot_ms``, ``time_usec`` since boot)
is mapped to the runtime clock by :class:`~merrow.vehicle.mavlink_conversions.ClockSync`
fitted to ``TIMESYNC`` round trips (ArduPilot answers a ``TIMESYNC`` with ``tc1`` = its
boot time in ns); before the first answer, a message is taken as measured on arrival.

Command paths (``command_path`` of :class:`~merrow.vehicle.ardusub_settings.ArduSubSettings`):

* ``guided``: a :class:`SetpointCommand` becomes ``SET_POSITION_TARGET_LOCAL_NED`` in
  ``LOCAL_NED`` with position, velocity, yaw and yaw rate (and the acceleration fields
  filled). ArduSub 4.7's handler uses a target only when its acceleration is ignored, so
  the default type mask ignores it (``target_acceleration`` turns it on for autopilots
  that take it). GUIDED needs a position in ArduSub's EKF3: give the runtime's estimate
  with :meth:`ArduSubVehicle.send_navigation` at >= 10 Hz (``VISION_POSITION_ESTIMATE``
  + ``VISION_SPEED_ESTIMATE``, or ``ODOMETRY``), with ArduSub's parameters set for it
  (:data:`~merrow.vehicle.ardusub_settings.EXTERNAL_NAVIGATION_PARAMETERS`).
* ``manual``: a :class:`WrenchCommand` becomes ``MANUAL_CONTROL`` normalised by
  :class:`~merrow.vehicle.mavlink_conversions.WrenchLimits` (x surge, y sway, z heave
  with 500 neutral and up positive, r yaw), for MANUAL mode, where ArduSub maps the
  sticks to thrust directly. ArduSub scales pilot input by its joystick gain: set
  :data:`~merrow.vehicle.ardusub_settings.MANUAL_WRENCH_PARAMETERS` so the normalised
  wrench is the thrust fraction (settings ``parameters`` are written unchecked: a wrong
  name is ignored).
"""

from __future__ import annotations

import math
import os
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

# ArduSub speaks MAVLink 2, and ODOMETRY (id 331) exists only there.
os.environ.setdefault("MAVLINK20", "1")
import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from merrow import checks  # noqa: E402
from merrow.types import VehicleState  # noqa: E402
from merrow.vehicle import mavlink_conversions as conv  # noqa: E402
from merrow.vehicle.ardusub_settings import MODES, ArduSubSettings  # noqa: E402
from merrow.vehicle.interface import (  # noqa: E402
    CameraPitchCommand,
    SensorMessage,
    SetpointCommand,
    VehicleCommand,
    VehicleStatus,
    WrenchCommand,
)

__all__ = ["ArduSubVehicle"]


_MODE_NAMES = {number: name for name, number in MODES.items()}
_AUTOPILOT_COMPONENT = mav.MAV_COMP_ID_AUTOPILOT1
_WATER_SENSOR = 0x20000000  # MAV_SYS_STATUS_SENSOR bit ArduSub uses for its leak detector


Listener = Callable[[float, Any], None]


class ArduSubVehicle:
    """ArduSub behind the :class:`~merrow.vehicle.interface.VehicleInterface` protocol.

    Args:
        settings: The link and conversion settings.
        clock: The runtime's monotonic clock (s); every ``now`` given to the methods
            is on it, and so are the times of the messages out of :meth:`poll`.
    """

    def __init__(self, settings: ArduSubSettings, clock: Callable[[], float] = time.monotonic) -> None:
        self.settings = settings
        self._clock = clock
        self._conn: Any = None
        self._closed = False
        self._socket_down = False
        self._last_connect_attempt = -math.inf
        self._sync = conv.ClockSync()
        self._pending: list[SensorMessage] = []
        self._listeners: list[Listener] = []
        self._latest: dict[str, tuple[float, Any]] = {}
        self.counts: Counter[str] = Counter()
        """Messages received from the autopilot, by type."""
        self.statustexts: list[tuple[float, str]] = []
        """Every STATUSTEXT with its arrival time (runtime clock)."""
        self._acks: dict[int, int] = {}
        self._params: dict[str, float] = {}
        self._timesync_sent: dict[int, float] = {}
        self._last_heartbeat_in = -math.inf
        self._last_heartbeat_out = -math.inf
        self._last_timesync = -math.inf
        self._rebooting_from: float | None = None
        self._boot_time = 0.0
        self._armed = False
        self._custom_mode: int | None = None
        self._failsafe: str | None = None
        self._battery: float | None = None
        self._leak = False
        self._open()

    def _open(self) -> None:
        self._last_connect_attempt = self._clock()
        s = self.settings
        kwargs: dict[str, Any] = {"source_system": s.system_id, "source_component": s.component_id}
        if s.connection.startswith("tcp:"):
            kwargs["retries"] = 0
        else:
            kwargs["baud"] = s.baud
        conn = mavutil.mavlink_connection(s.connection, **kwargs)
        # pymavlink prints on a TCP EOF and retries for ever; the adapter reconnects itself.
        conn.handle_eof = self._on_socket_down
        conn.handle_disconnect = self._on_socket_down
        self._conn = conn
        self._socket_down = False
        self._last_heartbeat_in = -math.inf
        self._rebooting_from = None  # a new TCP connection reaches the autopilot as it is now
        self._sync.reset()

    def _on_socket_down(self) -> None:
        self._socket_down = True
        raise ConnectionError("MAVLink TCP link closed by the autopilot")

    # ---- connection ----------------------------------------------------------------

    def wait_connected(self, timeout: float = 30.0) -> bool:
        """Poll until ArduSub's heartbeat arrives (and the streams are requested); False on timeout."""
        end = self._clock() + timeout
        while self._clock() < end:
            self._pump(self._clock())
            if self._link_up(self._clock()):
                return True
            time.sleep(0.01)
        return False

    def _link_up(self, now: float) -> bool:
        return now - self._last_heartbeat_in <= self.settings.heartbeat_timeout_s

    def _on_link_up(self) -> None:
        """(Re)request the streams and write the parameters: both are lost when ArduSub reboots."""
        for name, rate in self.settings.message_rates().items():
            self.request_message_rate(name, rate)
        for name, value in self.settings.parameters:
            self._send_param(name, value)

    def request_message_rate(self, name: str, rate_hz: float) -> None:
        """Ask for message ``name`` at ``rate_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL; 0 stops it)."""
        interval = -1.0 if rate_hz == 0 else 1e6 / rate_hz
        self._command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, getattr(mav, f"MAVLINK_MSG_ID_{name}"), interval)

    def _command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self._acks.pop(command, None)
        self._write(mav.MAVLink_command_long_message(self.settings.target_system, _AUTOPILOT_COMPONENT, command, 0, *p))

    def _write(self, msg: Any) -> None:
        if self._conn is None or self._socket_down:
            return
        try:
            self._conn.mav.send(msg)
        except (ConnectionError, OSError):
            self._socket_down = True

    # ---- reading -------------------------------------------------------------------

    def add_listener(self, listener: Listener) -> None:
        """Call ``listener(arrival_time, message)`` for every message from the autopilot."""
        self._listeners.append(listener)

    def latest(self, name: str) -> tuple[float, Any] | None:
        """The last message of type ``name`` with its arrival time, or None."""
        return self._latest.get(name)

    def remote_to_local(self, remote_s: float) -> float:
        """The runtime time of an autopilot boot time (s)."""
        return self._sync.to_local(remote_s)

    def _pump(self, now: float) -> None:
        if self._closed:
            return
        if self._socket_down:
            if now - self._last_connect_attempt >= self.settings.reconnect_interval_s:
                try:
                    self._open()
                except OSError:
                    self._last_connect_attempt = now
            if self._socket_down:
                return
        for _ in range(10000):
            try:
                msg = self._conn.recv_msg()
            except (ConnectionError, OSError):
                self._socket_down = True
                break
            if msg is None:
                break
            self._handle(self._clock(), msg)
        self._send_periodic(now)

    def _send_periodic(self, now: float) -> None:
        s = self.settings
        if now - self._last_heartbeat_out >= 1.0 / s.heartbeat_rate_hz:
            self._last_heartbeat_out = now
            heartbeat = mav.MAVLink_heartbeat_message(
                mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3
            )
            self._write(heartbeat)
        if now - self._last_timesync >= s.timesync_interval_s and self._link_up(now):
            self._last_timesync = now
            ts1 = time.monotonic_ns()
            self._timesync_sent = {k: v for k, v in self._timesync_sent.items() if now - v < 5.0}
            self._timesync_sent[ts1] = self._clock()
            self._write(mav.MAVLink_timesync_message(0, ts1))

    def _local_time(self, arrival: float, remote_s: float) -> float:
        self._sync.observe(arrival, remote_s)
        return self._sync.to_local(remote_s)

    def _handle(self, arrival: float, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA" or msg.get_srcSystem() != self.settings.target_system:
            return
        boot = getattr(msg, "time_boot_ms", None)
        if boot is not None and msg.get_srcComponent() == _AUTOPILOT_COMPONENT:
            self._boot_time = boot * 1e-3
            if self._rebooting_from is not None and self._boot_time + 1.0 < self._rebooting_from:
                self._rebooting_from = None  # the boot clock started again
        if kind == "HEARTBEAT":
            if msg.get_srcComponent() != _AUTOPILOT_COMPONENT or self._rebooting_from is not None:
                return
            was_up = self._link_up(arrival)
            self._last_heartbeat_in = arrival
            self._armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            self._custom_mode = int(msg.custom_mode)
            if not was_up:
                self._on_link_up()
        self.counts[kind] += 1
        self._latest[kind] = (arrival, msg)
        for listener in self._listeners:
            listener(arrival, msg)
        s = self.settings
        if kind == s.imu_message:
            remote = msg.time_usec * 1e-6 if kind == "RAW_IMU" else msg.time_boot_ms * 1e-3
            self._pending.append(conv.imu_from_message(self._local_time(arrival, remote), msg))
        elif kind == "ATTITUDE":
            t = self._local_time(arrival, msg.time_boot_ms * 1e-3)
            self._pending.append(conv.attitude_from_message(t, msg, s.attitude_variance))
        elif kind == s.pressure_message:
            t = self._local_time(arrival, msg.time_boot_ms * 1e-3)
            self._pending.append(
                conv.pressure_depth_from_message(t, msg, s.surface_pressure_hpa, s.water_density, s.depth_variance)
            )
        elif kind == "COMMAND_ACK":
            self._acks[int(msg.command)] = int(msg.result)
        elif kind == "PARAM_VALUE":
            self._params[str(msg.param_id)] = float(msg.param_value)
        elif kind == "TIMESYNC":
            self._handle_timesync(arrival, msg)
        elif kind == "STATUSTEXT":
            self._handle_text(arrival, str(msg.text))
        elif kind == "SYS_STATUS":
            self._battery = None if msg.voltage_battery == 0xFFFF else msg.voltage_battery * 1e-3
            enabled = msg.onboard_control_sensors_enabled & _WATER_SENSOR
            self._leak = self._leak or bool(enabled and not msg.onboard_control_sensors_health & _WATER_SENSOR)

    def _handle_timesync(self, arrival: float, msg: Any) -> None:
        if msg.tc1 == 0:  # the autopilot asks for our time
            self._write(mav.MAVLink_timesync_message(time.monotonic_ns(), msg.ts1))
            return
        sent = self._timesync_sent.pop(int(msg.ts1), None)
        if sent is not None:
            self._sync.add_round_trip(sent, arrival, msg.tc1 * 1e-9)

    def _handle_text(self, arrival: float, text: str) -> None:
        self.statustexts.append((arrival, text))
        lower = text.lower()
        if "leak" in lower:
            self._leak = True
        if "failsafe" in lower or "lost" in lower:
            self._failsafe = None if ("clear" in lower or "resolved" in lower) else text
        elif "cleared" in lower and self._failsafe is not None:
            self._failsafe = None

    # ---- VehicleInterface ----------------------------------------------------------

    def poll(self, now: float) -> list[SensorMessage]:
        """Sensor messages that arrived since the last call, oldest first (runtime clock)."""
        self._pump(now)
        out, self._pending = self._pending, []
        out.sort(key=lambda m: m.t)
        return out

    def send(self, command: VehicleCommand) -> None:
        """A setpoint as a GUIDED position target, or a wrench as MANUAL_CONTROL (per ``command_path``).

        A camera pitch goes to ArduSub's mount (``MNT1_*``) as MAV_CMD_DO_MOUNT_CONTROL.
        """
        s = self.settings
        if isinstance(command, SetpointCommand):
            checks.require(s.command_path == "guided", "command", "a setpoint needs command_path 'guided'")
            mask = (
                conv.TYPE_MASK_POSITION_VELOCITY_ACCELERATION
                if s.target_acceleration
                else conv.TYPE_MASK_POSITION_VELOCITY
            )
            boot_ms = round(self._sync.to_remote(command.t) * 1e3) if self._sync.synchronised else 0
            self._write(
                conv.position_target_message(command.reference, boot_ms, s.target_system, _AUTOPILOT_COMPONENT, mask)
            )
        elif isinstance(command, WrenchCommand):
            checks.require(s.command_path == "manual", "command", "a wrench needs command_path 'manual'")
            self._write(conv.manual_control_message(command.wrench, s.wrench_limits, s.target_system))
        elif isinstance(command, CameraPitchCommand):
            # under MAVLink targeting: pitch, roll, yaw in degrees
            targeting = mav.MAV_MOUNT_MODE_MAVLINK_TARGETING
            self._command(mav.MAV_CMD_DO_MOUNT_CONTROL, math.degrees(command.pitch), 0, 0, 0, 0, 0, targeting)
        else:
            raise TypeError(f"command: expected a VehicleCommand, got {type(command).__name__}")

    def send_navigation(self, state: VehicleState) -> None:
        """Give ArduSub's EKF3 merrow's estimate as external navigation (``state.t`` on the runtime clock)."""
        s = self.settings
        if state.position_covariance is None:
            state = VehicleState(
                t=state.t,
                eta=state.eta,
                nu=state.nu,
                current_ned=state.current_ned,
                position_covariance=np.eye(3) * s.navigation_position_variance,
            )
        stamp = self._sync.to_remote(state.t) if self._sync.synchronised else state.t
        usec = max(0, round(stamp * 1e6))
        if s.navigation_message == "odometry":
            self._write(
                conv.odometry_message(state, usec, s.navigation_attitude_variance, s.navigation_velocity_variance)
            )
        else:
            self._write(conv.vision_position_message(state, usec, s.navigation_attitude_variance))
            self._write(conv.vision_speed_message(state, usec, s.navigation_velocity_variance))

    def _wait(self, done: Callable[[], bool]) -> bool:
        end = self._clock() + self.settings.command_timeout_s
        while True:
            self._pump(self._clock())
            if done():
                return True
            if self._clock() >= end:
                return False
            time.sleep(0.01)

    def _command_and_wait(self, command: int, confirmed: Callable[[], bool], *params: float) -> bool:
        self._command(command, *params)
        if not self._wait(lambda: command in self._acks):
            return False
        if self._acks[command] != mav.MAV_RESULT_ACCEPTED:
            return False
        return self._wait(confirmed)

    def arm(self, armed: bool) -> bool:
        """Arm or disarm (MAV_CMD_COMPONENT_ARM_DISARM); True once the ACK and the heartbeat confirm it."""
        return self._command_and_wait(
            mav.MAV_CMD_COMPONENT_ARM_DISARM, lambda: self._armed == armed, 1.0 if armed else 0.0
        )

    def set_mode(self, mode: str) -> bool:
        """Change the flight mode by name (``MODES``); True once the ACK and the heartbeat confirm it."""
        checks.require(mode in MODES, "mode", f"expected one of {sorted(MODES)}, got {mode!r}")
        number = MODES[mode]
        return self._command_and_wait(
            mav.MAV_CMD_DO_SET_MODE,
            lambda: self._custom_mode == number,
            float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            float(number),
        )

    def last_ack(self, command: int) -> int | None:
        """The MAV_RESULT of the last COMMAND_ACK for ``command``, or None."""
        return self._acks.get(command)

    def status(self, now: float) -> VehicleStatus:
        """Link, arming, mode and the failsafes ArduSub reports."""
        if self._closed:
            link = "closed"
        else:
            self._pump(now)
            link = "connected" if self._link_up(now) else "lost"
        mode = _MODE_NAMES.get(self._custom_mode, f"MODE_{self._custom_mode}") if self._custom_mode is not None else ""
        return VehicleStatus(
            t=now,
            link=link,  # type: ignore[arg-type]
            armed=self._armed,
            mode=mode,
            failsafe=self._failsafe,
            battery_voltage=self._battery,
            leak=self._leak,
        )

    def close(self) -> None:
        """Close the link; ArduSub's own GCS failsafe takes over when heartbeats stop."""
        if self._conn is not None and not self._closed:
            try:
                self._conn.close()
            except OSError:
                pass
        self._closed = True

    # ---- parameters, origin, reboot --------------------------------------------------

    def _send_param(self, name: str, value: float) -> None:
        self._params.pop(name, None)
        self._write(
            mav.MAVLink_param_set_message(
                self.settings.target_system,
                _AUTOPILOT_COMPONENT,
                name.encode(),
                float(value),
                mav.MAV_PARAM_TYPE_REAL32,
            )
        )

    def set_parameter(self, name: str, value: float) -> bool:
        """Write an ArduSub parameter; True once ArduSub echoes the new value."""
        self._send_param(name, value)
        return self._wait(lambda: name in self._params and math.isclose(self._params[name], value, abs_tol=1e-6))

    def get_parameter(self, name: str) -> float | None:
        """Read an ArduSub parameter (None when it does not answer in time)."""
        self._params.pop(name, None)
        self._write(
            mav.MAVLink_param_request_read_message(self.settings.target_system, _AUTOPILOT_COMPONENT, name.encode(), -1)
        )
        return self._params[name] if self._wait(lambda: name in self._params) else None

    def set_origin(self, latitude_deg: float, longitude_deg: float, altitude_m: float) -> None:
        """Set EKF3's origin (SET_GPS_GLOBAL_ORIGIN), needed for GUIDED without GPS."""
        self._write(
            mav.MAVLink_set_gps_global_origin_message(
                self.settings.target_system,
                round(latitude_deg * 1e7),
                round(longitude_deg * 1e7),
                round(altitude_m * 1e3),
                0,
            )
        )

    def reboot(self) -> bool:
        """Reboot the autopilot (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN); True when it accepted.

        The link counts as up again once a heartbeat arrives over a reopened TCP link or
        after the autopilot's boot clock restarted (:meth:`wait_connected`).
        """
        self._command(mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0)
        ok = self._wait(lambda: mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN in self._acks)
        # Heartbeats still buffered from before the reboot must not count as the link being back.
        self._rebooting_from = self._boot_time
        self._last_heartbeat_in = -math.inf
        return ok and self._acks[mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN] == mav.MAV_RESULT_ACCEPTED
