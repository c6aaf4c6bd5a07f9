"""Operator console logic without a browser: access control, actions, NED -> z-up."""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from merrow.console import (
    AccessSettings,
    ConsoleAccess,
    ConsoleSettings,
    ConsoleSnapshot,
    OperatorConsole,
    VehicleView,
    depth_colors,
    goal_from_zup,
    is_loopback,
    pose_to_zup,
    vehicle_scene,
)
from merrow.console.probe import probe
from merrow.console.scene import share_colour, status_table
from merrow.frames import rotation_matrix
from merrow.planner.operators import Action, MissionStatus, PresentedSuggestion, QueueOperator


def _view(name: str = "rov") -> VehicleView:
    suggestions = (
        PresentedSuggestion("L1", 0, "local", np.array([6.0, 0.0, 15.0, np.pi]), 0.8),
        PresentedSuggestion("F2", 1, "frontier", np.array([0.0, 6.0, 12.0, -np.pi / 2]), 0.6),
    )
    return VehicleView(
        name=name,
        estimated_pose=np.array([7.0, 1.0, 15.0, 0.0, 0.0, 0.5]),
        true_pose=np.array([7.1, 1.0, 15.0, 0.0, 0.0, 0.5]),
        trail=np.array([[9.0, 2.0, 15.0], [8.0, 1.5, 15.0], [7.0, 1.0, 15.0]]),
        planned_path=np.array([[7.0, 1.0, 15.0, 0.5], [6.0, 0.0, 15.0, 3.1]]),
        status=MissionStatus(3.0, "shared", 12.0, None),
        suggestions=suggestions,
        suggestion_breakdowns={"L1": {"frontier": 0.9}},
        sampling_box=(np.array([3.0, -3.0, 13.0]), np.array([11.0, 5.0, 17.0])),
        current_ned=np.array([0.3, 0.0, 0.0]),
    )


def test_commands_reach_the_vehicle_queue_only_from_its_controller() -> None:
    queue = QueueOperator("rov")
    access = ConsoleAccess({"rov": queue})
    access.set_time(12.5)
    refused = access.command(1, "rov", Action.HOLD)
    assert not refused.accepted and "take control" in refused.reason
    assert queue.poll(0.0) == []

    assert access.take_control(1, "rov").accepted
    assert access.command(1, "rov", Action.SELECT, suggestion_id="F2").accepted
    assert access.command(1, "rov", "inject", goal=[1.0, 2.0, 3.0, 0.5]).accepted
    for action in (Action.HOLD, Action.RESUME, Action.FINISH):
        assert access.command(1, "rov", action).accepted
    commands = queue.poll(20.0)
    assert [c.action for c in commands] == [Action.SELECT, Action.INJECT, Action.HOLD, Action.RESUME, Action.FINISH]
    assert commands[0].suggestion_id == "F2"
    np.testing.assert_allclose(commands[1].goal, [1.0, 2.0, 3.0, 0.5])
    log = access.actions
    assert [r.action for r in log] == ["hold", "take_control", "select", "inject", "hold", "resume", "finish"]
    assert all(r.t == 12.5 for r in log) and not log[0].accepted


def test_bad_goals_and_unknown_vehicles_are_refused_and_logged() -> None:
    queue = QueueOperator()
    access = ConsoleAccess({"rov": queue})
    access.take_control(3, "rov")
    assert "finite goal" in access.command(3, "rov", Action.INJECT, goal=[1.0, np.nan, 0.0, 0.0]).reason
    assert "finite goal" in access.command(3, "rov", Action.INJECT, goal=[1.0, 2.0]).reason
    assert "unknown vehicle" in access.command(3, "auv", Action.HOLD).reason
    assert "unknown action" in access.command(3, "rov", "dance").reason
    assert queue.poll(1.0) == []
    assert sum(not r.accepted for r in access.actions) == 4


