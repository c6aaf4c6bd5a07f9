"""The autonomy side of the runtime, inline or in its own process.

:class:`AutonomyLoop` feeds an :class:`merrow.planner.engine.AutonomyEngine` as the
mission runner does (depth frames at the *estimated* camera pose, the latest estimate at
each tick) and answers each tick with a :class:`ReferenceWindow`. The control loop
talks to it through an :class:`AutonomyLink`: :class:`InlineAutonomy` calls it directly
(runs on a simulated clock), :class:`ProcessAutonomy` runs it in a child process (the
map insertion and planning then never hold the control loop's interpreter lock) and
exchanges plain messages through queues, never blocking the control loop.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import queue
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np

from merrow.frames import Pose
from merrow.planner.engine import AutonomyEngine
from merrow.planner.mission_loop import FailsafeInForce
from merrow.types import DepthFrame, ReferenceSample, VehicleState
from merrow.vehicle.reference import ReferenceWindow
from merrow.vehicle.timing import realtime_scheduling

logger = logging.getLogger(__name__)

__all__ = ["AutonomyLink", "AutonomyLoop", "HoldStation", "InlineAutonomy", "ProcessAutonomy", "TickRequest"]


@dataclass(frozen=True)
class TickRequest:
    """One autonomy tick as the control loop asks for it.

    Attributes:
        t: Mission time (s).
        estimate: The latest state estimate.
        failsafe: The failsafe the control loop flies, or None: the tree's guard
            pauses the mission (no new goals) while one is in force.
        abandon: Drop the goal being flown and brake to a hold (also after a recovery
            the tree may not have seen: the vehicle is no longer where the old
            trajectory is).
    """

    t: float
    estimate: VehicleState
    failsafe: FailsafeInForce | None = None
    abandon: bool = False

    @property
    def refuse_goals(self) -> bool:
        """True while a failsafe is in force (no new goals)."""
        return self.failsafe is not None


@dataclass
class AutonomyLoop:
    """An engine fed like the mission runner feeds it.

    Attributes:
        engine: The autonomy engine.
        camera_mount: Camera pose in the body frame.
        horizon: Length (s) of each reference window.
        step: Spacing (s) of the window's samples (the control period).
        out_dir: Where :meth:`finish` saves the map (None: nowhere).
        ticks: Ticks answered.
    """

    engine: AutonomyEngine
    camera_mount: Pose
    horizon: float
    step: float
    out_dir: Path | None = None
    ticks: int = 0
    _events_sent: int = field(default=0, init=False)

    def ingest(self, frame: DepthFrame, eta: np.ndarray) -> None:
        """A depth frame and the estimated vehicle pose at its time."""
        self.engine.ingest_depth(frame, Pose.from_eta(eta).compose(frame.mount_or(self.camera_mount)))

    def tick(self, request: TickRequest) -> ReferenceWindow:
        """Tick the engine (its guard pauses the mission under a failsafe); the reference for ``horizon`` s."""
        engine, t = self.engine, request.t
        self.ticks += 1
        if request.abandon:
            engine.motion.hold(t)
            engine.state.active_goal = None
            engine.log("failsafe", "goal abandoned: braking to a hold")
        engine.tick(t, request.estimate, request.failsafe)
        window = ReferenceWindow.sample(engine.reference, t, self.horizon, self.step)
        return window if engine.camera_aim.fixed else replace(window, camera_pitch=engine.camera_pitch(t))

    @property
    def finished(self) -> bool:
        """True once the mission ended."""
        return self.engine.state.finished

    def new_events(self) -> list[dict[str, Any]]:
        """The engine's log entries since the last call."""
        events = self.engine.state.events[self._events_sent :]
        self._events_sent += len(events)
        return [{"t": e.t, "source": "autonomy", "what": e.what, "detail": e.detail} for e in events]

    def finish(self) -> dict[str, Any]:
        """Save the map (when an output folder is set) and return the engine's figures."""
        engine, state = self.engine, self.engine.state
        if self.out_dir is not None:
            engine.map.save(self.out_dir / "map.bt")
        cycle_ms = [c.compute_ms for c in state.cycles]
        return {
            "ticks": self.ticks,
            "finished": state.finished,
            "finish_reason": state.finish_reason,
            "suggestion_cycles": len(state.cycles),
            "suggestion_cycle_ms_median": float(np.median(cycle_ms)) if cycle_ms else None,
            "goals": len(state.goals),
            "goals_refused": sum(1 for e in state.events if e.what == "refused"),
            "replans": sum(1 for e in state.events if e.what == "replan"),
            "mode_switches": state.mode_switches,
            "frames_offered": engine.frames_offered,
        }


