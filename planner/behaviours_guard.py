"""The mission tree's failsafe guard: the mission stops while a failsafe is in force.

The vehicle's supervision (:mod:`merrow.vehicle.failsafe`, in the control loop) detects
the fault and flies the safe reference itself, so a slow or stuck autonomy cannot delay
it. The guard is how the mission learns of it: ahead of everything else in the tree,
it drops the goal being flown, starts no new one and says why, until the failsafe
recovers; then the mission goes on with fresh suggestions from where the vehicle is.
See :mod:`merrow.planner.behaviour` for the tree.
"""

from __future__ import annotations

import math

from py_trees.common import Status

from merrow.planner.mission_loop import MissionBehaviour

__all__ = ["FailsafeActive", "PauseForFailsafe"]


class FailsafeActive(MissionBehaviour):
    """SUCCESS while the vehicle's supervision flies a failsafe; FAILURE (the mission goes on) otherwise."""

    def __init__(self, name: str = "failsafe in force") -> None:
        super().__init__(name)

    def update(self) -> Status:
        """Look at the failsafe the engine's caller reported for this tick."""
        failsafe = self.loop.failsafe
        if failsafe is None:
            return self.done(Status.FAILURE, "no failsafe in force")
        return self.done(Status.SUCCESS, failsafe.describe(self.engine.time))


class PauseForFailsafe(MissionBehaviour):
    """Stop the mission while a failsafe is in force; RUNNING until the guard above it fails.

    On entry the goal being flown is dropped and the motion layer brakes to a hold (the
    control loop flies the failsafe's own reference meanwhile); no goal is chosen while
    it runs; on the way out the next tick starts a fresh suggestion cycle and, in shared
    mode, a fresh countdown to autonomy (the operator could not choose meanwhile).
    """

    def __init__(self, name: str = "pause the mission") -> None:
        super().__init__(name)

    def _what(self) -> str:
        failsafe = self.loop.failsafe
        return failsafe.describe(self.engine.time) if failsafe is not None else "a failsafe"

    def initialise(self) -> None:
        """Drop the goal and log the pause."""
        self.engine.hold("failsafe", f"mission paused: {self._what()}")

    def update(self) -> Status:
        """Keep the mission paused."""
        return self.done(Status.RUNNING, f"{self._what()}: no new goals until it recovers")

    def terminate(self, new_status: Status) -> None:
        """Leaving the pause (the failsafe recovered): fresh suggestions, and the operator's countdown starts again."""
        if new_status is Status.INVALID and self.status is Status.RUNNING:
            engine = self.engine
            self.loop.last_cycle = -math.inf
            engine.arbiter.resumed(engine.time)
            engine.log("failsafe", "mission resumed: the failsafe recovered")
