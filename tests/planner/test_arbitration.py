"""Operator arbitration on scripted timelines (simulated time, deterministic)."""

from pathlib import Path

import numpy as np
import pytest

from merrow.planner.arbitration import Arbiter, ArbiterSettings, DecisionKind, Mode
from merrow.planner.operators import Action, OperatorCommand, PresentedSuggestion, QueueOperator, ScriptedOperator

SUGGESTIONS = [
    PresentedSuggestion(
        id=f"s{i}", rank=i, source="local", goal=np.array([float(i), 0.0, 30.0, 0.0]), utility=1.0 - 0.1 * i
    )
    for i in range(3)
]


def run(
    timeline: list[OperatorCommand], busy_for: float = 5.0, until: float = 100.0, dt: float = 0.5, timeout: float = 10.0
):
    """Step an arbiter over a timeline; each GO keeps the vehicle busy for ``busy_for`` s."""
    arbiter = Arbiter(ArbiterSettings(timeout=timeout))
    operator = ScriptedOperator(timeline)
    decisions = []
    busy_until = -1.0
    t = 0.0
    while t <= until and arbiter.mode is not Mode.FINISHED:
        decision = arbiter.step(t, operator.poll(t), SUGGESTIONS, busy=t < busy_until)
        if decision.kind is DecisionKind.GO:
            busy_until = t + busy_for
        if decision.kind is DecisionKind.HOLD:
            busy_until = -1.0
        if decision.kind is not DecisionKind.NONE:
            decisions.append((t, decision))
        t += dt
    return arbiter, decisions


def test_timeout_switches_to_autonomy_and_flies_the_best() -> None:
    arbiter, decisions = run([], until=30.0)
    t, first = decisions[0]
    assert t == pytest.approx(10.0) and first.origin == "autonomous" and first.suggestion_id == "s0"
    # Autonomous mode keeps going without a new countdown: next goal as soon as idle.
    assert decisions[1][0] == pytest.approx(15.0)
    assert arbiter.mode is Mode.AUTONOMOUS


def test_operator_select_before_timeout_is_flown_and_countdown_restarts() -> None:
    arbiter, decisions = run([OperatorCommand(t=3.0, action=Action.SELECT, suggestion_id="s2")], until=30.0)
    assert decisions[0][0] == pytest.approx(3.0) and decisions[0][1].suggestion_id == "s2"
    assert decisions[0][1].origin == "operator_select"
    # Busy until 8 s, then idle shared mode: autonomy after another 10 s.
    assert decisions[1][0] == pytest.approx(18.0) and decisions[1][1].origin == "autonomous"


def test_select_overrides_autonomy_and_returns_to_shared() -> None:
    arbiter, decisions = run([OperatorCommand(t=12.0, action=Action.SELECT, rank=1)], until=20.0)
    assert decisions[0][1].origin == "autonomous"  # at 10 s
    t, override = decisions[1]
    assert t == pytest.approx(12.0) and override.suggestion_id == "s1"
    assert arbiter.mode is Mode.SHARED


def test_inject_goal_then_hold_resume_and_finish() -> None:
    goal = [5.0, 5.0, 31.0, 1.0]
    timeline = [
        OperatorCommand(t=2.0, action=Action.INJECT, goal=goal),
        OperatorCommand(t=4.0, action=Action.HOLD),
        OperatorCommand(t=40.0, action=Action.RESUME),
        OperatorCommand(t=45.0, action=Action.FINISH),
    ]
    arbiter, decisions = run(timeline, until=100.0)
    kinds = [(t, d.kind, d.origin) for t, d in decisions]
    assert kinds[0] == (2.0, DecisionKind.GO, "operator_inject")
    np.testing.assert_allclose(decisions[0][1].goal, goal)
    assert kinds[1] == (4.0, DecisionKind.HOLD, "operator")
    # Nothing while holding (well past the timeout), then finish at 45 s (resume at 40
    # restarted the countdown, so no autonomous goal in between).
    assert kinds[2] == (45.0, DecisionKind.FINISH, "operator")
    assert len(kinds) == 3 and arbiter.mode is Mode.FINISHED


def test_select_of_unknown_suggestion_is_refused_and_logged() -> None:
    arbiter, decisions = run([OperatorCommand(t=1.0, action=Action.SELECT, suggestion_id="nope")], until=5.0)
    assert decisions == []
    assert any(e.what == "refused" and "nope" in e.detail for e in arbiter.events)


