"""The JSON physics in its own process, and ArduSub with it as one vehicle.

SITL waits for every physics frame (lock-step, 400 a second), so the physics must not
share a process, and a GIL, with the runtime's control loop or the autonomy.
:func:`_serve` (the child) binds the UDP port, answers SITL's packets with
:class:`merrow.sim.ardupilot_json.JsonPhysics` and sends the forwarded sensor messages
(visual odometry, depth frames: stamped on the monotonic clock, which is shared between
processes) and the true state every 0.05 s of physics time through a pipe.
:class:`JsonPhysicsProcess` is the parent's end.

:class:`ArduSubInTheLoop` is the vehicle the runtime flies: commands, arming, modes,
status and the IMU, attitude and pressure streams are ArduSub's (the MAVLink adapter),
the sensors ArduSub does not carry come from the same physics' truth.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from merrow.frames import FloatArray
from merrow.sim.ardupilot_json import JsonPhysics, bind
from merrow.sim.child_process import close_child
from merrow.types import ImuSample
from merrow.vehicle.interface import SensorMessage, VehicleCommand, VehicleInterface, VehicleStatus

__all__ = ["ArduSubInTheLoop", "JsonPhysicsProcess", "PhysicsClock", "TrueState"]

STATE_PERIOD = 0.05
"""Physics seconds between two true states sent to the parent."""
TIME_EVERY = 2
"""Frames between two physics times sent to the parent (for :class:`PhysicsClock`)."""


@dataclass(frozen=True)
class TrueState:
    """The physics' state as the child last reported it.

    Attributes:
        t: Physics time (s).
        wall: Monotonic time (s) of the frame.
        eta: True pose (NED).
        nu: True body velocity (FRD).
        thrust: Thruster forces (N) from the latest servo outputs.
        pwm: The latest servo outputs (us).
        frames: Frames answered so far.
    """

    t: float
    wall: float
    eta: FloatArray
    nu: FloatArray
    thrust: FloatArray
    pwm: tuple[int, ...]
    frames: int


def _serve(build: Callable[[], JsonPhysics], port: int, conn: Any, physics_stamps: bool) -> None:
    physics = build()
    sock = bind(physics.settings, port)
    sock.settimeout(0.05)
    conn.send(("ready", physics.plant.sim.state.eta.tolist()))
    next_state = 0.0
    try:
        while True:
            if conn.poll():
                message = conn.recv()
                if message[0] == "hold":
                    physics.held = bool(message[1])
                elif message[0] == "close":
                    truth = physics.plant.truth()
                    truth.update(frames=physics.frames, repeated=physics.repeated, restarts=physics.restarts)
                    conn.send(("truth", truth))
                    return
            try:
                data, address = sock.recvfrom(512)
            except TimeoutError:
                continue
            reply = physics.handle(data, None if physics_stamps else time.monotonic())
            if reply is None:
                continue
            sock.sendto(reply, address)
            if physics.frames % TIME_EVERY == 0:
                conn.send(("t", physics.t))
            messages = physics.take_messages()
            if messages:
                conn.send(("messages", messages))
            if physics.t >= next_state:
                next_state = physics.t + STATE_PERIOD
                s = physics.plant.sim.state
                state = TrueState(
                    physics.t, time.monotonic(), s.eta, s.nu, physics.thrust.copy(), physics.last_pwm, physics.frames
                )
                conn.send(("state", state))
    finally:
        sock.close()


class JsonPhysicsProcess:
    """:class:`JsonPhysics` answering SITL from a child process.

    Start it before SITL (SITL's frames go to ``port`` from its first one).

    Args:
        build: Builds the physics in the child (picklable, e.g. a ``functools.partial``).
        port: UDP port to answer on (:func:`merrow.sim.ardupilot_json.json_port`).
        start_timeout: Seconds to wait for the child to be ready.
        physics_stamps: Stamp the forwarded messages with physics time (for a runtime on
            :class:`PhysicsClock`) instead of the monotonic clock.
    """

    def __init__(
        self, build: Callable[[], JsonPhysics], port: int, start_timeout: float = 120.0, physics_stamps: bool = False
    ) -> None:
        context = mp.get_context("spawn")
        self._conn, child = context.Pipe()
        self.process = context.Process(
            target=_serve, args=(build, port, child, physics_stamps), name="merrow-json-physics", daemon=True
        )
        self.process.start()
        self.t = 0.0
        """The latest physics time received (s)."""
        self.port = port
        self.truth: dict[str, Any] = {}
        self.state: TrueState | None = None
        self.states: list[TrueState] = []
        """Every true state received (about 20 per physics second)."""
        self._pending: deque[SensorMessage] = deque()
        self._closed = False
        ready = self._conn.recv() if self._conn.poll(start_timeout) else None
        if ready is None or ready[0] != "ready":
            self.process.kill()
            raise RuntimeError("the JSON physics process did not start")
        self.initial_eta: list[float] = ready[1]

    def _drain(self) -> None:
        while not self._closed and self._conn.poll():
            message = self._conn.recv()
            if message[0] == "t":
                self.t = message[1]
            elif message[0] == "messages":
                self._pending.extend(message[1])
            elif message[0] == "state":
                self.state = message[1]
                self.states.append(message[1])
            elif message[0] == "truth":
                self.truth = message[1]

    def wait(self, timeout: float) -> None:
        """Wait up to ``timeout`` (s) for the next message from the child, and take it."""
        if not self._closed and self._conn.poll(timeout):
            self._drain()

    def latest(self) -> TrueState | None:
        """The latest true state (None before the first frame)."""
        self._drain()
        return self.state

    def poll(self, now: float) -> list[SensorMessage]:
        """Forwarded messages stamped up to ``now`` (monotonic clock), oldest first."""
        self._drain()
        out: list[SensorMessage] = []
        while self._pending and self._pending[0].t <= now + 1e-9:
            out.append(self._pending.popleft())
        return out

    def hold(self, held: bool) -> None:
        """Keep the plant at its start pose at rest (True, e.g. while ArduSub boots and arms), or let it go."""
        if not self._closed:
            self._conn.send(("hold", held))

    def close(self, timeout: float = 30.0) -> dict[str, Any]:
        """Stop the child; returns (and keeps in :attr:`truth`) its ground truth."""
        if not self._closed:
            close_child(self.process, self._conn, self._drain, lambda: bool(self.truth), timeout)
        self._closed = True
        return self.truth


class PhysicsClock:
    """The physics' time as the runtime's clock (SITL's clock too: they run in lock-step).

    On a machine too busy for the physics to keep up with the wall clock, SITL slows down
    with it; a runtime on this clock slows down alike, so its loops, ArduSub's timeouts
    and the messages' stamps stay on one time base.
    """

    def __init__(self, physics: JsonPhysicsProcess, stall_timeout: float = 60.0) -> None:
        self.physics = physics
        self.stall_timeout = stall_timeout
        self._seen = (physics.t, time.monotonic())

    def now(self) -> float:
        """Physics time (s); raises RuntimeError when it has not moved for ``stall_timeout`` s of wall time."""
        self.physics.wait(0.0)
        t = self.physics.t
        if t != self._seen[0]:
            self._seen = (t, time.monotonic())
        elif time.monotonic() - self._seen[1] > self.stall_timeout:
            raise RuntimeError(f"the physics stopped at {t:.3f} s (no SITL frames for {self.stall_timeout} s)")
        return t

    def sleep_until(self, t: float) -> None:
        """Return once the physics reached ``t`` (s)."""
        while self.now() < t:
            self.physics.wait(0.01)


class ArduSubInTheLoop:
    """ArduSub (over MAVLink) flying merrow's physics: one :class:`VehicleInterface`.

    Args:
        autopilot: The ArduSub adapter (:class:`merrow.vehicle.ardusub.ArduSubVehicle`).
        physics: The JSON physics SITL runs on.
        autopilot_sensors: Take ArduSub's IMU, attitude and pressure; False drops them
            (the physics then forwards the simulator's own).
    """

    def __init__(
        self, autopilot: VehicleInterface, physics: JsonPhysicsProcess, autopilot_sensors: bool = True
    ) -> None:
        self.autopilot = autopilot
        self.physics = physics
        self.autopilot_sensors = autopilot_sensors
        self._held: list[SensorMessage] = []
        self._newest = -math.inf

    def poll(self, now: float) -> list[SensorMessage]:
        """ArduSub's sensor messages and the physics' visual odometry and depth frames, in time order.

        The IMU is the clock: ArduSub sends its streams (IMU, ATTITUDE, pressure) apart and
        the physics' messages come at once through the pipe, while an estimator drops an
        IMU sample older than what it already took. So every other message is held until
        an IMU sample at or after its time has come.
        """
        messages = self.autopilot.poll(now)
        if not self.autopilot_sensors:
            messages = []
        messages += self.physics.poll(now)
        imu = [m for m in messages if isinstance(m, ImuSample)]
        if imu:
            self._newest = max(self._newest, max(m.t for m in imu))
        self._held.extend(m for m in messages if not isinstance(m, ImuSample))
        self._held.sort(key=lambda m: m.t)
        cut = 0
        while cut < len(self._held) and self._held[cut].t <= self._newest:
            cut += 1
        released, self._held = self._held[:cut], self._held[cut:]
        out = imu + released
        out.sort(key=lambda m: m.t)
        return out

    def send(self, command: VehicleCommand) -> None:
        """To ArduSub."""
        self.autopilot.send(command)

    def arm(self, armed: bool) -> bool:
        """ArduSub's arming."""
        return self.autopilot.arm(armed)

    def set_mode(self, mode: str) -> bool:
        """ArduSub's mode."""
        return self.autopilot.set_mode(mode)

    def status(self, now: float) -> VehicleStatus:
        """ArduSub's status."""
        return self.autopilot.status(now)

    def close(self) -> None:
        """Close the MAVLink link (the physics keeps answering SITL until :meth:`JsonPhysicsProcess.close`)."""
        self.autopilot.close()

    def truth(self) -> dict[str, Any]:
        """The physics' ground truth (after :meth:`JsonPhysicsProcess.close`)."""
        return dict(self.physics.truth)


def true_position_at(states: list[TrueState], wall: float) -> FloatArray | None:
    """The true position at monotonic time ``wall``, interpolated between the reported states."""
    if not states:
        return None
    walls = np.array([s.wall for s in states])
    positions = np.array([s.eta[:3] for s in states])
    return np.array([np.interp(wall, walls, positions[:, i]) for i in range(3)])
