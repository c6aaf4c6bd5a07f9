"""Suggestions: the top viewpoints of each set, offered to the operator as actions.

Each cycle the scored viewpoint sets are cut to their ``n`` best (per set, as in the
paper) and merged into one list ordered by utility; every suggestion keeps its utility
breakdown and gets an id that is unique within the mission (``c<cycle>-<source>-<k>``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from merrow.frames import FloatArray
from merrow.planner.operators import PresentedSuggestion
from merrow.planner.utility import UtilityBreakdown
from merrow.planner.viewpoints import ViewpointSet


@dataclass(frozen=True)
class Suggestion:
    """One action the robot proposes.

    Attributes:
        id: Unique id within the mission.
        source: Generator of the viewpoint (``local``, ``global``, ``frontier``).
        goal: ``[x, y, z, yaw]`` NED (m, rad).
        target: The point the viewpoint looks at (nan for local viewpoints).
        utility: Total utility in [0, 1].
        breakdown: The five scores, the feasibility and the utility by name.
        frontier_seen: Frontier voxels the simulated sensor sees from it.
        path: Planned waypoints (K, 4) once the motion layer planned it, else None.
    """

    id: str
    source: str
    goal: FloatArray
    target: FloatArray
    utility: float
    breakdown: dict[str, float]
    frontier_seen: int
    path: FloatArray | None = field(default=None, compare=False)

    def presented(self, rank: int) -> PresentedSuggestion:
        """What the operator is shown of this suggestion."""
        return PresentedSuggestion(id=self.id, rank=rank, source=self.source, goal=self.goal, utility=self.utility)


def top_suggestions(
    cycle: int,
    sets: list[ViewpointSet],
    breakdowns: list[UtilityBreakdown],
    frontier_seen: list[NDArray[np.int64]],
    per_set: int,
) -> list[Suggestion]:
    """The ``per_set`` best viewpoints of every set, merged and sorted by utility (best first).

    Args:
        cycle: Number of the suggestion cycle (for the ids).
        sets: The viewpoint sets.
        breakdowns: The utility of each set's viewpoints (same order).
        frontier_seen: Frontier voxels seen from each set's viewpoints (same order).
        per_set: How many to keep per set (``n`` of the paper).
    """
    if per_set < 1:
        raise ValueError(f"per_set: expected at least 1 suggestion per set, got {per_set}")
    out: list[Suggestion] = []
    for views, breakdown, seen in zip(sets, breakdowns, frontier_seen, strict=True):
        order = np.argsort(-breakdown.utility, kind="stable")[:per_set]
        for k, index in enumerate(order):
            out.append(
                Suggestion(
                    id=f"c{cycle}-{views.source}-{k}",
                    source=views.source,
                    goal=views.poses[index].copy(),
                    target=views.targets[index].copy(),
                    utility=float(breakdown.utility[index]),
                    breakdown=breakdown.row(int(index)),
                    frontier_seen=int(seen[index]),
                )
            )
    out.sort(key=lambda s: -s.utility)
    return out
