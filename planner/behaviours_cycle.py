"""The mission tree's behaviours that end the mission, keep the world current and suggest.

See :mod:`merrow.planner.behaviour` for the tree. Every behaviour sets its
``feedback_message`` to why it returned what it did.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np
from py_trees.common import Status

from merrow.planner.candidates import FlownGoals, flown_goal, flyable_sets
from merrow.planner.engine_records import CycleRecord
from merrow.planner.mission_loop import MissionBehaviour
from merrow.planner.replanning import MotionMode
from merrow.planner.viewpoints import ViewpointSet

__all__ = ["FinishRequested", "GenerateViewpoints", "RankSuggestions", "Terminate", "UpdateWorld"]


class FinishRequested(MissionBehaviour):
    """SUCCESS once the mission was finished (by the operator) or the last cycles found nothing worth seeing.

    FAILURE while the mission goes on, with the count of uninformative cycles.
    """

    def __init__(self, name: str = "finish requested or nothing worth seeing left") -> None:
        super().__init__(name)

    def update(self) -> Status:
        """Check the finish request and the low-information count."""
        engine, loop = self.engine, self.loop
        if engine.state.finished:
            return self.done(Status.SUCCESS, engine.state.finish_reason)
        needed = engine.autonomy.low_information_cycles
        if loop.low_information >= needed:
            return self.done(Status.SUCCESS, loop.low_information_reason)
        return self.done(Status.FAILURE, f"mission goes on: {loop.low_information} of {needed} uninformative cycles")


class Terminate(MissionBehaviour):
    """End the mission: brake to a stop and hold.

    RUNNING while the braking trajectory is flown, then SUCCESS.
    """

    def __init__(self, name: str = "terminate") -> None:
        super().__init__(name)

    def update(self) -> Status:
        """Finish (once), then report the stop."""
        engine = self.engine
        engine.finish(engine.state.finish_reason or self.loop.low_information_reason)
        reason = engine.state.finish_reason
        trajectory = engine.motion.trajectory
        if trajectory is not None and engine.time < trajectory.end_time:
            return self.done(Status.RUNNING, f"{reason}: braking, {trajectory.end_time - engine.time:.1f} s to a stop")
        return self.done(Status.SUCCESS, f"{reason}: holding station")


class UpdateWorld(MissionBehaviour):
    """Rebuild the collision world from the map when due and the map (or another vehicle) changed.

    SUCCESS when the world is current (rebuilt now, or nothing changed); RUNNING while a
    change waits for the next rebuild (``motion.collision_update_period``).
    """

    def __init__(self, name: str = "update map and collision world") -> None:
        super().__init__(name)
        self._last_update = -np.inf
        self._revision = -1

    def update(self) -> Status:
        """Rebuild when due."""
        engine = self.engine
        t = engine.time
        dynamic = engine.dynamic_obstacles is not None
        revision = engine.map.revision
        if not dynamic and revision == self._revision:
            return self.done(Status.SUCCESS, f"map unchanged since revision {revision}: the collision world is current")
        wait = engine.motion_settings.collision_update_period - (t - self._last_update)
        if wait > 0.0:
            what = "other vehicles move" if dynamic else f"map revision {revision} is newer"
            return self.done(Status.RUNNING, f"{what}: next rebuild in {wait:.1f} s")
        self._last_update = t
        self._revision = revision
        engine.update_world()
        others = " and the other vehicles" if dynamic else ""
        return self.done(Status.SUCCESS, f"collision world rebuilt from map revision {revision}{others}")


class GenerateViewpoints(MissionBehaviour):
    """Every cycle period (and right after an arrival): the strategy's viewpoint sets that can be flown to.

    SUCCESS with the count per set, or between cycles; FAILURE when no viewpoint can be
    flown to (ranking still runs and presents none).
    """

    def __init__(self, name: str = "generate viewpoint sets") -> None:
        super().__init__(name)

    def update(self) -> Status:
        """Generate the sets when a cycle is due."""
        engine, loop = self.engine, self.loop
        since = engine.time - loop.last_cycle
        if since < engine.autonomy.cycle_period:
            loop.sets = None
            wait = engine.autonomy.cycle_period - since
            return self.done(Status.SUCCESS, f"suggestions current: next cycle in {wait:.1f} s")
        loop.cycle_started = time.perf_counter()
        loop.last_cycle = engine.time
        engine.cycle += 1
        occupied = engine.map.occupied_centers()
        loop.mapped = len(occupied) > 0
        sets = engine.strategy.candidate_sets(engine, occupied)

        def excluded(poses: np.ndarray) -> np.ndarray:
            return engine.failed_mask(poses) | engine.claimed(poses)

        def flyable(candidates: Sequence[ViewpointSet]) -> tuple[list[ViewpointSet], FlownGoals]:
            return flyable_sets(candidates, engine.motion.planner, engine.map, engine.estimate.eta, excluded)

        share = engine.outside_share
        whole = share is None or loop.whole_next
        own = sets if share is None or whole else [s.subset(~share(s.poses, s.targets)) for s in sets]
        kept, flown = flyable(own)
        count = sum(len(s) for s in kept)
        left = sum(len(s) for s in sets) - sum(len(s) for s in own)
        loop.share_only, loop.whole_next = False, False
        shared = " (its share had nothing worth seeing: the others' too)" if share is not None and whole else ""
        if own is not sets:
            if count == 0 and left > 0:
                kept, flown = flyable(sets)  # nothing of its own can be flown: help the others
                count = sum(len(s) for s in kept)
                shared = " (none in its share: the others' too)"
            else:
                loop.share_only = True
                shared = f" in its share ({left} left to the others)"
        loop.sets, loop.flown = kept, flown
        if count == 0:
            why = "" if loop.mapped else ": nothing mapped yet"
            return self.done(Status.FAILURE, f"cycle {engine.cycle}: no viewpoint can be flown to{why}")
        per_set = ", ".join(f"{s.source} {len(s)}" for s in kept)
        return self.done(
            Status.SUCCESS, f"cycle {engine.cycle}: {count} viewpoints{shared} can be flown to ({per_set})"
        )


class RankSuggestions(MissionBehaviour):
    """Rank this cycle's viewpoints, present the suggestions to the operator, count uninformative cycles.

    SUCCESS when the cycle found something worth seeing, FAILURE when not (the
    count the finish condition reads); between cycles it repeats the last cycle's answer.
    """

    def __init__(self, name: str = "rank and publish suggestions") -> None:
        super().__init__(name)
        self._last = Status.RUNNING
        self.feedback_message = "no cycle yet"

    def update(self) -> Status:
        """Rank and present when this tick generated viewpoint sets."""
        engine, loop = self.engine, self.loop
        sets = loop.sets
        if sets is None:
            return self._last
        loop.sets = None
        suggestions, information = engine.strategy.rank(engine, sets)
        suggestions = [flown_goal(loop.flown, s) for s in suggestions]
        engine.state.suggestions = suggestions
        candidates = sum(len(s) for s in sets)
        elapsed = (time.perf_counter() - loop.cycle_started) * 1e3
        engine.state.cycles.append(CycleRecord(engine.time, candidates, elapsed, information, len(suggestions)))
        informative = engine.strategy.informative(engine, information, suggestions)
        if informative:
            loop.low_information = 0
        elif loop.share_only:
            # Its share of the fleet's work has nothing left worth seeing: offer all of
            # it at once (the finish is judged on the whole).
            loop.whole_next = True
            loop.last_cycle = -math.inf
        elif engine.motion.mode is not MotionMode.FOLLOWING:
            # Judged from where the vehicle stopped, not from mid-transit views.
            loop.low_information += 1
        needed = engine.autonomy.low_information_cycles
        if not loop.mapped and loop.low_information >= needed:
            loop.low_information_reason = "no structure in view: nothing has been mapped"
        else:
            loop.low_information_reason = f"no suggestion sees {engine.autonomy.min_frontier_seen} or more new voxels"
        engine.operator.present(engine.status(), [s.presented(rank) for rank, s in enumerate(suggestions)])
        if informative:
            best = f"{suggestions[0].id} sees {information}" if suggestions else f"the best sees {information}"
            self._last = self.done(Status.SUCCESS, f"cycle {engine.cycle}: {len(suggestions)} suggestions, {best}")
        else:
            count = f"{loop.low_information} of {needed} uninformative cycles"
            self._last = self.done(Status.FAILURE, f"cycle {engine.cycle}: {loop.low_information_reason} ({count})")
        return self._last
