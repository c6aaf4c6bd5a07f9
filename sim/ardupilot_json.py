"""merrow's simulated vehicle as ArduPilot SITL's ``JSON`` external physics.

SITL started with ``--model JSON:127.0.0.1`` sends, every physics frame, one UDP
datagram to port ``9002 + 10 * instance``: little-endian ``uint16 magic`` (18458 for 16
channels, 29569 for 32), ``uint16 frame_rate`` (Hz), ``uint32 frame_count`` and the
servo outputs ``uint16 pwm[16 or 32]`` (us). It then waits (lock-step) for one JSON
line back, to the address the datagram came from, with the state after the frame:

* ``timestamp``: physics time (s), absolute; SITL's clock advances by its increments,
  and SITL adopts the increment as its frame time;
* ``imu.gyro``: body rates (rad/s, FRD) and ``imu.accel_body``: specific force (m/s^2,
  FRD; level at rest ``[0, 0, -9.81]``);
* ``position`` and ``velocity``: NED (m, m/s) relative to SITL's home;
* ``attitude``: roll, pitch, yaw (rad, ZYX Euler angles of the body in NED).

SITL's parser wants each value right after ``"key":``, so the JSON is written without
spaces. merrow's world frame is NED with the water surface at z = 0, so the world
frame is SITL's local frame directly (SITL's home at the surface above the origin).

Servo outputs become thruster forces through ArduSub's motor layout: each ArduSub
motor's factors (roll, pitch, yaw, throttle, forward, lateral) say which way a positive
output pushes the vehicle; :func:`motor_map` finds the thruster of merrow's vehicle
model that pushes that way and the sign between the two, so the geometry is checked
rather than assumed. An output ``u = (pwm - trim) / (max - trim)`` (``/ (trim - min)``
below trim) in [-1, 1] is that fraction of the thruster's forward or reverse limit, a
linear thrust curve (ArduSub's own ``calc_thrust_to_pwm`` is the inverse of it).

:class:`JsonPhysics` steps a :class:`merrow.sim.sim_vehicle.SimVehicle` (the plant with
currents, structures, contact and coverage, and the sensors ArduSub does not have:
visual odometry and the depth camera) by one integration step per frame.
"""

from __future__ import annotations

import json
import logging
import math
import socket
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from merrow import checks
from merrow.control.vehicle_model import GRAVITY, VehicleModel
from merrow.frames import FloatArray, rotation_matrix
from merrow.sim.sim_vehicle import SimVehicle
from merrow.sim.simulator import SimulatorSettings
from merrow.sim.world import World
from merrow.types import AttitudeSample, DepthFrame, ImuSample, PressureDepthSample, VisualOdometrySample
from merrow.vehicle.interface import SensorMessage
from merrow.vehicle.settings import FaultSettings

logger = logging.getLogger(__name__)

__all__ = [
    "ARDUSUB_FRAMES",
    "FRAME_CONFIG",
    "MAGIC_16",
    "MAGIC_32",
    "JsonBridgeSettings",
    "JsonPhysics",
    "ServoPacket",
    "bind",
    "encode_state",
    "full_stick_wrench",
    "json_port",
    "motor_map",
    "pack_servo_packet",
    "parse_servo_packet",
    "sitl_parameters",
    "state_message",
]

MAGIC_16 = 18458
"""Magic number of a 16-channel servo packet."""
MAGIC_32 = 29569
"""Magic number of a 32-channel servo packet (``SERVO_32_ENABLE``)."""
_HEADER = struct.Struct("<HHI")

ARDUSUB_FRAMES: dict[str, tuple[tuple[float, float, float, float, float, float], ...]] = {
    # AP_Motors6DOF::setup_motors, per motor: roll, pitch, yaw, throttle, forward, lateral
    # (positive: roll right, pitch up, yaw right, up, forward, right).
    "vectored": (
        (0, 0, 1, 0, -1, 1),
        (0, 0, -1, 0, -1, -1),
        (0, 0, -1, 0, 1, 1),
        (0, 0, 1, 0, 1, -1),
        (1, 0, 0, -1, 0, 0),
        (-1, 0, 0, -1, 0, 0),
    ),
    "vectored_6dof": (
        (0, 0, 1, 0, -1, 1),
        (0, 0, -1, 0, -1, -1),
        (0, 0, -1, 0, 1, 1),
        (0, 0, 1, 0, 1, -1),
        (1, -1, 0, -1, 0, 0),
        (-1, -1, 0, -1, 0, 0),
        (1, 1, 0, -1, 0, 0),
        (-1, 1, 0, -1, 0, 0),
    ),
}
"""ArduSub's motor factors of the BlueROV2 frames (``FRAME_CONFIG`` 1 and 2; the Heavy is 2)."""

