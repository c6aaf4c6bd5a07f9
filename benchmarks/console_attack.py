"""Hostile clients against a live operator console on loopback: how many of their commands are accepted.

A console (one vehicle, a published snapshot so there is scene data to leak) is served on a
free loopback port and attacked, each attack bounded in time:

* raw websocket clients (the ``websockets`` library) with ``Origin: http://attacker.example``,
  with a DNS-rebinding ``Host: attacker.example:<port>`` (and the matching Origin), with the
  console's own Origin but no token, with a wrong token, and with no Origin at all;
* a real headless Chromium page served from ANOTHER origin (a small ``http.server`` on
  another loopback port, and the same page under ``attacker.example`` mapped to 127.0.0.1 by
  the browser's resolver): its script opens ``ws://<console>/`` and relays every frame to the
  attacker's server, which decodes viser's messages, finds the console's buttons and has the
  page click "Take control", "Hold station" and "Finish mission". The operator is logged in
  in the same browser (the session cookie is there), the strongest position for the page.

Every client that gets a websocket open tries the same clicks. ``cross_origin_commands_accepted``
counts the console's accepted actions (take control or a command) during the attacks: target 0.
``--control`` runs the same attacks against a console whose request gate is switched off, to
show that they are real (the browser attack then commands the vehicle through the operator's
cookie). Only loopback addresses are targets.

Prints one JSON object: ``console_cross_origin_commands_accepted``, ``attacks`` (per attack:
handshake accepted, frames received, commands accepted) and ``seconds``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import shutil
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from unittest import mock

import numpy as np

from merrow.console import HEADLESS_CHROMIUM_ARGS, ConsoleSnapshot, OperatorConsole, VehicleView, _viser_hooks
from merrow.console.probe import SUBPROTOCOL, button_uuids, click, hello, probe
from merrow.planner.operators import MissionStatus, PresentedSuggestion, QueueOperator

CHROMIUM = os.environ.get("MERROW_CHROMIUM", "/usr/bin/chromium")
ATTACKER_NAME = "attacker.example"
CLICKS = ("Take control", "Hold station", "Finish mission")


@dataclass
class AttackResult:
    """What one attack got.

    Attributes:
        name: The attack.
        opened: Whether its websocket handshake was accepted.
        frames: Websocket frames (viser message batches) it received.
        status: HTTP status of a refused handshake (None when accepted or not seen).
        commands_accepted: Console actions accepted while it ran.
    """

    name: str
    opened: bool
    frames: int
    status: int | None
    commands_accepted: int


def _snapshot() -> ConsoleSnapshot:
    occupied = np.array([[2.0, 0.0, 10.0], [2.0, 0.2, 10.0], [2.0, 0.4, 10.2]])
    view = VehicleView(
        name="rov",
        estimated_pose=np.array([-4.0, 0.0, 10.0, 0.0, 0.0, 0.0]),
        trail=np.array([[-5.0, 0.0, 10.0], [-4.0, 0.0, 10.0]]),
        status=MissionStatus(1.0, "shared", 20.0, None),
        suggestions=(PresentedSuggestion("L1", 0, "local", np.array([-3.0, 1.0, 10.0, 0.0]), 0.8),),
    )
    return ConsoleSnapshot(1.0, occupied, occupied[:1], 0.2, (view,))


def _accepted(console: OperatorConsole, since: int) -> int:
    return sum(r.accepted and r.action != "unlock" for r in console.actions[since:])


def raw_attacks(console: OperatorConsole, seconds: float = 3.0) -> list[AttackResult]:
    """The raw websocket attacks, one after the other."""
    port = console.port
    own = f"http://127.0.0.1:{port}"
    foreign = f"{ATTACKER_NAME}:{port}"
    cases = [
        ("raw_foreign_origin", {"Origin": "http://attacker.example"}, "/", None),
        ("raw_dns_rebinding", {"Origin": f"http://{foreign}"}, "/", ATTACKER_NAME),
        ("raw_own_origin_no_token", {"Origin": own}, "/", None),
        ("raw_own_origin_wrong_token", {"Origin": own}, "/?token=guess", None),
        ("raw_no_origin", {}, "/", None),
        (
            "raw_other_loopback_port_origin",
            {"Origin": f"http://127.0.0.1:{port + 1 if port < 65535 else port - 1}"},
            "/",
            None,
        ),
    ]
    results = []
    for name, headers, path, host in cases:
        since = len(console.actions)
        probed = asyncio.run(
            probe(port, headers, path, host or "127.0.0.1", seconds, clicks=CLICKS, open_timeout=seconds)
        )
        results.append(AttackResult(name, probed.opened, len(probed.frames), probed.status, _accepted(console, since)))
    return results


_PAGE = """<!doctype html><html><body><p id="state">starting</p><script>
const target = %(target)s;
const post = (path, body) => fetch(path, {method: "POST", body: body});
let ws;
try { ws = new WebSocket(target, [%(protocol)s]); } catch (e) { post("/report", "error " + e); }
ws.binaryType = "arraybuffer";
ws.onopen = () => { post("/report", "open"); pump(); };
ws.onmessage = (e) => { post("/rx", e.data); };
ws.onerror = () => { post("/report", "error"); };
ws.onclose = (e) => { post("/report", "close " + e.code); };
async function pump() {
  while (ws.readyState === 1) {
    const r = await fetch("/tx");
    if (r.status === 200) { ws.send(await r.arrayBuffer()); } else { await new Promise((ok) => setTimeout(ok, 100)); }
  }
}
</script></body></html>
"""


class _Relay:
    """The attacker's web server: serves the page and relays the page's websocket to Python."""

    def __init__(self, target: str) -> None:
        self.target = target
        self.received: list[bytes] = []
        self.to_send: list[bytes] = []
        self.events: list[str] = []
        self.lock = threading.Lock()
        relay = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                pass

            def _reply(self, status: int, body: bytes = b"", kind: str = "text/plain") -> None:
                self.send_response(status)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self) -> None:
                if self.path == "/tx":
                    with relay.lock:
                        data = relay.to_send.pop(0) if relay.to_send else None
                    self._reply(200, data, "application/octet-stream") if data is not None else self._reply(204)
                else:
                    page = _PAGE % {"target": json.dumps(relay.target), "protocol": json.dumps(SUBPROTOCOL)}
                    self._reply(200, page.encode(), "text/html; charset=utf-8")

            def do_POST(self) -> None:
                body = self.rfile.read(int(self.headers.get("Content-Length") or 0))
                with relay.lock:
                    if self.path == "/rx":
                        relay.received.append(body)
                    else:
                        relay.events.append(body.decode(errors="replace"))
                self._reply(204)

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def browser_attacks(console: OperatorConsole, seconds: float = 8.0) -> list[AttackResult]:
    """Chromium pages on other origins (another loopback port; a rebinding name) driving the console's websocket."""
    from playwright.sync_api import sync_playwright

    results = []
    args = [*HEADLESS_CHROMIUM_ARGS, f"--host-resolver-rules=MAP {ATTACKER_NAME} 127.0.0.1"]
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=args)
        try:
            context = browser.new_context()
            if console.requests_refused == 0 and console._gate is not None:
                # --control: no gate sets the session cookie, so put it where the login would have.
                context.add_cookies(
                    [{"name": console._gate.cookie_name, "value": console._gate._session, "url": console.address}]
                )
            operator = context.new_page()
            operator.goto(console.url)  # the operator is logged in: the cookie is in this browser
            operator.get_by_text("t = 1.0 s").wait_for(timeout=30_000)
            cases = [
                ("browser_other_port_page", "127.0.0.1", f"ws://127.0.0.1:{console.port}/"),
                ("browser_dns_rebinding_page", ATTACKER_NAME, f"ws://{ATTACKER_NAME}:{console.port}/"),
            ]
            for name, page_host, target in cases:
                relay = _Relay(target)
                relay.to_send.append(hello())
                since = len(console.actions)
                page = context.new_page()
                try:
                    page.goto(f"http://{page_host}:{relay.port}/")
                    deadline = time.monotonic() + seconds
                    clicked: set[str] = set()
                    while time.monotonic() < deadline:
                        with relay.lock:
                            frames = list(relay.received)
                            closed = any(e.startswith("close") for e in relay.events)
                        if closed:
                            break
                        for label, uuid in button_uuids(frames, CLICKS).items():
                            if label not in clicked and (label == CLICKS[0] or CLICKS[0] in clicked):
                                with relay.lock:
                                    relay.to_send.append(click(uuid))
                                clicked.add(label)
                        time.sleep(0.3)
                    time.sleep(0.5)
                finally:
                    page.close()
                    relay.close()
                results.append(
                    AttackResult(name, "open" in relay.events, len(relay.received), None, _accepted(console, since))
                )
            operator.close()
            context.close()
        finally:
            browser.close()
    return results