class AutonomyLink(Protocol):
    """How the control loop reaches the autonomy; no call may block for long."""

    def send_frame(self, frame: DepthFrame, eta: np.ndarray) -> None:
        """Hand over a depth frame with the estimated pose at its time."""
        ...

    def request_tick(self, request: TickRequest) -> None:
        """Ask for a tick; its window comes from :meth:`poll`."""
        ...

    def poll(self) -> tuple[ReferenceWindow | None, bool, list[dict[str, Any]]]:
        """The newest window (or None), whether the mission finished, new autonomy events."""
        ...

    def close(self) -> dict[str, Any]:
        """Stop the autonomy; its figures."""
        ...


class InlineAutonomy:
    """The autonomy called directly, in the control loop's thread (for simulated clocks)."""

    def __init__(self, loop: AutonomyLoop) -> None:
        self.loop = loop
        self._window: ReferenceWindow | None = None

    def send_frame(self, frame: DepthFrame, eta: np.ndarray) -> None:
        """Insert the frame now."""
        self.loop.ingest(frame, eta)

    def request_tick(self, request: TickRequest) -> None:
        """Tick now."""
        self._window = self.loop.tick(request)

    def poll(self) -> tuple[ReferenceWindow | None, bool, list[dict[str, Any]]]:
        """The window of the last tick (once)."""
        window, self._window = self._window, None
        return window, self.loop.finished, self.loop.new_events()

    def close(self) -> dict[str, Any]:
        """The engine's figures."""
        return self.loop.finish()


class HoldStation:
    """No mission: hold a pose (bring-up of a vehicle, failsafe drills).

    Args:
        pose: ``[x, y, z, yaw]`` to hold (NED, m, rad).
        horizon: Length (s) of each reference window.
        step: Spacing (s) of the window's samples.
    """

    def __init__(self, pose: np.ndarray, horizon: float = 4.0, step: float = 0.05) -> None:
        self.pose = np.asarray(pose, dtype=float).copy()
        self.horizon = horizon
        self.step = step
        self.frames = 0
        self.ticks = 0
        self.refused = 0
        self.abandoned = 0
        self._window: ReferenceWindow | None = None

    def send_frame(self, frame: DepthFrame, eta: np.ndarray) -> None:
        """Count the frame."""
        self.frames += 1

    def request_tick(self, request: TickRequest) -> None:
        """A window holding the pose."""
        self.ticks += 1
        self.refused += int(request.refuse_goals)
        self.abandoned += int(request.abandon)
        pose = self.pose

        def hold(t: float) -> ReferenceSample:
            return ReferenceSample(t, pose.copy(), np.zeros(4), np.zeros(4))

        self._window = ReferenceWindow.sample(hold, request.t, self.horizon, self.step)

    def poll(self) -> tuple[ReferenceWindow | None, bool, list[dict[str, Any]]]:
        """The window of the last tick (once); never finished."""
        window, self._window = self._window, None
        return window, False, []

    def close(self) -> dict[str, Any]:
        """Counts of frames, ticks and ticks with goals refused."""
        return {
            "ticks": self.ticks,
            "frames": self.frames,
            "ticks_refusing_goals": self.refused,
            "goals_abandoned": self.abandoned,
        }