def test_token_must_be_entered_before_commands_are_accepted() -> None:
    queue = QueueOperator()
    now = [0.0]
    access = ConsoleAccess({"rov": queue}, token="s3cret", clock=lambda: now[0])
    assert access.token_required and not access.is_authenticated(7)
    assert access.take_control(7, "rov").reason == "no operator token entered"
    assert access.command(7, "rov", Action.FINISH).reason == "no operator token entered"
    assert not access.unlock(7, "wrong", "10.0.0.7")
    assert not access.unlock(7, "s3cret", "10.0.0.7").checked  # too early after a wrong one
    now[0] = 0.6
    assert access.unlock(7, "s3cret", "10.0.0.7")
    assert access.take_control(7, "rov").accepted
    assert access.command(7, "rov", Action.FINISH).accepted
    assert [c.action for c in queue.poll(1.0)] == [Action.FINISH]
    refused = [r for r in access.actions if not r.accepted]
    assert [r.action for r in refused] == ["take_control", "finish", "unlock", "unlock"]
    # A reconnecting browser must enter the token again.
    access.disconnect(7)
    assert not access.is_authenticated(7)
    access.authenticate(8, "10.0.0.8")  # presented the session cookie when it connected
    assert access.is_authenticated(8)


def test_one_controlling_client_per_vehicle() -> None:
    a, b = QueueOperator("a"), QueueOperator("b")
    access = ConsoleAccess({"a": a, "b": b})
    assert access.take_control(1, "a").accepted
    second = access.take_control(2, "a")
    assert not second.accepted and "view-only" in second.reason
    assert "view-only" in access.command(2, "a", Action.HOLD).reason
    assert access.take_control(2, "b").accepted  # another vehicle is free
    assert access.command(2, "b", Action.HOLD).accepted
    access.disconnect(1)
    assert access.controller("a") is None
    assert access.take_control(2, "a").accepted
    assert not access.release_control(1, "a").accepted
    assert access.release_control(2, "a").accepted and access.controller("a") is None
    assert [c.action for c in a.poll(1.0)] == [] and [c.action for c in b.poll(1.0)] == [Action.HOLD]