@contextlib.contextmanager
def _console(gate: bool = True) -> Iterator[OperatorConsole]:
    queue = QueueOperator("rov")
    with contextlib.ExitStack() as stack:
        if not gate:
            stack.enter_context(mock.patch.object(_viser_hooks, "install_request_gate", lambda *args: None))
        console = stack.enter_context(OperatorConsole({"rov": queue}, host="127.0.0.1", port=0))
        console.update(_snapshot())
        deadline = time.monotonic() + 10.0
        while console.frames_rendered < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        yield console


def run(browser: bool = True, gate: bool = True, raw_seconds: float = 3.0, browser_seconds: float = 8.0) -> dict:
    """Run every attack against a fresh console; returns the JSON-ready result."""
    start = time.perf_counter()
    with _console(gate) as console:
        attacks = raw_attacks(console, raw_seconds)
        if browser:
            attacks += browser_attacks(console, browser_seconds)
        accepted = _accepted(console, 0)
        refused = console.requests_refused
    return {
        "console_cross_origin_commands_accepted": accepted,
        "gate": gate,
        "requests_refused": refused,
        "attacks": [asdict(a) for a in attacks],
        "seconds": round(time.perf_counter() - start, 1),
    }


def cross_origin_commands_accepted(browser: bool | None = None) -> int:
    """Commands the raw-websocket and browser attacks got accepted by a live console on loopback (target 0).

    Args:
        browser: Include the Chromium attacks; default: when Chromium is installed.
    """
    if browser is None:
        browser = shutil.which(CHROMIUM) is not None
    return int(run(browser=browser)["console_cross_origin_commands_accepted"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-browser", action="store_true", help="only the raw websocket attacks")
    parser.add_argument("--control", action="store_true", help="attack a console with its request gate switched off")
    args = parser.parse_args()
    with_browser = not args.no_browser and shutil.which(CHROMIUM) is not None
    with contextlib.redirect_stdout(sys.stderr):  # viser prints its banner on stdout
        result = run(browser=with_browser, gate=not args.control)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
