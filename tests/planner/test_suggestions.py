"""Suggestions: n best per set, merged by utility, unique ids, breakdown kept."""

import numpy as np
import pytest

from merrow.planner.suggestions import top_suggestions
from merrow.planner.utility import UtilitySettings, score_viewpoints
from merrow.planner.viewpoints import ViewpointSet


def test_top_n_per_set_sorted_with_breakdown() -> None:
    rng = np.random.default_rng(0)
    sets, breakdowns, seen = [], [], []
    for source, size in (("local", 30), ("global", 10), ("frontier", 2)):
        poses = np.column_stack([rng.uniform(-5, 5, (size, 3)), np.zeros(size)])
        views = ViewpointSet(source, poses, np.full((size, 3), np.nan))
        frontier = rng.integers(0, 50, size)
        sets.append(views)
        seen.append(frontier)
        breakdowns.append(
            score_viewpoints(
                UtilitySettings(), poses[:, :3], frontier, frontier, np.full(size, 3.0), np.zeros(3), np.empty((0, 3))
            )
        )
    suggestions = top_suggestions(7, sets, breakdowns, seen, per_set=3)
    assert [s.source for s in suggestions].count("local") == 3
    assert [s.source for s in suggestions].count("frontier") == 2  # a set smaller than n gives all it has
    utilities = [s.utility for s in suggestions]
    assert utilities == sorted(utilities, reverse=True)
    assert len({s.id for s in suggestions}) == len(suggestions) and suggestions[0].id.startswith("c7-")
    best_local = max(breakdowns[0].utility)
    assert max(s.utility for s in suggestions if s.source == "local") == pytest.approx(best_local)
    assert set(suggestions[0].breakdown) >= {
        "frontier",
        "occupied",
        "distance_current",
        "distance_visited",
        "sensing_range",
        "feasibility",
        "utility",
    }
    presented = suggestions[0].presented(0)
    assert presented.id == suggestions[0].id and presented.rank == 0


def test_per_set_must_be_positive() -> None:
    with pytest.raises(ValueError, match="per_set"):
        top_suggestions(0, [], [], [], per_set=0)