OFFSET_WINDOW = 2.0
"""Physics seconds over which the quickest frame sets the physics-to-wall clock offset."""

FRAME_CONFIG = {"vectored": 1, "vectored_6dof": 2}
"""ArduSub's ``FRAME_CONFIG`` value of each frame."""


def json_port(instance: int) -> int:
    """The UDP port SITL instance ``-I instance`` sends its servo packets to."""
    return 9002 + 10 * instance


@dataclass(frozen=True)
class ServoPacket:
    """One servo output frame from SITL.

    Attributes:
        frame_rate: SITL's physics rate (Hz).
        frame_count: Frame counter (repeats when SITL resends, restarts with SITL).
        pwm: Servo outputs (us) of channels 1..16 (or 32); 0 for a disabled channel.
    """

    frame_rate: int
    frame_count: int
    pwm: tuple[int, ...]


def parse_servo_packet(data: bytes) -> ServoPacket | None:
    """The packet in ``data``, or None when it is not a servo packet (wrong magic or size)."""
    if len(data) < _HEADER.size:
        return None
    magic, rate, count = _HEADER.unpack_from(data)
    channels = {MAGIC_16: 16, MAGIC_32: 32}.get(magic)
    if channels is None or len(data) != _HEADER.size + 2 * channels:
        return None
    return ServoPacket(rate, count, struct.unpack_from(f"<{channels}H", data, _HEADER.size))


def pack_servo_packet(packet: ServoPacket) -> bytes:
    """The datagram SITL sends for ``packet`` (16 or 32 channels)."""
    checks.require(len(packet.pwm) in (16, 32), "pwm", f"expected 16 or 32 channels, got {len(packet.pwm)}")
    magic = MAGIC_16 if len(packet.pwm) == 16 else MAGIC_32
    return _HEADER.pack(magic, packet.frame_rate, packet.frame_count) + struct.pack(f"<{len(packet.pwm)}H", *packet.pwm)


def state_message(t: float, eta: FloatArray, nu: FloatArray, nu_dot: FloatArray) -> dict[str, object]:
    """SITL's JSON input for the state ``eta``, ``nu`` (merrow's NED / FRD) at physics time ``t``.

    ``nu_dot`` is the body-velocity derivative; the specific force is the inertial
    acceleration of the body origin in body axes minus gravity, as an accelerometer reads it.
    """
    eta = np.asarray(eta, dtype=float)
    nu = np.asarray(nu, dtype=float)
    rotation = rotation_matrix(eta[3:6])
    linear, rates = nu[:3], nu[3:6]
    specific = np.asarray(nu_dot, dtype=float)[:3] + np.cross(rates, linear) - rotation.T @ np.array([0, 0, GRAVITY])
    return {
        "timestamp": float(t),
        "imu": {"gyro": rates.tolist(), "accel_body": specific.tolist()},
        "position": eta[:3].tolist(),
        "attitude": eta[3:6].tolist(),
        "velocity": (rotation @ linear).tolist(),
    }


def encode_state(message: dict[str, object]) -> bytes:
    """One JSON line as SITL parses it (no spaces; framed by newlines)."""
    return ("\n" + json.dumps(message, separators=(",", ":")) + "\n").encode()


def _factor_wrench(factors: tuple[float, ...]) -> FloatArray:
    """An ArduSub motor's factors as the sign pattern of its body wrench ``[X, Y, Z, K, M, N]`` (FRD)."""
    roll, pitch, yaw, throttle, forward, lateral = factors
    return np.array([forward, lateral, -throttle, roll, pitch, yaw], dtype=float)


