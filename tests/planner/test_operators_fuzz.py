"""Property-based tests of operator commands: timeline files and queued console commands.

Whatever a timeline holds, :meth:`ScriptedOperator.from_file` returns a timeline or
raises ValueError naming the file; whatever a console pushes, the queue either
refuses it at once (ValueError) or the poll returns it or drops it with a warning.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from merrow.config.mutations import BAD_TIMELINES
from merrow.planner.operators import Action, QueueOperator, ScriptedOperator

# the number of examples comes from the profile of the selection (tests/conftest.py)
FUZZ = settings(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 100),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.sampled_from([a.value for a in Action] + ["jump", ""]),
    st.lists(st.floats(allow_nan=True), max_size=5),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)
ENTRY = st.dictionaries(st.sampled_from(["t", "action", "id", "rank", "goal", "operator", "zz"]), VALUES, max_size=5)


@FUZZ
@given(entries=st.lists(st.one_of(ENTRY, VALUES), max_size=6), as_json=st.booleans())
def test_any_timeline_is_loaded_or_one_value_error(tmp_path: Path, entries: list, as_json: bool) -> None:
    path = tmp_path / ("timeline.json" if as_json else "timeline.yaml")
    path.write_text(json.dumps(entries) if as_json else yaml.safe_dump(entries))
    try:
        operator = ScriptedOperator.from_file(path)
    except ValueError as exc:
        assert str(exc).startswith(str(path)) and "\n" not in str(exc)
        return
    times = [c.t for c in operator.commands]
    assert times == sorted(times) and all(math.isfinite(t) and t >= 0 for t in times)


@FUZZ
@given(content=st.binary(max_size=200))
def test_any_bytes_as_a_timeline_are_loaded_or_one_value_error(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "timeline.yaml"
    path.write_bytes(content)
    try:
        ScriptedOperator.from_file(path)
    except ValueError as exc:
        assert str(exc).startswith(str(path))


@pytest.mark.parametrize(("label", "content"), BAD_TIMELINES, ids=[label for label, _ in BAD_TIMELINES])
def test_bad_timelines_are_refused(tmp_path: Path, label: str, content: bytes) -> None:
    path = tmp_path / "timeline.yaml"
    path.write_bytes(content)
    with pytest.raises(ValueError, match=str(path)):
        ScriptedOperator.from_file(path)


@FUZZ
@given(action=VALUES, suggestion_id=VALUES, rank=VALUES, goal=VALUES)
def test_queued_console_commands_never_break_the_poll(action, suggestion_id, rank, goal) -> None:
    queue = QueueOperator("console")
    try:
        queue.push(action, suggestion_id=suggestion_id, rank=rank, goal=goal)
    except ValueError:
        return  # an unknown action is refused at once
    for command in queue.poll(3.0):
        assert command.t == 3.0
        if command.rank is not None:
            assert isinstance(command.rank, (int, np.integer)) and command.rank >= 0
        if command.goal is not None:
            assert command.goal.shape == (4,) and np.all(np.isfinite(command.goal))
