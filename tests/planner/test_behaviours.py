"""Each behaviour of the mission tree, ticked on a real engine through its statuses, with the reason it gives."""

from __future__ import annotations

import numpy as np
import pytest
from py_trees.common import Status

from merrow.config import load_vehicle
from merrow.control.vehicle_model import VehicleModel
from merrow.frames import Pose
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.planner.arbitration import Mode
from merrow.planner.behaviours_cycle import RankSuggestions
from merrow.planner.engine import AutonomyEngine
from merrow.planner.lookahead import LookaheadSettings
from merrow.planner.mission_loop import FailsafeInForce
from merrow.planner.operators import Action, Operator, OperatorCommand, QueueOperator, ScriptedOperator
from merrow.planner.settings import AutonomySettings, MappingSettings, MotionSettings
from merrow.types import Bounds, CameraIntrinsics, DepthFrame, VehicleState

MODEL = VehicleModel(load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml"))
INTRINSICS = CameraIntrinsics.from_fov(16, 12, np.radians(80.0))
MOUNT = Pose([0.2, 0.0, 0.0])
START = np.array([0.0, 0.0, 5.0])
AUTONOMY = AutonomySettings(timeout=3.0, local_samples=10, global_samples=0)
MOTION = MotionSettings(lookahead=LookaheadSettings(enabled=False))


def _engine(
    operator: Operator | None = None, autonomy: AutonomySettings = AUTONOMY, motion: MotionSettings = MOTION
) -> AutonomyEngine:
    """An engine at (0, 0, 5) in a 14 x 14 x 6 m volume whose water within 3.5 m of the start is known free."""
    engine = AutonomyEngine(
        autonomy,
        MappingSettings(),
        motion,
        operator=operator if operator is not None else QueueOperator(),
        model=MODEL,
        intrinsics=INTRINSICS,
        camera_mount=MOUNT,
        bounds=Bounds(min=(-7.0, -7.0, 2.0), max=(7.0, 7.0, 8.0)),
        start=VehicleState(eta=np.array([*START, 0.0, 0.0, 0.0])),
        seed=3,
    )
    engine.map.mark_free_box(START, np.array([3.5, 3.5, 2.5]))
    return engine


def _wall(t: float, distance: float = 4.0) -> DepthFrame:
    """A frame of a wall ``distance`` m ahead of the camera at the start, facing north."""
    return DepthFrame(t, Pose([0.2, 0.0, 5.0]), INTRINSICS, np.full((12, 16), distance), 8.0)


def _ingest(engine: AutonomyEngine, frame: DepthFrame) -> None:
    engine.ingest_depth(frame, frame.camera_pose)


def _tick(engine: AutonomyEngine, t: float, offset: np.ndarray | None = None) -> None:
    """Tick at ``t`` with the vehicle on its reference (plus ``offset``)."""
    ref = engine.motion.reference(t)
    pose = ref.position if ref is not None else np.array([*engine.estimate.eta[:3], engine.estimate.eta[5]])
    position = pose[:3] + (offset if offset is not None else 0.0)
    engine.tick(t, VehicleState(eta=np.array([*position, 0.0, 0.0, pose[3]])))


def _node(engine: AutonomyEngine, name: str) -> tuple[Status, str]:
    node = next(n for n in engine.tree.root.iterate() if n.name == name)
    return node.status, node.feedback_message


GUARD = "failsafe in force"
PAUSE = "pause the mission"
FINISH = "finish requested or nothing worth seeing left"
TERMINATE = "terminate"
WORLD = "update map and collision world"
GENERATE = "generate viewpoint sets"
RANK = "rank and publish suggestions"
WAIT = "wait for operator or timeout"
PLAN = "plan"
REPLAN = "replan on failure"
EXECUTE = "execute and monitor"


def test_every_behaviour_is_set_up_with_the_engine_and_fails_loudly_without() -> None:
    rank = RankSuggestions()
    with pytest.raises(RuntimeError, match="before setup"):
        rank.tick_once()
    with pytest.raises(TypeError, match="engine"):
        rank.setup()  # type: ignore[call-arg]
    with pytest.raises(TypeError, match="engin"):
        rank.setup(engin=_engine())  # type: ignore[call-arg]
    engine = _engine()
    rank.setup(engine=engine)
    rank.tick_once()  # nothing generated yet: no cycle ran
    assert rank.status is Status.RUNNING and rank.feedback_message == "no cycle yet"


def test_the_collision_world_is_rebuilt_when_the_map_changed_and_the_period_passed() -> None:
    engine = _engine()
    _tick(engine, 0.0)
    status, why = _node(engine, WORLD)
    assert status is Status.SUCCESS and why == f"collision world rebuilt from map revision {engine.map.revision}"
    _tick(engine, 0.5)
    status, why = _node(engine, WORLD)
    assert status is Status.SUCCESS and "unchanged" in why
    _ingest(engine, _wall(0.5))
    period = engine.motion_settings.collision_update_period
    _tick(engine, period - 0.25)  # the map changed, the rebuild is not due yet
    status, why = _node(engine, WORLD)
    assert status is Status.RUNNING and why == f"map revision {engine.map.revision} is newer: next rebuild in 0.2 s"
    _tick(engine, period)
    status, why = _node(engine, WORLD)
    assert status is Status.SUCCESS and why == f"collision world rebuilt from map revision {engine.map.revision}"


def test_viewpoints_and_suggestions_report_what_the_cycle_found() -> None:
    engine = _engine()
    _ingest(engine, _wall(0.0))
    _tick(engine, 0.0)
    status, why = _node(engine, GENERATE)
    assert status is Status.SUCCESS and why == "cycle 1: 10 viewpoints can be flown to (local 10, global 0, frontier 0)"
    status, why = _node(engine, RANK)
    best = engine.state.cycles[-1].best_information
    assert best >= engine.autonomy.min_frontier_seen and engine.state.suggestions
    suggestions = len(engine.state.suggestions)
    assert status is Status.SUCCESS and why == f"cycle 1: {suggestions} suggestions, c1-local-0 sees {best}"
    _tick(engine, 0.5)
    status, why = _node(engine, GENERATE)
    assert status is Status.SUCCESS and why == "suggestions current: next cycle in 1.5 s"
    assert _node(engine, RANK)[0] is Status.SUCCESS and len(engine.state.cycles) == 1


def test_ranking_fails_when_no_suggestion_sees_enough_new_voxels() -> None:
    engine = _engine()  # nothing mapped: the local viewpoints see no frontier
    _tick(engine, 0.0)
    assert _node(engine, GENERATE)[0] is Status.SUCCESS and engine.state.suggestions
    status, why = _node(engine, RANK)
    assert status is Status.FAILURE
    assert why == "cycle 1: no suggestion sees 3 or more new voxels (1 of 4 uninformative cycles)"


def test_no_flyable_viewpoint_fails_generation_and_waiting_has_nothing_to_choose() -> None:
    engine = _engine(autonomy=AutonomySettings(timeout=3.0, local_samples=0, global_samples=0))
    _tick(engine, 0.0)
    status, why = _node(engine, GENERATE)
    assert status is Status.FAILURE and why == "cycle 1: no viewpoint can be flown to: nothing mapped yet"
    status, why = _node(engine, WAIT)
    assert status is Status.FAILURE and why == "idle with nothing to choose from: no suggestion is presented"
    assert _node(engine, RANK)[0] is Status.FAILURE and engine.state.suggestions == []


def test_the_wait_counts_down_to_autonomy_obeys_a_selection_and_holds() -> None:
    operator = QueueOperator()
    engine = _engine(operator)
    _ingest(engine, _wall(0.0))
    _tick(engine, 0.0)
    status, why = _node(engine, WAIT)
    assert status is Status.RUNNING and why == "waiting for operator: 3.0 s to autonomy (waited 0.0 s)"
    _tick(engine, 1.0)
    status, why = _node(engine, WAIT)
    assert status is Status.RUNNING and why == "waiting for operator: 2.0 s to autonomy (waited 1.0 s)"
    chosen = engine.state.suggestions[1].id
    operator.push("select", suggestion_id=chosen)
    _tick(engine, 1.5)
    assert _node(engine, WAIT) == (Status.SUCCESS, f"operator_select: {chosen}")
    status, why = _node(engine, PLAN)
    assert status is Status.SUCCESS and why.startswith(f"planned {chosen}: ")
    assert _node(engine, EXECUTE)[0] is Status.RUNNING
    operator.push("hold")
    _tick(engine, 2.0)
    assert _node(engine, WAIT) == (Status.RUNNING, "operator hold: holding station until resumed")
    assert engine.state.active_goal is None
    _tick(engine, 10.0)
    assert _node(engine, WAIT) == (Status.RUNNING, "operator hold: holding station until resumed")


def test_the_timeout_hands_the_choice_to_the_autonomy() -> None:
    engine = _engine()
    _ingest(engine, _wall(0.0))
    for t in np.arange(0.0, 3.5, 0.5):
        _tick(engine, float(t))
    best = engine.state.goals[-1]
    assert best[2] == "autonomous" and best[0] == pytest.approx(3.0)
    status, why = _node(engine, WAIT)
    assert status is Status.SUCCESS and why.startswith("autonomous: c2-")


def test_a_goal_inside_the_structure_is_refused_with_the_planner_reason() -> None:
    operator = QueueOperator()
    engine = _engine(operator)
    _ingest(engine, _wall(0.0))
    _tick(engine, 0.0)
    operator.push("inject", goal=[4.4, 0.0, 5.0, 0.0])  # in the wall
    _tick(engine, 0.5)
    assert _node(engine, WAIT) == (Status.SUCCESS, "operator_inject: operator goal")
    status, why = _node(engine, PLAN)
    assert status is Status.FAILURE and why.startswith("no path to operator goal: ") and "goal_in_collision" in why
    assert engine.state.last_rejection is not None and "goal_in_collision" in engine.state.last_rejection
    _tick(engine, 1.0)
    assert _node(engine, PLAN) == (Status.SUCCESS, "no goal to plan")


def test_execution_flies_settles_and_arrives() -> None:
    engine = _engine(motion=MotionSettings(lookahead=LookaheadSettings(enabled=False), arrival_timeout=4.0))
    _tick(engine, 0.0)
    assert _node(engine, EXECUTE) == (Status.SUCCESS, "idle: no goal is flown")
    assert engine.go(np.array([2.0, 0.0, 5.0, 0.0])) is None
    seen: list[tuple[Status, str]] = []
    t = 0.0
    while not engine.state.events[-1].what == "arrived" and t < 30.0:
        t += 0.5
        _tick(engine, t, np.array([0.0, 0.1, 0.0]))
        seen.append(_node(engine, EXECUTE))
    assert seen[0][0] is Status.RUNNING and seen[0][1].startswith("flying for 0.0 s: ")
    assert seen[-2][0] is Status.RUNNING and seen[-2][1].startswith(f"flying for {t - 1.0:.1f} s: ")
    assert seen[-1] == (Status.SUCCESS, "arrived at [2.0, 0.0, 5.0, 0.0]")


def test_a_goal_missed_after_its_retries_fails_execution() -> None:
    motion = MotionSettings(lookahead=LookaheadSettings(enabled=False), arrival_timeout=1.0, arrival_retries=1)
    engine = _engine(motion=motion)
    _tick(engine, 0.0)
    engine.go(np.array([2.0, 0.0, 5.0, 0.0]))
    seen: list[tuple[Status, str]] = []
    t = 0.0
    while engine.state.active_goal is not None and t < 60.0:
        t += 0.5
        _tick(engine, t, np.array([0.0, 1.0, 0.0]))
        seen.append(_node(engine, EXECUTE))
    assert (Status.RUNNING, "settling at the goal: 1.00 m and 0 deg off, 0.5 s left") in seen
    assert (Status.RUNNING, "retry 1 of 1: 1.00 m and 0 deg off") in seen
    status, why = seen[-1]
    assert status is Status.FAILURE and why.startswith("dropped: goal [2.0, 0.0, 5.0, 0.0] not reached: 1.00 m")
    assert engine.state.goals_dropped == 1


QUIET = AutonomySettings(timeout=1e6, local_samples=10, global_samples=0)  # no autonomy to cut in


def _monitor_stop(engine: AutonomyEngine) -> float:
    """Fly towards (3, 0, 5) and push the estimate 1.5 m off the reference; returns the stop's end time."""
    _tick(engine, 0.0)
    assert engine.go(np.array([3.0, 0.0, 5.0, 0.0])) is None
    ref = engine.motion.reference(2.5)
    assert ref is not None
    pushed = ref.position[:3] + np.array([0.0, 1.5, 0.0])
    moving = np.array([*ref.velocity[:3], 0.0, 0.0, 0.0])  # heading 0: body and world axes agree
    engine.monitor(2.5, VehicleState(eta=np.array([*pushed, 0.0, 0.0, 0.0]), nu=moving))
    assert engine.state.monitor_stops == 1 and engine.motion.trajectory is not None
    return engine.motion.trajectory.end_time


def test_after_a_monitor_stop_the_goal_is_planned_again_from_the_estimate() -> None:
    engine = _engine(autonomy=QUIET)
    _tick(engine, 0.0)
    assert _node(engine, REPLAN) == (Status.SUCCESS, "no monitor stop to recover from")
    end = _monitor_stop(engine)
    _tick(engine, 2.5)
    status, why = _node(engine, REPLAN)
    assert status is Status.RUNNING and why == f"monitor stop: braking, replanning in {end - 2.5:.1f} s"
    assert _node(engine, EXECUTE) == (Status.RUNNING, "the monitor's stop is being flown")
    _tick(engine, end + 0.5)
    assert _node(engine, REPLAN) == (Status.SUCCESS, "replanned to the goal from the estimate after a monitor stop")
    assert _node(engine, EXECUTE)[0] is Status.RUNNING


def test_a_goal_walled_off_during_a_monitor_stop_fails_the_replan() -> None:
    engine = _engine(autonomy=QUIET)
    end = _monitor_stop(engine)
    _tick(engine, 2.5)
    # While braking, the camera sees a wall at the goal (3, 0, 5), in water known free before.
    for _ in range(6):
        _ingest(engine, _wall(3.0, 2.8))
    _tick(engine, end + engine.motion_settings.collision_update_period)
    status, why = _node(engine, REPLAN)
    assert status is Status.FAILURE and why.startswith("goal dropped after a monitor stop: ")
    assert engine.state.active_goal is None


def test_the_mission_ends_on_low_information_and_on_the_operator_finish() -> None:
    blind = AutonomySettings(timeout=3.0, local_samples=0, global_samples=0, low_information_cycles=2)
    engine = _engine(autonomy=blind)
    for t in (0.0, 2.0):
        _tick(engine, t)
        status, why = _node(engine, FINISH)
        assert status is Status.FAILURE and why == f"mission goes on: {int(t / 2)} of 2 uninformative cycles"
    _tick(engine, 2.5)
    why = "no structure in view: nothing has been mapped"
    assert _node(engine, FINISH) == (Status.SUCCESS, why)
    assert _node(engine, TERMINATE) == (Status.SUCCESS, f"{why}: holding station")
    assert engine.state.finished and engine.tree.root.status is Status.SUCCESS

    operator = QueueOperator()
    engine = _engine(operator)
    _tick(engine, 0.0)
    engine.go(np.array([3.0, 0.0, 5.0, 0.0]))
    _tick(engine, 3.0)
    operator.push("finish")
    _tick(engine, 3.5)
    assert engine.state.finished and _node(engine, WAIT) == (Status.SUCCESS, "operator finished the mission")
    _tick(engine, 4.0)
    assert _node(engine, FINISH) == (Status.SUCCESS, "operator finished the mission")
    status, why = _node(engine, TERMINATE)
    assert status is Status.RUNNING and why.startswith("operator finished the mission: braking, ")
    assert engine.tree.root.status is Status.RUNNING
    trajectory = engine.motion.trajectory
    assert trajectory is not None
    _tick(engine, trajectory.end_time)
    assert _node(engine, TERMINATE) == (Status.SUCCESS, "operator finished the mission: holding station")


def test_the_failsafe_guard_pauses_the_mission_and_resumes_it_on_recovery() -> None:
    operator = QueueOperator()
    engine = _engine(operator)
    _ingest(engine, _wall(0.0))
    _tick(engine, 0.0)
    assert _node(engine, GUARD) == (Status.FAILURE, "no failsafe in force")
    operator.push("select", rank=0)
    _tick(engine, 0.5)
    assert engine.state.active_goal is not None and _node(engine, EXECUTE)[0] is Status.RUNNING
    cycles = len(engine.state.cycles)
    lost = FailsafeInForce("hold", ("operator_lost",), since=0.8)
    for t in (1.0, 1.5, 6.0):
        engine.tick(t, engine.estimate, lost)
        assert _node(engine, GUARD) == (Status.SUCCESS, f"hold for operator_lost ({t - 0.8:.1f} s)")
        paused = f"hold for operator_lost ({t - 0.8:.1f} s): no new goals until it recovers"
        assert _node(engine, PAUSE) == (Status.RUNNING, paused)
        assert {_node(engine, n)[0] for n in (WORLD, GENERATE, WAIT, EXECUTE)} == {Status.INVALID}
    assert engine.state.active_goal is None and engine.motion.trajectory is not None  # braking to a hold
    assert len(engine.state.cycles) == cycles  # no suggestion cycle while paused
    _tick(engine, 6.5)
    assert _node(engine, GUARD) == (Status.FAILURE, "no failsafe in force")
    assert _node(engine, PAUSE)[0] is Status.INVALID
    assert len(engine.state.cycles) == cycles + 1  # fresh suggestions from where the vehicle is
    # the operator could not choose while paused: a full countdown, not one that ran out meanwhile
    assert _node(engine, WAIT) == (Status.RUNNING, "waiting for operator: 3.0 s to autonomy (waited 0.0 s)")
    log = [e.detail for e in engine.state.events if e.what == "failsafe"]
    assert log == ["mission paused: hold for operator_lost (0.2 s)", "mission resumed: the failsafe recovered"]


def _phase(engine: AutonomyEngine) -> str:
    """The tree's state in one word, from its leaves' statuses."""
    status = {n.name: n.status for n in engine.tree.root.iterate()}
    if status[FINISH] is Status.SUCCESS:
        return "finished" if status[TERMINATE] is Status.SUCCESS else "stopping"
    if status[EXECUTE] is Status.RUNNING:
        return f"executing {engine.state.active_origin}"
    if status[WAIT] is Status.RUNNING:
        return "waiting"
    return "idle"


def test_a_scripted_operator_timeline_gives_the_expected_sequence_of_tree_states() -> None:
    timeline = [OperatorCommand(1.0, Action.SELECT, rank=0), OperatorCommand(20.0, Action.FINISH)]
    engine = _engine(ScriptedOperator(timeline))
    _ingest(engine, _wall(0.0))
    phases: list[tuple[float, str]] = []
    countdown: list[str] = []
    for t in np.arange(0.0, 22.0, 0.5):
        _tick(engine, float(t))
        phase = _phase(engine)
        if not phases or phases[-1][1] != phase:
            phases.append((float(t), phase))
        if phase == "waiting" and phases[-1][0] > 1.0:
            countdown.append(_node(engine, WAIT)[1].split(" s to autonomy")[0].split(": ")[1])
    assert [p for _, p in phases] == [
        "waiting",  # the countdown runs from the first cycle on
        "executing operator_select",  # the selection at 1 s
        "idle",  # arrived
        "waiting",
        "executing autonomous",  # nobody chose within the timeout
        "idle",  # the finish at 20 s: braking to a hold
        "finished",
    ]
    arrived = next(e.t for e in engine.state.events if e.what == "arrived")
    start = phases[3][0]
    assert phases[1][0] == 1.0 and start == arrived + 0.5  # the countdown starts once the vehicle is idle
    assert phases[4][0] == start + engine.autonomy.timeout
    assert countdown == [f"{engine.autonomy.timeout - k * 0.5:.1f}" for k in range(len(countdown))]
    assert [origin for _, _, origin in engine.state.goals] == ["operator_select", "autonomous"]
    assert phases[5][0] == 20.0 and engine.state.finish_reason == "operator finished the mission"
    assert engine.arbiter.mode is Mode.FINISHED and engine.tree.root.status is Status.SUCCESS