def motor_map(model: VehicleModel, frame: str) -> tuple[tuple[int, float], ...]:
    """For each ArduSub motor of ``frame``, the thruster of ``model`` it drives and the sign between them.

    A motor's factors give the signs of the wrench a positive output makes (ArduSub mixes
    with them); the thruster is the one whose wrench column has those signs on every
    nonzero factor (or all of them flipped: the sign is then -1), and every other
    component small. Raises ValueError when no thruster or more than one fits, i.e. when
    the vehicle is not laid out like the frame.
    """
    checks.require(frame in ARDUSUB_FRAMES, "frame", f"expected one of {sorted(ARDUSUB_FRAMES)}, got {frame!r}")
    matrix = np.asarray(model.thruster_matrix, dtype=float)
    scale = np.abs(matrix).max(axis=1, keepdims=True)
    scale[scale == 0] = 1.0
    normalised = matrix / scale
    out: list[tuple[int, float]] = []
    used: set[int] = set()
    for motor, factors in enumerate(ARDUSUB_FRAMES[frame], start=1):
        pattern = _factor_wrench(factors)
        fits: list[tuple[int, float]] = []
        for j in range(matrix.shape[1]):
            column = normalised[:, j]
            for sign in (1.0, -1.0):
                signed = sign * column
                on = pattern != 0
                # Roll and pitch factors of horizontal thrusters are zero in ArduSub's tables
                # although their height gives them small moments: only forces and the factors'
                # own axes count.
                if np.all(np.sign(signed[on]) == pattern[on]) and np.all(np.abs(signed[:3][~on[:3]]) < 0.2):
                    fits.append((j, sign))
        if len(fits) != 1 or fits[0][0] in used:
            raise ValueError(
                f"frame {frame}: motor {motor} (factors {factors}) matches thrusters "
                f"{[j for j, _ in fits]} of the vehicle, expected exactly one not yet taken"
            )
        used.add(fits[0][0])
        out.append(fits[0])
    return tuple(out)


_FORWARDED: dict[str, type] = {
    "vo": VisualOdometrySample,
    "depth": DepthFrame,
    "imu": ImuSample,
    "pressure": PressureDepthSample,
    "ahrs": AttitudeSample,
}


@dataclass(frozen=True)
class JsonBridgeSettings:
    """How the JSON physics reads SITL's servo outputs and steps the plant.

    Attributes:
        rate_hz: Physics frames per second; each frame is one integration step of
            ``1 / rate_hz`` (SITL adopts it; keep it at or above ArduSub's 400 Hz loop).
        frame: ArduSub's frame the servo outputs are mixed for (``vectored_6dof``, the
            BlueROV2 Heavy's 8 thrusters, ``FRAME_CONFIG`` 2; or ``vectored``, 6).
        channels: Servo channel (1-based) of each ArduSub motor, in motor order; empty:
            motor i on channel i (ArduSub's default ``SERVOi_FUNCTION`` = motor i).
        pwm_min: Servo output of full reverse (us), ArduSub's ``MOT_PWM_MIN``.
        pwm_max: Servo output of full forward (us), ``MOT_PWM_MAX``.
        pwm_trim: Servo output of no thrust (us).
        deadband: Half-width (us) around ``pwm_trim`` that gives no thrust.
        address: Address the UDP endpoint binds to.
        forward: Sensors of the plant whose messages are passed on: ``vo`` (visual
            odometry) and ``depth`` (the depth camera), which ArduSub does not carry; also
            ``imu``, ``pressure`` and ``ahrs`` to take the simulator's own instead of ArduSub's.
    """

    rate_hz: float = 400.0
    frame: Literal["vectored", "vectored_6dof"] = "vectored_6dof"
    channels: tuple[int, ...] = ()
    pwm_min: float = 1100.0
    pwm_max: float = 1900.0
    pwm_trim: float = 1500.0
    deadband: float = 0.0
    address: str = "127.0.0.1"
    forward: tuple[Literal["vo", "depth", "imu", "pressure", "ahrs"], ...] = ("vo", "depth")

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.in_range(self, "rate_hz", 50.0, 2000.0)
        checks.one_of(self, "frame", tuple(ARDUSUB_FRAMES))
        n = len(ARDUSUB_FRAMES[self.frame])
        checks.require(
            not self.channels or (len(self.channels) == n and all(1 <= c <= 32 for c in self.channels)),
            "channels",
            f"expected {n} servo channels in 1..32 (one per motor of {self.frame}), got {self.channels}",
        )
        checks.require(self.pwm_min < self.pwm_trim < self.pwm_max, "pwm_trim", "expected pwm_min < pwm_trim < pwm_max")
        checks.non_negative(self, "deadband")
        for name in self.forward:
            checks.require(name in _FORWARDED, "forward", f"expected one of {sorted(_FORWARDED)}, got {name!r}")

    @property
    def motor_channels(self) -> tuple[int, ...]:
        """The servo channel of each motor (1-based)."""
        return self.channels or tuple(range(1, len(ARDUSUB_FRAMES[self.frame]) + 1))