def _serve(factory: Callable[[], AutonomyLoop], inbox: Any, outbox: Any, niceness: int, priority: int | None) -> None:
    """Child process: build the loop, then answer frames and ticks until told to stop."""
    if niceness:
        try:
            os.nice(niceness)  # the control loop wins the CPU when both want it
        except OSError:
            pass
    loop = factory()
    if priority is not None:
        logger.info("autonomy: %s", realtime_scheduling(priority))
    outbox.put(("ready",))
    while True:
        message = inbox.get()
        kind = message[0]
        if kind == "frame":
            loop.ingest(message[1], message[2])
        elif kind == "tick":
            try:
                window = loop.tick(message[1])
            except Exception as error:  # reported to the control loop, which holds
                logger.exception("autonomy tick failed")
                outbox.put(("error", f"{type(error).__name__}: {error}"))
                continue
            outbox.put(("window", window, loop.finished, loop.new_events()))
        elif kind == "stop":
            outbox.put(("summary", loop.finish(), loop.new_events()))
            return


class ProcessAutonomy:
    """The autonomy in a child process (``spawn``: nothing of the parent's state is shared).

    Args:
        factory: Builds the :class:`AutonomyLoop` in the child (picklable).
        niceness: Added to the child's nice value (lower CPU priority than the control loop).
        priority: ``SCHED_FIFO`` priority of the child (below the control loop's), so the
            planning is not starved by other work on the computer; None: ordinary.
        start_timeout: Seconds to wait for the child to be ready.
    """

    def __init__(
        self,
        factory: Callable[[], AutonomyLoop],
        niceness: int = 0,
        start_timeout: float = 120.0,
        priority: int | None = None,
    ) -> None:
        context = mp.get_context("spawn")
        self._inbox: Any = context.Queue()
        self._outbox: Any = context.Queue()
        self.process = context.Process(
            target=_serve,
            args=(factory, self._inbox, self._outbox, niceness, priority),
            name="merrow-autonomy",
            daemon=True,
        )
        self.process.start()
        self.errors: list[str] = []
        self.pending_ticks = 0
        self._dead = False
        self._summary: dict[str, Any] | None = None
        try:
            ready = self._outbox.get(timeout=start_timeout)
        except queue.Empty:
            self.process.kill()
            raise RuntimeError("the autonomy process did not start") from None
        if ready[0] != "ready":
            raise RuntimeError(f"the autonomy process answered {ready[0]!r}")

    def send_frame(self, frame: DepthFrame, eta: np.ndarray) -> None:
        """Queue the frame (a feeder thread sends it)."""
        self._inbox.put(("frame", frame, np.asarray(eta, dtype=float).copy()))

    def request_tick(self, request: TickRequest) -> None:
        """Queue a tick request."""
        self.pending_ticks += 1
        self._inbox.put(("tick", request))

    def poll(self) -> tuple[ReferenceWindow | None, bool, list[dict[str, Any]]]:
        """Drain the answers: the newest window, whether finished, new events."""
        window, finished, events = None, False, []
        while True:
            try:
                message = self._outbox.get_nowait()
            except queue.Empty:
                break
            if message[0] == "window":
                self.pending_ticks -= 1
                window, finished = message[1], message[2]
                events.extend(message[3])
            elif message[0] == "error":
                self.pending_ticks -= 1
                self.errors.append(message[1])
                events.append({"t": None, "source": "autonomy", "what": "error", "detail": message[1]})
        if not self._dead and not self.process.is_alive():
            self._dead = True  # the control loop holds at the end of the last window
            detail = f"the autonomy process exited (code {self.process.exitcode})"
            events.append({"t": None, "source": "autonomy", "what": "error", "detail": detail})
        return window, finished, events

    def close(self, timeout: float = 60.0) -> dict[str, Any]:
        """Stop the child (after its pending work), return its figures; kill it if it hangs."""
        if self._summary is not None:
            return self._summary
        summary: dict[str, Any] = {}
        if self.process.is_alive():
            self._inbox.put(("stop",))
            try:
                while True:
                    message = self._outbox.get(timeout=timeout)
                    if message[0] == "summary":
                        summary = dict(message[1])
                        summary["late_events"] = message[2]
                        break
            except queue.Empty:
                logger.warning("the autonomy process did not stop in %.0f s: killing it", timeout)
        self.process.join(timeout=5.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self._summary = summary
        return summary
