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
from merrow.vehicle.interface import SensorMessage, VehicleCommand, VehicleInterface, VehicleStatus

__all__ = ["ArduSubInTheLoop", "JsonPhysicsProcess", "TrueState"]

STATE_PERIOD = 0.05
"""Physics seconds between two true states sent to the parent."""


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


def _serve(build: Callable[[], JsonPhysics], port: int, conn: Any) -> None:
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
            reply = physics.handle(data, time.monotonic())
            if reply is None:
                continue
            sock.sendto(reply, address)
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
    """

    def __init__(self, build: Callable[[], JsonPhysics], port: int, start_timeout: float = 120.0) -> None:
        context = mp.get_context("spawn")
        self._conn, child = context.Pipe()
        self.process = context.Process(
            target=_serve, args=(build, port, child), name="merrow-json-physics", daemon=True
        )
        self.process.start()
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
            if message[0] == "messages":
                self._pending.extend(message[1])
            elif message[0] == "state":
                self.state = message[1]
                self.states.append(message[1])
            elif message[0] == "truth":
                self.truth = message[1]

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
        if not self._closed and self.process.is_alive():
            self._conn.send(("close", None))
            deadline = time.monotonic() + timeout
            while not self.truth and time.monotonic() < deadline and self.process.is_alive():
                if self._conn.poll(0.05):
                    try:
                        self._drain()
                    except EOFError:
                        break
        self._closed = True
        self.process.join(timeout=5.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        return self.truth


class ArduSubInTheLoop:
    """ArduSub (over MAVLink) flying merrow's physics: one :class:`VehicleInterface`.

    Args:
        autopilot: The ArduSub adapter (:class:`merrow.vehicle.ardusub.ArduSubVehicle`).
        physics: The JSON physics SITL runs on.
    """

    def __init__(self, autopilot: VehicleInterface, physics: JsonPhysicsProcess) -> None:
        self.autopilot = autopilot
        self.physics = physics
        self._held: deque[SensorMessage] = deque()
        self._newest = -math.inf

    def poll(self, now: float) -> list[SensorMessage]:
        """ArduSub's sensor messages and the physics' visual odometry and depth frames, oldest first.

        The physics' messages come at once through the pipe, ArduSub's a little later over
        MAVLink: a physics message is held until ArduSub's stream has passed its time, so
        the two arrive in time order (an estimator drops what is older than its state).
        """
        from_autopilot = self.autopilot.poll(now)
        if from_autopilot:
            self._newest = max(self._newest, max(m.t for m in from_autopilot))
        self._held.extend(self.physics.poll(now))
        released: list[SensorMessage] = []
        while self._held and self._held[0].t <= self._newest:
            released.append(self._held.popleft())
        messages = from_autopilot + released
        messages.sort(key=lambda m: m.t)
        return messages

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