def test_countdown_is_reported() -> None:
    arbiter = Arbiter(ArbiterSettings(timeout=10.0))
    arbiter.step(0.0, [], SUGGESTIONS, busy=False)
    assert arbiter.seconds_to_autonomy(4.0) == pytest.approx(6.0)


def test_scripted_timeline_file_and_its_errors(tmp_path: Path) -> None:
    path = tmp_path / "timeline.yaml"
    path.write_text("- {t: 5, action: select, rank: 0}\n- {t: 1, action: inject, goal: [1, 2, 30, 0]}\n")
    operator = ScriptedOperator.from_file(path)
    assert [c.action for c in operator.poll(2.0)] == [Action.INJECT]
    assert [c.action for c in operator.poll(10.0)] == [Action.SELECT]
    path.write_text("- {t: 5, action: dance}\n")
    with pytest.raises(ValueError, match=r"commands\[0\]: action: expected one of"):
        ScriptedOperator.from_file(path)
    path.write_text("- {t: 5, action: inject, goal: [1, 2]}\n")
    with pytest.raises(ValueError, match=r"commands\[0\].*goal"):
        ScriptedOperator.from_file(path)


def test_queue_operator_stamps_with_mission_time() -> None:
    operator = QueueOperator()
    operator.push("select", rank=0)
    operator.push("inject", goal=[1.0, 2.0])  # malformed: refused, not raised
    commands = operator.poll(12.5)
    assert len(commands) == 1 and commands[0].t == 12.5 and commands[0].operator == "console"


NEWER = [
    PresentedSuggestion(
        id=f"n{i}", rank=i, source="global", goal=np.array([0.0, float(i), 30.0, 0.0]), utility=0.9 - 0.1 * i
    )
    for i in range(2)
]


def _select_after_replacement(delay: float, goal_problem=None, grace: float = 5.0):
    """Present SUGGESTIONS, replace them by NEWER at t = 2 s, then select s1 ``delay`` s later."""
    arbiter = Arbiter(ArbiterSettings(timeout=100.0, select_grace=grace))
    assert arbiter.step(1.0, [], SUGGESTIONS, busy=False).kind is DecisionKind.NONE
    assert arbiter.step(2.0, [], NEWER, busy=False).kind is DecisionKind.NONE
    t = 2.0 + delay
    command = OperatorCommand(t=t, action=Action.SELECT, suggestion_id="s1", operator="console")
    return arbiter, arbiter.step(t, [command], NEWER, busy=False, goal_problem=goal_problem)


def test_select_of_a_just_replaced_suggestion_is_obeyed_while_its_goal_is_valid() -> None:
    asked: list[np.ndarray] = []

    def valid(goal: np.ndarray) -> None:
        asked.append(goal)
        return None

    arbiter, decision = _select_after_replacement(0.5, valid)
    assert decision.kind is DecisionKind.GO and decision.suggestion_id == "s1" and decision.origin == "operator_select"
    np.testing.assert_allclose(decision.goal, SUGGESTIONS[1].goal)
    np.testing.assert_allclose(asked[0], SUGGESTIONS[1].goal)  # the mission was asked about that goal
    assert any(e.what == "decision" and "s1" in e.detail and "still valid" in e.detail for e in arbiter.events)


def test_select_of_a_replaced_suggestion_is_refused_with_the_reason(caplog: pytest.LogCaptureFixture) -> None:
    # The mission says the goal is no longer valid (e.g. another vehicle claimed it).
    arbiter, decision = _select_after_replacement(0.5, lambda goal: "another vehicle chose a goal within 3 m")
    assert decision.kind is DecisionKind.NONE
    refused = [e.detail for e in arbiter.events if e.what == "refused"]
    assert refused and "s1" in refused[-1] and "another vehicle chose a goal within 3 m" in refused[-1]
    assert "another vehicle chose a goal" in caplog.text
    # Too late: past the grace period the old suggestion is not obeyed.
    arbiter, decision = _select_after_replacement(6.0)
    assert decision.kind is DecisionKind.NONE
    assert any(e.what == "refused" and "s1" in e.detail for e in arbiter.events)
    # No grace period: refused.
    arbiter, decision = _select_after_replacement(0.5, grace=0.0)
    assert decision.kind is DecisionKind.NONE
    with pytest.raises(ValueError, match="select_grace"):
        ArbiterSettings(select_grace=-1.0)