def full_stick_wrench(model: VehicleModel, settings: JsonBridgeSettings) -> tuple[float, float, float, float]:
    """The body force or moment of a full pilot input on each of surge, sway, heave and yaw.

    Each axis through ArduSub's mix (its motor factors at full output) and the bridge's
    PWM-to-thrust map, the mean of the two directions (the thrusters push harder forward
    than in reverse): ``(X, Y, Z, N)`` in N and N m, the wrench limits of ``MANUAL_CONTROL``.
    """
    factors = np.array(ARDUSUB_FRAMES[settings.frame], dtype=float)
    motors = motor_map(model, settings.frame)
    out = []
    for column, index in ((4, 0), (5, 1), (3, 2), (2, 5)):
        total = 0.0
        for sign in (1.0, -1.0):
            thrust = np.zeros(model.n_thrusters)
            for (j, direction), u in zip(motors, sign * factors[:, column], strict=True):
                f = direction * u
                thrust[j] = f * (model.thrust_max[j] if f > 0 else -model.thrust_min[j])
            total += abs(float((model.thruster_matrix @ thrust)[index]))
        out.append(total / 2.0)
    return out[0], out[1], out[2], out[3]


def sitl_parameters(settings: JsonBridgeSettings) -> tuple[tuple[str, float], ...]:
    """ArduSub parameters that lay its outputs out as ``settings`` reads them.

    ``FRAME_CONFIG`` of the frame and ``SERVOn_FUNCTION`` = motor i (33 + i - 1) on each
    motor's channel (ArduSub's default parameters put the camera tilt on servo 8).
    """
    out: list[tuple[str, float]] = [("FRAME_CONFIG", float(FRAME_CONFIG[settings.frame]))]
    for motor, channel in enumerate(settings.motor_channels, start=1):
        out.append((f"SERVO{channel}_FUNCTION", float(32 + motor)))
        out.append((f"SERVO{channel}_MIN", settings.pwm_min))
        out.append((f"SERVO{channel}_MAX", settings.pwm_max))
        out.append((f"SERVO{channel}_TRIM", settings.pwm_trim))
    return tuple(out)


