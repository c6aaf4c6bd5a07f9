"""What the mission tree's behaviours share: the loop state and the base class.

Each behaviour of :mod:`merrow.planner.behaviour` is a py_trees behaviour with its own
lifecycle; what one behaviour hands to another within a tick, or what the engine's
runtime monitor hands to the tree between ticks, lives in one :class:`LoopState`. The
services (the map, the collision world, the motion layer, the arbiter, the operator,
the strategy) come from the engine given to ``setup(engine=...)``; a behaviour ticked
before it was set up fails loudly.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import py_trees
from py_trees.common import ParallelPolicy, Status

from merrow.frames import FloatArray
from merrow.planner.arbitration import Decision
from merrow.planner.candidates import FlownGoals
from merrow.planner.viewpoints import ViewpointSet

if TYPE_CHECKING:
    from merrow.planner.engine import AutonomyEngine

__all__ = ["EveryStep", "FailsafeInForce", "LoopState", "MissionBehaviour"]


@dataclass(frozen=True)
class FailsafeInForce:
    """A failsafe the vehicle's supervision is flying, as the mission tree's guard sees it.

    The supervision (:mod:`merrow.vehicle.failsafe`, in the control loop) decides and
    flies the safe reference; the tree only stops the mission while it is in force.

    Attributes:
        action: What the control loop flies: ``hold``, ``depth_heading``, ``stop`` or
            ``surface``.
        triggers: The active failsafes that called for it (e.g. ``operator_lost``).
        since: Mission time (s) the earliest of them triggered.
    """

    action: str
    triggers: tuple[str, ...]
    since: float

    def describe(self, t: float) -> str:
        """``hold for operator_lost (12.5 s)``: the action, its triggers and how long it has been in force at ``t``."""
        return f"{self.action} for {', '.join(self.triggers)} ({t - self.since:.1f} s)"


@dataclass
class LoopState:
    """State the mission tree's behaviours share (one per engine).

    Attributes:
        last_cycle: Mission time (s) of the last suggestion cycle; ``-inf`` asks for a
            cycle at the next tick (after an arrival or a dropped goal).
        cycle_started: Wall clock (``time.perf_counter``) at the start of this tick's
            cycle, for its compute time.
        sets: This tick's flyable viewpoint sets, from generation to ranking; None when
            no cycle ran this tick.
        flown: The goals flown for the viewpoints of ``sets``.
        mapped: True when the last cycle's map held an occupied voxel.
        low_information: Uninformative cycles in a row (counted while not flying).
        low_information_reason: Why those cycles were uninformative.
        decision: The arbiter's decision of this tick, from the wait to the plan.
        failed_goals: Goals ``[x, y, z, yaw]`` flown or refused already (not offered again).
        arrived_at: Mission time (s) the trajectory to the active goal ended, or None.
        retries: Replans to the active goal after missing it on arrival.
        replan_at: Mission time (s) at which the runtime monitor's stop ends and the
            active goal is planned again, or None.
        braking: True while that stop is flown (execution waits for it).
        share_only: The last cycle offered only viewpoints in this vehicle's share of a
            fleet's work.
        whole_next: The next cycle offers every viewpoint (its share had nothing worth
            seeing: only a cycle over all of them counts towards the finish).
        look_at: Where the camera looks once the active trajectory ends: the viewpoint
            (NED, m) a stepping stone leads to, or None (the goal is the viewpoint).
        failsafe: The failsafe in force this tick, or None (set by the engine's caller).
    """

    last_cycle: float = -math.inf
    cycle_started: float = 0.0
    sets: list[ViewpointSet] | None = None
    flown: FlownGoals = field(default_factory=list)
    mapped: bool = False
    low_information: int = 0
    low_information_reason: str = ""
    decision: Decision | None = None
    failed_goals: list[FloatArray] = field(default_factory=list)
    arrived_at: float | None = None
    retries: int = 0
    replan_at: float | None = None
    braking: bool = False
    share_only: bool = False
    whole_next: bool = False
    look_at: FloatArray | None = None
    failsafe: FailsafeInForce | None = None


class MissionBehaviour(py_trees.behaviour.Behaviour):
    """A behaviour of the mission tree: its services are injected at :meth:`setup`.

    Args:
        name: Name shown in the tree.
    """

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self._engine: AutonomyEngine | None = None

    # Narrower than py_trees' ``setup(**kwargs)`` on purpose: the engine is the only
    # service, and a misspelt keyword must be an error rather than be ignored.
    def setup(self, *, engine: AutonomyEngine) -> None:  # type: ignore[override]
        """Take the engine whose parts this behaviour uses."""
        self._engine = engine

    @property
    def engine(self) -> AutonomyEngine:
        """The engine given to :meth:`setup`."""
        if self._engine is None:
            raise RuntimeError(f"{self.name}: ticked before setup(engine=...)")
        return self._engine

    @property
    def loop(self) -> LoopState:
        """The state shared by the tree's behaviours."""
        return self.engine.loop

    def done(self, status: Status, why: str) -> Status:
        """Return ``status`` with ``why`` as the feedback message."""
        self.feedback_message = why
        return status


class EveryStep(py_trees.composites.Parallel):
    """A parallel that ticks every child, in order, at every tick, and is RUNNING while ticked.

    Unlike py_trees' own parallel it never stops a running child because a sibling
    failed: the vehicle keeps flying while a suggestion cycle finds nothing, and the
    operator is waited for while it flies. Each child keeps its own status and
    feedback; this node's feedback names the children that failed, else those running.

    Args:
        name: Name shown in the tree.
        children: The steps, in the order they run.
    """

    def __init__(self, name: str, children: list[py_trees.behaviour.Behaviour]) -> None:
        super().__init__(name, policy=ParallelPolicy.SuccessOnAll(synchronise=False), children=children)

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        """Tick every child in order."""
        if self.status != Status.RUNNING:
            self.initialise()
        for child in self.children:
            yield from child.tick()
        self.current_child = self.children[-1] if self.children else None
        failed = [c for c in self.children if c.status == Status.FAILURE]
        shown = failed or [c for c in self.children if c.status == Status.RUNNING]
        self.feedback_message = "; ".join(f"{c.name}: {c.feedback_message}" for c in shown)
        self.status = Status.RUNNING
        yield self