def test_every_console_has_a_token_from_code_the_environment_or_a_new_one(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("MERROW_CONSOLE_TOKEN", raising=False)
    operators = {"rov": QueueOperator()}
    generated = OperatorConsole(operators)
    assert generated.access.token_required and generated.token_source == "generated"
    assert len(generated._token) >= 40 and generated._token != OperatorConsole(operators)._token
    assert OperatorConsole(operators, host="0.0.0.0").access.token_required
    monkeypatch.setenv("MERROW_CONSOLE_TOKEN", "from-env")
    console = OperatorConsole(operators, host="192.168.1.20")
    assert console.token_source == "environment" and console.access.unlock(1, "from-env")
    with pytest.raises(ValueError, match="token"):
        OperatorConsole(operators, token="two words")
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("rov-console.local")


def test_pose_conversion_ned_to_zup() -> None:
    # North, east, 5 m deep, heading east.
    position, wxyz = pose_to_zup([10.0, 2.0, 5.0, 0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(position, [2.0, 10.0, -5.0])
    w, x, y, z = wxyz
    rotation = Rotation.from_quat([x, y, z, w]).as_matrix()
    np.testing.assert_allclose(rotation[:, 0], [1.0, 0.0, 0.0], atol=1e-12)  # forward = east (+x z-up)
    np.testing.assert_allclose(rotation[:, 2], [0.0, 0.0, 1.0], atol=1e-12)  # FLU up = z-up
    # Positive pitch (SNAME) raises the nose: heading north, the forward axis tilts up.
    _, wxyz = pose_to_zup([0.0, 0.0, 0.0, 0.0, 0.3, 0.0])
    w, x, y, z = wxyz
    forward = Rotation.from_quat([x, y, z, w]).as_matrix()[:, 0]
    assert rotation_matrix([0.0, 0.3, 0.0])[2, 0] < 0  # NED: negative z is up
    np.testing.assert_allclose(forward, [0.0, np.cos(0.3), np.sin(0.3)], atol=1e-12)


@pytest.mark.parametrize("goal", [[1.0, -2.0, 30.0, 0.0], [5.0, 4.0, 2.0, 2.5], [-3.0, 0.5, 10.0, -1.2]])
def test_goal_round_trip_through_the_viewer(goal: list[float]) -> None:
    eta = np.array([goal[0], goal[1], goal[2], 0.0, 0.0, goal[3]])
    np.testing.assert_allclose(goal_from_zup(*pose_to_zup(eta)), goal, atol=1e-9)


def test_vehicle_scene_converts_everything_it_draws() -> None:
    scene = vehicle_scene(_view())
    np.testing.assert_allclose(scene.estimated[0], [1.0, 7.0, -15.0])
    assert scene.trail.shape == (2, 2, 3)
    np.testing.assert_allclose(scene.trail[0], [[2.0, 9.0, -15.0], [1.5, 8.0, -15.0]])
    np.testing.assert_allclose(scene.path_points, [[1.0, 7.0, -15.0], [0.0, 6.0, -15.0]])
    centre, dims = scene.sampling_box
    np.testing.assert_allclose(centre, [1.0, 7.0, -15.0])
    np.testing.assert_allclose(dims, [8.0, 8.0, 4.0])
    arrow = scene.current_arrow[0]
    np.testing.assert_allclose(arrow[1] - arrow[0], [0.0, 1.2, 0.0])  # 0.3 m/s north * 4 m per m/s
    assert [s.id for s in scene.suggestions] == ["L1", "F2"]
    np.testing.assert_allclose(scene.suggestions[1].position, [6.0, 0.0, -12.0])
    assert scene.rays is None and scene.trajectory is None


def test_depth_colours_run_from_shallow_to_deep() -> None:
    colors = depth_colors(np.array([10.0, 20.0, 15.0]), "viridis")
    assert colors.shape == (3, 3) and colors.dtype == np.uint8
    assert not np.array_equal(colors[0], colors[1])
    np.testing.assert_array_equal(
        depth_colors(np.array([10.0, 20.0]), "viridis"), depth_colors(np.array([0.0, 5.0]), "viridis")
    )
    assert depth_colors(np.zeros(0)).shape == (0, 3)


def test_snapshots_reject_bad_shapes_with_the_field_name() -> None:
    with pytest.raises(ValueError, match="occupied"):
        ConsoleSnapshot(0.0, np.zeros((4, 2)), np.zeros((0, 3)), 0.2, ())
    with pytest.raises(ValueError, match="resolution"):
        ConsoleSnapshot(0.0, np.zeros((0, 3)), np.zeros((0, 3)), 0.0, ())
    with pytest.raises(ValueError, match="estimated_pose"):
        VehicleView("rov", np.zeros(4))
    with pytest.raises(ValueError, match="unique"):
        ConsoleSnapshot(0.0, np.zeros((0, 3)), np.zeros((0, 3)), 0.2, (_view(), _view()))


def _draw(console: OperatorConsole, snapshot: ConsoleSnapshot) -> None:
    """Publish and wait until the render thread has drawn it."""
    before = console.frames_rendered
    console.update(snapshot)
    deadline = time.monotonic() + 10.0
    while console.frames_rendered == before and time.monotonic() < deadline:
        time.sleep(0.01)
    assert console.frames_rendered == before + 1


def test_console_serves_and_draws_snapshots_of_a_fleet(caplog: pytest.LogCaptureFixture) -> None:
    operators = {"a": QueueOperator(), "b": QueueOperator()}
    console = OperatorConsole(operators, port=0)
    with pytest.raises(RuntimeError, match="setup"):
        console.update(ConsoleSnapshot(0.0, np.zeros((0, 3)), np.zeros((0, 3)), 0.2, (_view("a"),)))
    with console:
        assert console.port > 0
        rng = np.random.default_rng(0)
        for k in range(2):
            _draw(
                console,
                ConsoleSnapshot(
                    float(k), rng.uniform(-5, 5, (2000, 3)), rng.uniform(-5, 5, (100, 3)), 0.2, (_view("a"), _view("b"))
                ),
            )
        # Fewer suggestions, no sampling box, no trail: slots and lines are hidden, not left stale.
        shrunk = VehicleView(
            **{
                **_view("b").__dict__,
                "suggestions": _view().suggestions[:1],
                "sampling_box": None,
                "trail": np.zeros((0, 3)),
            }
        )
        _draw(console, ConsoleSnapshot(3.0, np.zeros((0, 3)), np.zeros((0, 3)), 0.2, (_view("a"), shrunk)))
        _draw(console, ConsoleSnapshot(4.0, np.zeros((0, 3)), np.zeros((0, 3)), 0.2, (_view("a"), _view("b"))))
        with pytest.raises(TypeError, match="ConsoleSnapshot"):
            console.update("not a snapshot")  # type: ignore[arg-type]
        assert console._server is not None and console._server.request_share_url() is None
    assert not [r for r in caplog.records if r.levelname == "ERROR"], [r.getMessage() for r in caplog.records]
    assert any("share URL" in r.getMessage() for r in caplog.records)


def test_console_draws_at_most_its_rate_and_says_when_it_is_ready() -> None:
    console = OperatorConsole({"rov": QueueOperator()}, port=0, settings=ConsoleSettings(max_rate_hz=0.2))
    with console:
        assert console.ready()
        empty = np.zeros((0, 3))
        _draw(console, ConsoleSnapshot(0.0, empty, empty, 0.2, (_view(),)))
        assert not console.ready()  # 5 s period
        console.update(ConsoleSnapshot(1.0, empty, empty, 0.2, (_view(),)))
        time.sleep(0.3)
        assert console.frames_rendered == 1
    with pytest.raises(ValueError, match="max_rate_hz"):
        ConsoleSettings(max_rate_hz=0.0)


def test_a_moving_vehicle_moves_its_nodes_instead_of_making_new_ones(monkeypatch: pytest.MonkeyPatch) -> None:
    with OperatorConsole({"rov": QueueOperator()}, port=0) as console:
        empty = np.zeros((0, 3))
        _draw(console, ConsoleSnapshot(0.0, empty, empty, 0.2, (_view(),)))
        assert console._server is not None
        scene = console._server.scene
        made: list[str] = []
        for method in ("add_box", "add_arrows", "add_label", "add_line_segments"):
            original = getattr(scene, method)

            def counting(name: str, *args: object, _original=original, **kwargs: object) -> object:
                made.append(name)
                return _original(name, *args, **kwargs)

            monkeypatch.setattr(scene, method, counting)
        base = _view()
        for k in range(1, 6):
            shift = np.array([0.3 * k, 0.0, 0.0])
            box = (base.sampling_box[0] + shift, base.sampling_box[1] + shift)
            moved = VehicleView(
                **{
                    **base.__dict__,
                    "estimated_pose": base.estimated_pose + np.r_[shift, 0.0, 0.0, 0.0],
                    "sampling_box": box,
                }
            )
            _draw(console, ConsoleSnapshot(float(k), empty, empty, 0.2, (moved,)))
        # Same box size, same current, same suggestions: everything was moved, nothing made.
        assert made == []
        box_handle = console._drawn["/vehicles/rov/sampling_box"]
        np.testing.assert_allclose(box_handle.position, vehicle_scene(moved).sampling_box[0], atol=1e-6)  # type: ignore[attr-defined]
        # A different current is a new arrow.
        _draw(
            console,
            ConsoleSnapshot(
                6.0, empty, empty, 0.2, (VehicleView(**{**moved.__dict__, "current_ned": np.array([0.0, 0.4, 0.0])}),)
            ),
        )
        assert made == ["/vehicles/rov/current"]


def test_the_console_shows_the_live_behaviour_tree_with_status_and_feedback() -> None:
    tree = (
        (0, "mission", "RUNNING", ""),
        (1, "explore", "RUNNING", "wait for operator or timeout: waiting for operator: 12.3 s to autonomy"),
        (2, "wait for operator or timeout", "RUNNING", "waiting for operator: 12.3 s to autonomy"),
    )
    view = VehicleView(**{**_view().__dict__, "behaviour_tree": tree})
    queue = QueueOperator("rov")
    settings = AccessSettings(public_view=True)
    with OperatorConsole({"rov": queue}, port=0, token="tide-4242-secret", access_settings=settings) as console:
        _draw(console, ConsoleSnapshot(1.0, np.zeros((0, 3)), np.zeros((0, 3)), 0.2, (view,)))
        result = asyncio.run(probe(console.port, {"Origin": console.address}, seconds=1.5, clicks=()))
    assert result.error is None, result.error
    shown = repr(result.messages())
    assert "  wait for operator or timeout [RUNNING]: waiting for operator: 12.3 s to autonomy" in shown
    assert "mission [RUNNING]" in shown


def test_a_fleet_s_frontier_is_drawn_in_the_colour_of_each_vehicle_s_share(monkeypatch: pytest.MonkeyPatch) -> None:
    frontier = np.array([[0.0, 0.0, 10.0], [1.0, 0.0, 10.0], [2.0, 0.0, 10.0]])
    with pytest.raises(ValueError, match="frontier_owner"):
        ConsoleSnapshot(0.0, np.zeros((0, 3)), frontier, 0.2, (_view("a"), _view("b")), None, np.array([0, 1, 2]))
    with OperatorConsole({"a": QueueOperator(), "b": QueueOperator()}, port=0) as console:
        assert console._server is not None
        scene = console._server.scene
        clouds: dict[str, np.ndarray] = {}
        lines: dict[str, tuple[int, ...]] = {}
        add_cloud, add_lines = scene.add_point_cloud, scene.add_line_segments

        def cloud(name: str, points: np.ndarray, colors: object, **kwargs: object) -> object:
            clouds[name] = np.broadcast_to(np.asarray(colors), (len(points), 3)).copy()
            return add_cloud(name, points, colors, **kwargs)  # type: ignore[arg-type]

        def segments(name: str, points: np.ndarray, colors: object, **kwargs: object) -> object:
            lines[name] = tuple(np.asarray(colors).reshape(-1)[:3].tolist())
            return add_lines(name, points, colors, **kwargs)  # type: ignore[arg-type]

        monkeypatch.setattr(scene, "add_point_cloud", cloud)
        monkeypatch.setattr(scene, "add_line_segments", segments)
        views = (_view("a"), _view("b"))
        _draw(console, ConsoleSnapshot(0.0, np.zeros((0, 3)), frontier, 0.2, views, None, np.array([1, 0, 1])))
        a, b = share_colour(0)[1], share_colour(1)[1]
        assert a != b
        assert [tuple(c) for c in clouds["/map/frontier"]] == [b, a, b]
        assert lines["/vehicles/a/trail"] == a and lines["/vehicles/b/trail"] == b
        # The shares change, the voxels do not: the frontier is drawn again in the new colours.
        _draw(console, ConsoleSnapshot(1.0, np.zeros((0, 3)), frontier, 0.2, views, None, np.array([0, 0, 1])))
        assert [tuple(c) for c in clouds["/map/frontier"]] == [a, a, b]
    shares = ConsoleSnapshot(1.0, np.zeros((0, 3)), frontier, 0.2, views, None, np.array([0, 0, 1]))
    table = status_table(shares, "b").splitlines()
    assert table[2].endswith("frontier share (trail colour) |")
    assert table[4] == f"| a | shared | 12 s | {share_colour(0)[0]}: 2 |"
    assert table[5] == f"| b (you) | shared | 12 s | {share_colour(1)[0]}: 1 |"
    assert "frontier share" not in status_table(ConsoleSnapshot(1.0, np.zeros((0, 3)), frontier, 0.2, views), None)
