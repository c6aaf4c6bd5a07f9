"""The operator console driven in headless Chromium (Debian's chromium, via playwright).

A fake mission feed (a cylinder-shaped map, two suggestions) is published to a console on
127.0.0.1; the page is clicked like an operator would, and the commands must arrive in
the vehicle's QueueOperator.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml
from playwright.sync_api import Browser, Locator, Page, sync_playwright

from merrow.config import load_mission
from merrow.console import HEADLESS_CHROMIUM_ARGS, AccessSettings, ConsoleSnapshot, OperatorConsole, VehicleView
from merrow.fleet import FleetRunner, run_live
from merrow.frames import wrap_angle
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.planner.operators import Action, MissionStatus, OperatorCommand, PresentedSuggestion, QueueOperator

CHROMIUM = os.environ.get("MERROW_CHROMIUM", "/usr/bin/chromium")
# .ci/run sets it, so CI fails instead of skipping when the browser is missing.
REQUIRE_BROWSER = os.environ.get("MERROW_REQUIRE_BROWSER", "") not in ("", "0")
NOTES_SCREENSHOT = Path("/work/notes/console.png")

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _snapshot(t: float, fleet: bool = False) -> ConsoleSnapshot:
    grid = np.mgrid[-3:3:0.2, -3:3:0.2, 10:20:0.2].reshape(3, -1).T
    occupied = grid[np.abs(np.hypot(grid[:, 0], grid[:, 1]) - 2.5) < 0.15]
    frontier = occupied[occupied[:, 2] < 10.3] + [0.0, 0.0, -0.2]
    # The vehicle south of a pile (radius 2.5 m, 10-20 m deep), looking north at it.
    suggestions = (
        PresentedSuggestion("L1", 0, "local", np.array([-5.5, 1.0, 15.0, 0.0]), 0.81),
        PresentedSuggestion("F2", 1, "frontier", np.array([0.0, -6.0, 11.0, np.pi / 2]), 0.64),
    )
    ends = np.column_stack([np.full(30, -2.4), np.linspace(-0.5, 2.5, 30), np.linspace(13.0, 17.0, 30)])
    view = VehicleView(
        name="rov",
        estimated_pose=np.array([-7.0, -1.0, 15.0, 0.0, 0.0, 0.2]),
        true_pose=np.array([-7.15, -1.05, 15.0, 0.0, 0.0, 0.2]),
        trail=np.array([[-12.0, -4.0, 13.0], [-10.0, -3.0, 14.0], [-8.5, -2.0, 14.8], [-7.0, -1.0, 15.0]]),
        planned_path=np.array([[-7.0, -1.0, 15.0, 0.2], [-6.2, 0.0, 15.0, 0.1], [-5.5, 1.0, 15.0, 0.0]]),
        trajectory=np.column_stack([np.linspace(-7.0, -5.5, 10), np.linspace(-1.0, 1.0, 10), np.full(10, 15.0)]),
        status=MissionStatus(t, "shared", 20.0 - t, None),
        suggestions=suggestions,
        suggestion_breakdowns={"L1": {"frontier": 0.9, "occupied": 0.4}, "F2": {"frontier": 0.7, "occupied": 0.2}},
        selected_rays=(np.tile([-5.5, 1.0, 15.0], (30, 1)), ends),
        sampling_box=(np.array([-11.0, -5.0, 13.0]), np.array([-3.0, 3.0, 17.0])),
        current_ned=np.array([0.3, 0.1, 0.0]),
        last_rejection=None,
    )
    mesh = trimesh.creation.cylinder(radius=2.45, height=10.0)
    mesh.apply_translation([0.0, 0.0, 15.0])
    views = (view,)
    if fleet:
        other = {
            **view.__dict__,
            "name": "rov2",
            "estimated_pose": np.array([7.0, 1.0, 15.0, 0.0, 0.0, np.pi]),
            "true_pose": None,
        }
        other["status"] = MissionStatus(t, "autonomous", None, np.array([6.0, 0.0, 15.0, np.pi]))
        views = (view, VehicleView(**other))
        # Access checks need no map: keep the software renderer's work small.
        return ConsoleSnapshot(t, occupied[:50], frontier[:10], 0.2, views, None)
    return ConsoleSnapshot(t, occupied, frontier, 0.2, views, mesh)


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    if not shutil.which(CHROMIUM):
        reason = f"no Chromium at {CHROMIUM}: apt-get install chromium, or set MERROW_CHROMIUM=/path/to/chromium"
        if REQUIRE_BROWSER:
            pytest.fail(f"MERROW_REQUIRE_BROWSER is set and {reason}", pytrace=False)
        pytest.skip(reason)
    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(executable_path=CHROMIUM, args=list(HEADLESS_CHROMIUM_ARGS))
        yield launched
        launched.close()


def _open(
    browser: Browser, console: OperatorConsole, width: int = 1280, height: int = 800, url: str | None = None
) -> Page:
    page = browser.new_page(viewport={"width": width, "height": height})
    page.goto(console.url if url is None else url)  # the token URL logs the page in
    page.get_by_text("t = 1.0 s").wait_for(timeout=20_000)
    return page


def _commands(queue: QueueOperator, count: int, timeout: float = 10.0) -> list[OperatorCommand]:
    received: list[OperatorCommand] = []
    deadline = time.monotonic() + timeout
    while len(received) < count and time.monotonic() < deadline:
        received += queue.poll(1.0)
        time.sleep(0.05)
    return received


def _field(page: Page, label: str) -> Locator:
    """The input(s) in the GUI row labelled ``label``."""
    return page.get_by_text(label, exact=True).locator("xpath=ancestor::div[2]").locator("input")


def _fill_goal(page: Page, goal: tuple[float, float, float, float]) -> None:
    inputs = _field(page, "Goal N E D (m)")
    assert inputs.count() == 3
    for i, value in enumerate(goal[:3]):
        inputs.nth(i).fill(str(value))
        inputs.nth(i).press("Tab")
    yaw = _field(page, "Goal yaw (deg)")
    yaw.fill(str(goal[3]))
    yaw.press("Tab")


def test_operator_selects_a_suggestion_and_injects_a_goal(browser: Browser, tmp_path: Path) -> None:
    queue = QueueOperator("rov")
    with OperatorConsole({"rov": queue}, port=0) as console:
        console.update(_snapshot(1.0))
        page = _open(browser, console)
        page.get_by_role("button", name="Take control").click()
        page.get_by_text("Controlling rov").wait_for(timeout=30_000)

        page.get_by_role("button", name="#1 frontier u=0.64 [F2]").click()
        page.get_by_text("utility 0.640").wait_for(timeout=30_000)
        page.get_by_role("button", name="Confirm selection").click()
        (select,) = _commands(queue, 1)
        assert select.action is Action.SELECT and select.suggestion_id == "F2"

        _fill_goal(page, (4.5, -2.0, 12.0, 90.0))
        page.get_by_role("button", name="Inject goal").click()
        (inject,) = _commands(queue, 1)
        assert inject.action is Action.INJECT
        np.testing.assert_allclose(inject.goal, [4.5, -2.0, 12.0, np.pi / 2], atol=1e-6)

        page.get_by_role("button", name="Hold station").click()
        (hold,) = _commands(queue, 1)
        assert hold.action is Action.HOLD

        # A rejected goal's reason from the mission shows on the page.
        rejected = _snapshot(2.0)
        view = rejected.vehicles[0]
        rejected = ConsoleSnapshot(
            2.0,
            rejected.occupied,
            rejected.frontier,
            0.2,
            (VehicleView(**{**view.__dict__, "last_rejection": "goal inside the structure"}),),
        )
        console.update(rejected)
        page.get_by_text("Last goal refused: goal inside the structure").wait_for(timeout=30_000)

        close = page.locator(".mantine-Notification-closeButton")
        for i in range(close.count()):
            close.nth(i).click()
        page.wait_for_timeout(1500)  # let the software renderer finish a frame
        page.screenshot(path=str(tmp_path / "console.png"))
        if NOTES_SCREENSHOT.parent.is_dir():
            page.screenshot(path=str(NOTES_SCREENSHOT))
        page.close()
    assert [r.action for r in console.actions if r.accepted] == ["take_control", "select", "inject", "hold"]
    assert (tmp_path / "console.png").stat().st_size > 10_000


def test_token_exclusive_control_and_vehicle_switch(browser: Browser) -> None:
    queues = {"rov": QueueOperator("rov"), "rov2": QueueOperator("rov2")}
    # A public view: the first browser sees the page without the token, and must enter it to command.
    with OperatorConsole(queues, port=0, token="tide-42", access_settings=AccessSettings(public_view=True)) as console:
        console.update(_snapshot(1.0, fleet=True))
        first = _open(browser, console, 960, 720, url=console.address)
        first.get_by_text("Locked").wait_for(timeout=30_000)
        first.get_by_role("button", name="Take control").click()
        first.get_by_role("button", name="Hold station").click()
        first.get_by_text("no operator token entered").first.wait_for(timeout=30_000)
        assert queues["rov"].poll(1.0) == []

        _field(first, "Operator token").fill("tide-42")
        first.get_by_role("button", name="Unlock").click()
        first.get_by_text("View-only: nobody controls rov").wait_for(timeout=30_000)
        first.get_by_role("button", name="Take control").click()
        first.get_by_text("Controlling rov").wait_for(timeout=30_000)
        # Every vehicle's mode and countdown is listed.
        first.get_by_text("autonomous").wait_for(timeout=30_000)

        second = _open(browser, console, 960, 720)  # with the token URL: unlocked at once
        second.get_by_text("controlled by another browser").wait_for(timeout=30_000)
        assert second.get_by_role("button", name="Unlock").count() == 0
        second.get_by_role("button", name="Finish mission").click()
        second.get_by_text("view-only").first.wait_for(timeout=30_000)
        # The second operator switches to the free vehicle and commands it.
        second.get_by_role("combobox", name="Vehicle").click()
        second.get_by_role("option", name="rov2").click()
        second.get_by_text("nobody controls rov2").wait_for(timeout=30_000)
        second.get_by_role("button", name="Take control").click()
        second.get_by_text("Controlling rov2").wait_for(timeout=30_000)
        second.get_by_role("button", name="Hold station").click()
        (hold,) = _commands(queues["rov2"], 1)
        assert hold.action is Action.HOLD

        first.get_by_role("button", name="Resume autonomy").click()
        (resume,) = _commands(queues["rov"], 1)
        assert resume.action is Action.RESUME
        second.close()
        first.close()
    refused = [r for r in console.actions if not r.accepted]
    assert [(r.action, r.vehicle) for r in refused] == [("take_control", "rov"), ("hold", "rov"), ("finish", "rov")]
    assert refused[-1].reason is not None and "view-only" in refused[-1].reason
    assert queues["rov"].poll(2.0) == [] and queues["rov2"].poll(2.0) == []


# The small pile of tests/test_mission.py; the operator is never timed out, and a
# suggestion can be confirmed up to 120 s of mission time after a newer cycle replaced
# it (the browser may be slow to click on a loaded machine).
SMALL_PILE = LAUNCH_CONFIGS_DIR / "scenarios" / "small_pile.yaml"


def _wait(predicate: Callable[[], bool], timeout: float, what: str, log: Callable[[], object] = lambda: "") -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}; {log()}"
        time.sleep(0.05)


def test_live_mission_select_and_inject_from_the_page(browser: Browser, tmp_path: Path) -> None:
    mission = {
        "kind": "mission",
        "name": "live",
        "scenario": str(SMALL_PILE),
        "time_limit": 2000.0,
        "autonomy": {"timeout": 1000.0, "cycle_period": 60.0, "select_grace": 120.0},
        "control": {"controller": "pd", "estimator": "truth"},
    }
    (tmp_path / "mission.yaml").write_text(yaml.safe_dump(mission))
    queue = QueueOperator("rov")
    fleet = FleetRunner(load_mission(tmp_path / "mission.yaml"), {"rov": queue})
    fleet.setup()
    engine = fleet.runners["rov"].engine
    stop = threading.Event()
    outcome: dict[str, object] = {}

    with OperatorConsole({"rov": queue}, port=0) as console:

        def live() -> None:
            try:
                outcome["metrics"] = run_live(fleet, console, speed=2.0, should_stop=stop.is_set)
            except BaseException as exc:  # reported by the test thread
                outcome["error"] = exc

        # Every suggestion the console presents, by id (ids are unique across cycles): a
        # newer cycle may replace the clicked one before the test reads it back.
        presented: dict[str, np.ndarray] = {}

        def record() -> None:
            while not stop.is_set():
                shown = console._shown
                if shown is not None:
                    presented.update({s.id: s.goal for s in shown.vehicles[0].suggestions})
                time.sleep(0.01)

        thread = threading.Thread(target=live, daemon=True)
        thread.start()
        recorder = threading.Thread(target=record, daemon=True)
        recorder.start()
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(console.url)
            page.get_by_text("t = ").first.wait_for(timeout=20_000)
            page.get_by_role("button", name="Take control").click()
            page.get_by_text("Controlling rov").wait_for(timeout=30_000)

            # The real mission's suggestions appear as rows; pick the lowest-ranked one.
            rows = page.get_by_role("button", name=re.compile(r"^#\d+ \w+ u=.*\[c\d+-"))
            rows.first.wait_for(timeout=30_000)
            rows.last.click()
            # The console names what was clicked (a newer cycle may have redrawn the rows).
            selected = page.get_by_text(re.compile(r"^Selected c\d+-\S+ \(#")).first
            selected.wait_for(timeout=30_000)
            suggestion_id = re.match(r"Selected (\S+) ", selected.inner_text()).group(1)
            goal = presented[suggestion_id]
            page.get_by_role("button", name="Confirm selection").click()
            _wait(
                lambda: any(origin == "operator_select" for _, _, origin in engine.state.goals),
                20.0,
                "the selected goal",
                lambda: engine.state.events[-6:],
            )
            selected = next(g for _, g, origin in engine.state.goals if origin == "operator_select")
            np.testing.assert_allclose(selected, goal, atol=1e-9)

            # Behind the start, away from the unknown shell the collision world keeps
            # around the structure's region.
            _fill_goal(page, (-5.0, -1.0, 8.5, 10.0))
            page.get_by_role("button", name="Inject goal").click()
            _wait(
                lambda: any(origin == "operator_inject" for _, _, origin in engine.state.goals),
                20.0,
                "the injected goal",
                lambda: engine.state.events[-6:],
            )
            injected = next(g for _, g, origin in engine.state.goals if origin == "operator_inject")
            # The goal lies in water no sensor has cleared: the vehicle flies towards it, facing it.
            edge = [e.detail for e in engine.state.events if e.what == "edge"]
            assert edge and "[-5.0, -1.0, 8.5" in edge[0]
            towards = np.array([-5.0, -1.0, 8.5]) - injected[:3]
            assert abs(wrap_angle(injected[3] - np.arctan2(towards[1], towards[0]))) < 0.05
            assert engine.state.active_origin == "operator_inject"
            np.testing.assert_allclose(engine.state.active_goal, injected)
            page.wait_for_timeout(1000)
            page.screenshot(path=str(tmp_path / "live_console.png"))
            if NOTES_SCREENSHOT.parent.is_dir():
                page.screenshot(path=str(NOTES_SCREENSHOT.with_name("console_live.png")))
            page.close()
        finally:
            stop.set()
            thread.join(timeout=30.0)
            recorder.join(timeout=5.0)
    assert "error" not in outcome, outcome.get("error")
    assert outcome["metrics"]["collisions"] == 0
    assert [r.action for r in console.actions if r.accepted] == ["take_control", "select", "inject"]
    assert console.frames_rendered >= 5
    assert (tmp_path / "live_console.png").stat().st_size > 10_000


_ATTACK_PAGE = """<!doctype html><html><body><script>
const ws = new WebSocket(%(target)s, [%(protocol)s]);
const events = [];
const report = (e) => { events.push(e); document.title = events.join(" "); };
ws.onopen = () => {
  report("open");
  // What a page would send to press a console button (any uuid: it never gets that far).
  ws.send(new Uint8Array([0x83, 0xa4, 0x74, 0x79, 0x70, 0x65, 0xb0]));
};
ws.onmessage = () => report("message");
ws.onerror = () => report("error");
ws.onclose = (e) => report("close" + e.code);
</script></body></html>
"""


class _AttackerSite:
    """A web page on another loopback origin whose script opens the console's websocket."""

    def __init__(self, target: str) -> None:
        import viser

        page = (
            _ATTACK_PAGE % {"target": json.dumps(target), "protocol": json.dumps(f"viser-v{viser.__version__}")}
        ).encode()

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                pass

            def do_GET(self) -> None:
                self.send_response(200)
                self.send_header("Content-Type", "text/html; charset=utf-8")
                self.send_header("Content-Length", str(len(page)))
                self.end_headers()
                self.wfile.write(page)

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def test_a_page_from_another_origin_cannot_command_the_console(browser: Browser) -> None:
    queue = QueueOperator("rov")
    with OperatorConsole({"rov": queue}, port=0) as console:
        console.update(_snapshot(1.0, fleet=True))
        context = browser.new_context()
        operator = context.new_page()
        operator.goto(console.url)  # the operator is logged in: this browser holds the session cookie
        operator.get_by_text("t = 1.0 s").wait_for(timeout=30_000)
        refused = console.requests_refused
        site = _AttackerSite(f"ws://127.0.0.1:{console.port}/")
        try:
            attacker = context.new_page()
            attacker.goto(site.url)
            attacker.wait_for_function("document.title.includes('close')", timeout=20_000)
            events = attacker.title().split()
        finally:
            site.close()
        context.close()
    assert "open" not in events and "message" not in events, events
    assert console.requests_refused == refused + 1
    assert queue.poll(10.0) == [] and not any(r.accepted for r in console.actions)