class JsonPhysics:
    """A :class:`SimVehicle` stepped by SITL's servo packets (the bridge without its socket).

    Args:
        scenario: The scenario; its integration step is replaced by ``1 / settings.rate_hz``.
        settings: The bridge settings.
        seed: Seed of the simulator's random sources (the scenario's when None).
        faults: Faults the plant obeys (currents, sensor dropouts, ...).
        coverage_spacing: Spacing (m) of the coverage samples; None measures none.
        coverage_seed: Seed of those samples.
        simulator: Simulator options (scene, depth camera, contact); its controller
            rate is set to the frame rate (the outputs change every frame).
    """

    def __init__(
        self,
        scenario: World,
        settings: JsonBridgeSettings | None = None,
        seed: int | None = None,
        faults: tuple[FaultSettings, ...] = (),
        coverage_spacing: float | None = 0.25,
        coverage_seed: int = 0,
        simulator: SimulatorSettings | None = None,
    ) -> None:
        self.settings = settings or JsonBridgeSettings()
        s = self.settings
        dt = 1.0 / s.rate_hz
        scenario = replace(scenario, simulation=replace(scenario.simulation, dt=dt))
        self.plant = SimVehicle(
            scenario,
            seed=seed,
            faults=faults,
            coverage_spacing=coverage_spacing,
            coverage_seed=coverage_seed,
            command_timeout=math.inf,  # SITL's outputs are the commands; ArduSub has its own timeouts
            settings=replace(simulator or SimulatorSettings(), controller_rate=s.rate_hz),
        )
        self.plant.armed = True  # the thrusters follow the outputs; ArduSub disarmed outputs trim
        model = self.plant.sim.model
        self.model = model
        self.motors = motor_map(model, s.frame)
        self.dt = dt
        self.frames = 0
        self.repeated = 0
        self.restarts = 0
        self.thrust: FloatArray = np.zeros(model.n_thrusters)
        self.last_pwm: tuple[int, ...] = ()
        self._last_count: int | None = None
        self._reply = b""
        self._previous_nu = self.plant.sim.state.nu.copy()
        self._nu_dot = np.zeros(6)
        self._kinds = tuple(_FORWARDED[name] for name in s.forward)
        self._messages: list[SensorMessage] = []
        self._offsets: deque[tuple[float, float]] = deque()
        self.held = False
        """While True the plant is put back at :attr:`hold_eta` at rest every frame (on its cradle)."""
        self.hold_eta: FloatArray = self.plant.sim.state.eta.copy()

    @property
    def t(self) -> float:
        """Physics time (s)."""
        return self.plant.sim.t

    def thrust_from_pwm(self, pwm: tuple[int, ...]) -> FloatArray:
        """Thruster forces (N) of servo outputs ``pwm`` (channel 1 first)."""
        s = self.settings
        model = self.model
        thrust = np.zeros(model.n_thrusters)
        for (j, sign), channel in zip(self.motors, s.motor_channels, strict=True):
            value = float(pwm[channel - 1]) if channel <= len(pwm) else 0.0
            if value == 0.0 or abs(value - s.pwm_trim) <= s.deadband:
                continue  # a disabled channel, or stopped
            if value >= s.pwm_trim:
                u = min(1.0, (value - s.pwm_trim) / (s.pwm_max - s.pwm_trim))
            else:
                u = max(-1.0, (value - s.pwm_trim) / (s.pwm_trim - s.pwm_min))
            f = sign * u
            thrust[j] = f * (model.thrust_max[j] if f > 0 else -model.thrust_min[j])
        return thrust

    def state(self) -> dict[str, object]:
        """The JSON state now."""
        state = self.plant.sim.state
        return state_message(self.t, state.eta, state.nu, self._nu_dot)

    def handle(self, data: bytes, wall_time: float | None = None) -> bytes | None:
        """The reply to one datagram; None when it is not a servo packet.

        A new frame applies the outputs and steps the plant once; a repeated frame (SITL
        resends when a reply was lost) is answered with the same state.
        """
        packet = parse_servo_packet(data)
        if packet is None:
            return None
        if packet.frame_count == self._last_count and self._reply:
            self.repeated += 1
            return self._reply
        if self._last_count is not None and packet.frame_count < self._last_count:
            self.restarts += 1  # SITL restarted (a reboot): the physics goes on where it is
            logger.info("SITL frame counter restarted at %d (physics time %.3f s)", packet.frame_count, self.t)
        self._last_count = packet.frame_count
        if packet.pwm != self.last_pwm:
            self.last_pwm = packet.pwm
            self.thrust = self.thrust_from_pwm(packet.pwm)
            self.plant.sim.set_thrust(self.thrust)
        if self.held:
            self.plant.sim.set_state(self.hold_eta)
        self.plant.step()
        nu = self.plant.sim.state.nu
        self._nu_dot = (nu - self._previous_nu) / self.dt
        self._previous_nu = nu.copy()
        self.frames += 1
        offset = self._clock_offset(wall_time)
        for message in self.plant.poll(math.inf):
            if isinstance(message, self._kinds):
                self._messages.append(_restamp(message, offset))
        self._reply = encode_state(self.state())
        return self._reply

    def _clock_offset(self, wall_time: float | None) -> float:
        """Wall clock minus physics time, as the frames answered without delay show it.

        Lock-step, SITL's clock is the physics clock; SITL paces it to the wall clock but
        falls behind while a frame takes long (a depth image) and then catches up. The
        offset is the smallest over the last ``OFFSET_WINDOW`` seconds of physics time,
        like a clock fit to the quickest round trips.
        """
        if wall_time is None:
            return 0.0
        t = self.t
        offset = wall_time - t
        window = self._offsets
        while window and window[-1][1] >= offset:
            window.pop()
        window.append((t, offset))
        while window[0][0] < t - OFFSET_WINDOW:
            window.popleft()
        return window[0][1]

    def take_messages(self) -> list[SensorMessage]:
        """The forwarded sensor messages since the last call, stamped on the wall clock given to :meth:`handle`."""
        out, self._messages = self._messages, []
        return out

    def serve(
        self, sock: socket.socket, keep_going: Callable[[], bool], clock: Callable[[], float] | None = None
    ) -> None:
        """Answer SITL's packets on ``sock`` while ``keep_going()``; ``clock`` stamps the forwarded messages."""
        sock.settimeout(0.1)
        while keep_going():
            try:
                data, address = sock.recvfrom(512)
            except TimeoutError:
                continue
            reply = self.handle(data, None if clock is None else clock())
            if reply is not None:
                sock.sendto(reply, address)


def bind(settings: JsonBridgeSettings, port: int) -> socket.socket:
    """The bridge's UDP socket, bound to ``settings.address:port``."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((settings.address, port))
    return sock


def _restamp(message: SensorMessage, offset: float) -> SensorMessage:
    if offset == 0.0:
        return message
    if isinstance(message, VisualOdometrySample):
        return replace(message, t=message.t + offset, t_previous=message.t_previous + offset)
    return replace(message, t=message.t + offset)
