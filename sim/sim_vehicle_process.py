"""The simulated vehicle in its own process, paced to real time.

A real vehicle's physics and sensors do not share the control computer's CPU time with
the runtime; neither does this one. :func:`_serve` (the child) steps a
:class:`merrow.sim.sim_vehicle.SimVehicle` at ``epoch + k * dt`` of the monotonic clock
(catching up after a slow step, e.g. a depth frame), sends each step's sensor messages
and a status every 0.1 s through a pipe and applies the commands it receives.
:class:`RemoteSimVehicle` is the parent's end, a
:class:`merrow.vehicle.interface.VehicleInterface`: :meth:`RemoteSimVehicle.poll` drains
the pipe without waiting; a status older than ``link_timeout`` reads as a lost link.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import time
from collections import deque
from pathlib import Path
from typing import Any, Callable

from merrow.sim.child_process import close_child
from merrow.sim.sim_vehicle import SimVehicle
from merrow.vehicle.interface import SensorMessage, VehicleCommand, VehicleStatus
from merrow.vehicle.timing import MonotonicClock, realtime_scheduling

logger = logging.getLogger(__name__)

__all__ = ["RemoteSimVehicle"]

STATUS_PERIOD = 0.1
"""Seconds between two status messages of the simulated vehicle (its heartbeat)."""


def _serve(build: Callable[[], SimVehicle], conn: Any, priority: int | None, states: str | None) -> None:
    vehicle = build()
    logger.info("simulated vehicle: %s", realtime_scheduling(priority))  # after the costly build
    conn.send(("ready", vehicle.sim.state.eta.tolist()))
    start = conn.recv()
    if start[0] != "start":
        return
    epoch = float(start[1])
    vehicle.epoch = epoch
    clock = MonotonicClock()
    next_status = epoch
    while True:
        while conn.poll():
            message = conn.recv()
            kind = message[0]
            if kind == "send":
                vehicle.send(message[1])
            elif kind == "arm":
                conn.send(("reply", "arm", vehicle.arm(message[1])))
            elif kind == "mode":
                conn.send(("reply", "mode", vehicle.set_mode(message[1])))
            elif kind == "close":
                vehicle.close()
                if states is not None:
                    from merrow.sim.recording import save_states

                    names = [th.name for th in vehicle.scenario.vehicle.thrusters]
                    save_states(Path(states), vehicle.sim.log, names)
                conn.send(("truth", vehicle.truth()))
                return
        clock.sleep_until(vehicle.t)
        vehicle.step()
        messages = vehicle.poll(vehicle.t + 1.0)
        if messages:
            conn.send(("messages", messages))
        if vehicle.t >= next_status:
            conn.send(("status", vehicle.status(vehicle.t)))
            next_status += STATUS_PERIOD


class RemoteSimVehicle:
    """A :class:`SimVehicle` in a child process, paced to the monotonic clock.

    Args:
        build: Builds the vehicle in the child (picklable).
        states: Path of the ``states.npz`` the child writes on :meth:`close`, or None.
        link_timeout: A status older than this (s) reads as a lost link.
        priority: ``SCHED_FIFO`` priority of the child (see
            :func:`merrow.vehicle.timing.realtime_scheduling`); None: ordinary scheduling.
        start_timeout: Seconds to wait for the child to be ready.
    """

    def __init__(
        self,
        build: Callable[[], SimVehicle],
        states: str | None = None,
        link_timeout: float = 1.0,
        priority: int | None = None,
        start_timeout: float = 120.0,
    ) -> None:
        context = mp.get_context("spawn")
        self._conn, child = context.Pipe()
        self.process = context.Process(
            target=_serve, args=(build, child, priority, states), name="merrow-sim-vehicle", daemon=True
        )
        self.process.start()
        self.link_timeout = link_timeout
        self.truth: dict[str, Any] = {}
        self._pending: deque[SensorMessage] = deque()
        self._status: VehicleStatus | None = None
        self._replies: dict[str, bool] = {}
        self._closed = False
        ready = self._conn.recv() if self._conn.poll(start_timeout) else None
        if ready is None or ready[0] != "ready":
            self.process.kill()
            raise RuntimeError("the simulated vehicle process did not start")
        self.initial_eta: list[float] = ready[1]
        self.epoch: float | None = None

    def start(self, epoch: float) -> None:
        """Start the simulation: simulated time 0 is the monotonic time ``epoch`` (s)."""
        self.epoch = epoch
        self._conn.send(("start", epoch))

    def _drain(self) -> None:
        while self._conn.poll():
            message = self._conn.recv()
            kind = message[0]
            if kind == "messages":
                self._pending.extend(message[1])
            elif kind == "status":
                self._status = message[1]
            elif kind == "reply":
                self._replies[message[1]] = message[2]
            elif kind == "truth":
                self.truth = message[1]

    def poll(self, now: float) -> list[SensorMessage]:
        """Messages stamped up to ``now``, oldest first."""
        if self._closed:
            return []
        self._drain()
        out: list[SensorMessage] = []
        while self._pending and self._pending[0].t <= now + 1e-9:
            out.append(self._pending.popleft())
        return out

    def send(self, command: VehicleCommand) -> None:
        """Send a command to the child."""
        if not self._closed and self.epoch is not None:
            self._conn.send(("send", command))

    def _request(self, kind: str, value: Any, timeout: float = 2.0) -> bool:
        if self._closed:
            return False
        self._replies.pop(kind, None)
        self._conn.send((kind, value))
        deadline = time.monotonic() + timeout
        while kind not in self._replies and time.monotonic() < deadline:
            if self._conn.poll(0.01):
                self._drain()
        return self._replies.pop(kind, False)

    def arm(self, armed: bool) -> bool:
        """Arm or disarm; True when the vehicle confirmed within 2 s."""
        return self._request("arm", armed)

    def set_mode(self, mode: str) -> bool:
        """Change the mode; True when the vehicle confirmed within 2 s."""
        return self._request("mode", mode)

    def status(self, now: float) -> VehicleStatus:
        """The latest status; ``lost`` when none came for ``link_timeout`` s."""
        if self._closed:
            return VehicleStatus(now, "closed", False, "SIM")
        self._drain()
        status = self._status
        if status is None or now - status.t > self.link_timeout:
            return VehicleStatus(now, "lost", bool(status and status.armed), status.mode if status else "SIM")
        return status

    def close(self, timeout: float = 60.0) -> None:
        """Stop the child; its ground truth goes to :attr:`truth`."""
        if self._closed:
            return
        self._closed = True
        close_child(self.process, self._conn, self._drain, lambda: bool(self.truth), timeout, abort=self.epoch is None)
