"""Who may see and command the console: Host/Origin decisions, token rate limits, token files, hostile clients.

The live tests attack a console on a free loopback port with raw websocket clients (the
``websockets`` library): a foreign Origin, a DNS-rebinding Host, the right Origin without
the token, a wrong token; none may open the websocket (so none gets scene data) nor get a
command accepted.
"""

from __future__ import annotations

import asyncio
import logging
import re
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from email.message import Message
from pathlib import Path

import numpy as np
import pytest
import viser
from typer.testing import CliRunner
from websockets.datastructures import Headers
from websockets.http11 import Request

from merrow.cli import app
from merrow.console import (
    AccessSettings,
    ConsoleSecurityError,
    ConsoleSnapshot,
    OperatorConsole,
    OriginPolicy,
    TokenGuard,
    VehicleView,
    _viser_hooks,
    load_token,
    read_token_file,
)
from merrow.console.probe import probe
from merrow.planner.operators import MissionStatus, PresentedSuggestion, QueueOperator


def test_host_and_origin_must_be_the_served_address_on_loopback() -> None:
    policy = OriginPolicy("127.0.0.1", 8080)
    for host in ("127.0.0.1:8080", "localhost:8080", "[::1]:8080", "LOCALHOST:8080", "localhost.:8080"):
        assert policy.host_allowed(host), host
    for host in (
        "attacker.example:8080",
        "127.0.0.1:8081",
        "127.0.0.1",
        "127.0.0.2:8080",
        "",
        None,
        "evil@127.0.0.1:8080",
        "127.0.0.1:8080/x",
    ):
        assert not policy.host_allowed(host), host
    assert policy.origin_allowed("http://127.0.0.1:8080") and policy.origin_allowed("http://localhost:8080")
    for origin in (
        "http://attacker.example",
        "http://127.0.0.1:9000",
        "https://127.0.0.1:8080",
        "null",
        "",
        None,
        "file://",
    ):
        assert not policy.origin_allowed(origin), origin
    assert policy.refusal("127.0.0.1:8080", "http://127.0.0.1:8080", websocket=True) is None
    assert "Origin" in policy.refusal("127.0.0.1:8080", None, websocket=True)
    assert policy.refusal("127.0.0.1:8080", None, websocket=False) is None  # a navigation
    assert "Host" in policy.refusal(
        "attacker.example:8080", "http://attacker.example:8080", websocket=True
    )  # DNS rebinding
    assert "Origin" in policy.refusal("127.0.0.1:8080", "http://attacker.example", websocket=False)
    assert policy.served_origin == "http://127.0.0.1:8080"


def test_host_and_origin_on_other_binds_and_behind_a_proxy() -> None:
    lan = OriginPolicy("192.168.1.20", 8080, ("https://console.example.org",))
    assert lan.host_allowed("192.168.1.20:8080") and not lan.host_allowed("localhost:8080")
    assert lan.host_allowed("console.example.org") and lan.origin_allowed("https://console.example.org")
    assert not lan.origin_allowed("http://console.example.org") and not lan.origin_allowed(
        "https://console.example.org.evil.example"
    )
    anywhere = OriginPolicy("0.0.0.0", 8080)
    assert anywhere.host_allowed("10.1.2.3:8080") and anywhere.host_allowed("localhost:8080")
    assert not anywhere.host_allowed("attacker.example:8080") and not anywhere.host_allowed("10.1.2.3:8081")
    six = OriginPolicy("::1", 9000)
    assert (
        six.host_allowed("[::1]:9000")
        and six.origin_allowed("http://[::1]:9000")
        and six.origin_allowed("http://127.0.0.1:9000")
    )
    web = OriginPolicy("127.0.0.1", 80)
    assert web.host_allowed("localhost") and web.host_allowed("localhost:80") and web.origin_allowed("http://localhost")
    for bad in (("console.example.org",), ("ftp://x.example",), ("https://x.example/path",), ["https://x.example"]):
        with pytest.raises(ValueError, match="^origins:"):
            AccessSettings(origins=bad)  # type: ignore[arg-type]


def test_wrong_tokens_wait_longer_each_time_then_lock_out() -> None:
    now = [100.0]
    guard = TokenGuard(
        "right",
        AccessSettings(first_delay=0.5, max_delay=30.0, lockout_after=25, lockout_seconds=600.0),
        clock=lambda: now[0],
    )
    assert [guard.delay(n) for n in range(1, 9)] == [0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 30.0, 30.0]
    assert guard.delay(25) == 600.0
    check = guard.check("10.0.0.9", "wrong")
    assert not check.ok and check.checked and check.retry_after == 0.5 and "1 in a row" in check.reason
    early = guard.check("10.0.0.9", "right")  # even the right token is not checked before the wait is over
    assert not early.ok and not early.checked and early.retry_after == pytest.approx(0.5)
    assert guard.check("10.0.0.10", "right").ok  # another address is not slowed down
    for n in range(2, 26):
        now[0] += guard.retry_after("10.0.0.9")
        check = guard.check("10.0.0.9", "wrong")
        assert check.checked and check.retry_after == guard.delay(n)
    assert guard.failures("10.0.0.9") == 25 and "25 in a row" in check.reason
    now[0] += 599.0
    locked = guard.check("10.0.0.9", "right")
    assert not locked.ok and not locked.checked and "locked out" in locked.reason
    now[0] += 1.0
    assert guard.retry_after("10.0.0.9") == 0.0 and guard.failures("10.0.0.9") == 0  # the lockout is over
    assert not guard.check("10.0.0.9", "wrong").ok
    now[0] += 0.5
    assert guard.check("10.0.0.9", "right").ok and guard.failures("10.0.0.9") == 0  # reset on success


def test_wrong_tokens_are_logged(caplog: pytest.LogCaptureFixture) -> None:
    now = [0.0]
    guard = TokenGuard("right", AccessSettings(lockout_after=2), clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, "merrow.console.access"):
        guard.check("10.0.0.9", "wrong")
        now[0] = 10.0
        guard.check("10.0.0.9", "wrong")
    messages = [r.getMessage() for r in caplog.records]
    assert "wrong token from 10.0.0.9 (1 in a row)" in messages[0]
    assert "2 wrong tokens in a row from 10.0.0.9; locked out" in messages[1] and caplog.records[1].levelname == "ERROR"
    assert not any("right" in m or "wrong token" not in m and "locked" not in m for m in messages)


def test_access_settings_are_checked() -> None:
    for kwargs, field in (
        ({"first_delay": 0.0}, "first_delay"),
        ({"max_delay": 0.1}, "max_delay"),
        ({"lockout_after": 0}, "lockout_after"),
        ({"lockout_seconds": float("inf")}, "lockout_seconds"),
        ({"first_delay": float("nan")}, "first_delay"),
    ):
        with pytest.raises(ValueError, match=f"^{field}:"):
            AccessSettings(**kwargs)


def test_token_file_must_be_private(tmp_path: Path) -> None:
    path = tmp_path / "token"
    path.write_text("  tide-4242-secret\n")
    path.chmod(0o600)
    assert read_token_file(path) == "tide-4242-secret"
    assert load_token(path, environ={"MERROW_CONSOLE_TOKEN": "env"}) == ("tide-4242-secret", "file")
    for mode in (0o640, 0o604, 0o620, 0o644):
        path.chmod(mode)
        with pytest.raises(ConsoleSecurityError, match=f"open to group or others \\(mode {mode:03o}\\).*chmod 600"):
            read_token_file(path)
    path.chmod(0o600)
    path.write_text("\n")
    with pytest.raises(ConsoleSecurityError, match="expected one token"):
        read_token_file(path)
    with pytest.raises(ConsoleSecurityError, match="cannot open"):
        read_token_file(tmp_path / "missing")
    with pytest.raises(ConsoleSecurityError, match="cannot open|not a regular file"):
        read_token_file(tmp_path)
    link = tmp_path / "link"
    path.write_text("x")
    link.symlink_to(path)
    with pytest.raises(ConsoleSecurityError, match="cannot open"):
        read_token_file(link)  # a symlink could be swapped for another file


def test_tokens_come_from_the_environment_or_are_generated() -> None:
    assert load_token(environ={"MERROW_CONSOLE_TOKEN": " abc "}) == ("abc", "environment")
    token, source = load_token(environ={})
    assert source == "generated" and len(token) >= 40 and token != load_token(environ={})[0]


def test_the_command_line_refuses_a_token_and_a_readable_token_file(tmp_path: Path) -> None:
    runner = CliRunner()
    result = runner.invoke(app, ["mission", "--console", "--token", "tide-42"])
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert (
        len(lines) == 1 and "--token" in lines[0] and "MERROW_CONSOLE_TOKEN" in lines[0] and "--token-file" in lines[0]
    )
    path = tmp_path / "token"
    path.write_text("secret-token")
    path.chmod(0o644)
    result = runner.invoke(app, ["mission", "--console", "--token-file", str(path)])
    assert result.exit_code == 2 and "chmod 600" in result.output and "Traceback" not in result.output
    result = runner.invoke(app, ["mission", "--console", "--origin", "console.example.org"])
    assert result.exit_code == 2 and "--origin" in result.output


def _snapshot() -> ConsoleSnapshot:
    occupied = np.array([[2.0, 0.0, 10.0], [2.0, 0.2, 10.0]])
    view = VehicleView(
        name="rov",
        estimated_pose=np.array([-4.0, 0.0, 10.0, 0.0, 0.0, 0.0]),
        status=MissionStatus(1.0, "shared", 20.0, None),
        suggestions=(PresentedSuggestion("L1", 0, "local", np.array([-3.0, 1.0, 10.0, 0.0]), 0.8),),
    )
    return ConsoleSnapshot(1.0, occupied, occupied[:1], 0.2, (view,))


@pytest.fixture()
def live() -> Iterator[tuple[OperatorConsole, QueueOperator]]:
    queue = QueueOperator("rov")
    with OperatorConsole({"rov": queue}, port=0, token="tide-4242-secret") as console:
        console.update(_snapshot())
        deadline = time.monotonic() + 10.0
        while console.frames_rendered < 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        yield console, queue


def _client(
    port: int, headers: dict[str, str], host: str = "127.0.0.1", path: str = "/", seconds: float = 2.0
) -> tuple[int | None, list[dict]]:
    """``(refusal status or None, messages received)``; an accepted client takes control and holds station."""
    result = asyncio.run(probe(port, headers, path=path, host=host, seconds=seconds))
    assert result.error is None, result.error
    return result.status, result.messages()


def _fetch(
    request: str | urllib.request.Request, opener: urllib.request.OpenerDirector | None = None
) -> tuple[int, Message, bytes]:
    """``(status, headers, body)`` of one HTTP request, refusals included, with its connection closed.

    An open connection would hold the console's shutdown for the server's close timeout.
    """
    try:
        with (opener or urllib.request.build_opener()).open(request, timeout=5) as response:
            return response.status, response.headers, response.read()
    except urllib.error.HTTPError as refused:
        with refused:
            return refused.code, refused.headers, refused.read()


def _scene_data(messages: list[dict]) -> list[dict]:
    return [
        m for m in messages if m.get("type", "").startswith(("PointCloud", "Mesh", "Box", "Gui", "Frame", "Spline"))
    ]


def test_a_foreign_origin_is_refused_before_any_message(live: tuple[OperatorConsole, QueueOperator]) -> None:
    console, queue = live
    status, messages = _client(console.port, {"Origin": "http://attacker.example"})
    assert status == 403 and messages == []
    status, messages = _client(console.port, {"Origin": f"http://127.0.0.1:{console.port + 1}"})  # another port
    assert status == 403 and messages == []
    assert queue.poll(10.0) == [] and not any(r.accepted for r in console.actions)


def test_a_wrong_host_is_refused(live: tuple[OperatorConsole, QueueOperator]) -> None:
    console, queue = live
    rebinding = f"attacker.example:{console.port}"
    status, messages = _client(console.port, {"Origin": f"http://{rebinding}"}, host="attacker.example")
    assert status == 403 and messages == []
    assert _fetch(urllib.request.Request(f"{console.address}/", headers={"Host": rebinding}))[0] == 403
    assert queue.poll(10.0) == []


def test_the_right_origin_without_the_token_gets_no_scene(live: tuple[OperatorConsole, QueueOperator]) -> None:
    console, queue = live
    own = {"Origin": f"http://127.0.0.1:{console.port}"}
    assert _client(console.port, own) == (401, [])
    assert _client(console.port, {**own, "Cookie": f"{console._gate.cookie_name}=forged"}) == (401, [])
    assert _client(console.port, own, path="/?token=guess") == (401, [])
    assert _client(console.port, {}) == (403, [])  # a websocket without Origin
    # The page itself is a token form, not the console.
    code, headers, body = _fetch(f"{console.address}/")
    assert code == 401 and b'name="token"' in body
    assert headers["Content-Security-Policy"] == "frame-ancestors 'none'"
    assert queue.poll(10.0) == [] and not any(r.accepted for r in console.actions)


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    def redirect_request(self, *args: object, **kwargs: object) -> None:
        return None


@pytest.mark.slow  # an admitted client listens for 4 s
def test_the_token_url_gives_a_session_that_views_and_commands(live: tuple[OperatorConsole, QueueOperator]) -> None:
    console, queue = live
    code, headers, _ = _fetch(console.url, urllib.request.build_opener(_NoRedirect))
    assert code == 303 and headers["Location"] == "/"
    cookie = headers["Set-Cookie"]
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie and "tide-4242-secret" not in cookie
    session = cookie.split(";")[0]
    # No open redirect (//host), other parameters kept.
    foreign = f"{console.address}//attacker.example?darkMode=1&token=tide-4242-secret"
    code, headers, _ = _fetch(foreign, urllib.request.build_opener(_NoRedirect))
    assert code == 303 and headers["Location"] == "/?darkMode=1"
    code, _, body = _fetch(urllib.request.Request(f"{console.address}/", headers={"Cookie": session}))
    assert code == 200 and b"<title>Viser</title>" in body
    status, messages = _client(console.port, {"Origin": console.address, "Cookie": session}, seconds=4.0)
    assert status is None and _scene_data(messages)
    assert [c.action.value for c in queue.poll(10.0)] == ["hold"]
    # The same session from a foreign page is refused: cookies do not tell ports apart, Origin does.
    status, _ = _client(console.port, {"Origin": "http://127.0.0.1:1", "Cookie": session})
    assert status == 403


@pytest.mark.slow  # an admitted client listens for 4 s
def test_a_public_view_shows_the_scene_but_commands_need_the_token() -> None:
    queue = QueueOperator("rov")
    with OperatorConsole(
        {"rov": queue}, port=0, token="tide-4242-secret", access_settings=AccessSettings(public_view=True)
    ) as console:
        console.update(_snapshot())
        status, messages = _client(console.port, {"Origin": console.address}, seconds=4.0)
        assert status is None and _scene_data(messages)
        assert _client(console.port, {"Origin": "http://attacker.example"}) == (403, [])
        assert _fetch(f"{console.address}/")[0] == 200  # the page, without a token
    assert queue.poll(10.0) == []
    refused = [r for r in console.actions if not r.accepted]
    assert refused and all(r.reason == "no operator token entered" for r in refused)
    assert not any(r.accepted for r in console.actions)


def test_repeated_wrong_tokens_over_http_are_slowed_down(live: tuple[OperatorConsole, QueueOperator]) -> None:
    console, _ = live
    codes = []
    for _ in range(3):
        code, headers, _ = _fetch(f"{console.address}/?token=guess")
        codes.append((code, headers.get("Retry-After")))
    assert codes[0] == (401, "1") and codes[1][0] == 429 and codes[2][0] == 429
    assert _fetch(console.url)[0] == 429  # the right token, too soon


def test_viser_internals_the_gate_relies_on_are_still_there(live: tuple[OperatorConsole, QueueOperator]) -> None:
    # Fails loudly when a viser release moves what merrow/console/_viser_hooks.py reaches into.
    console, _ = live
    if viser.__version__ != _viser_hooks.VISER_VERSION:
        pytest.fail(
            f"viser {viser.__version__} is installed; the console's request gate was written for "
            f"{_viser_hooks.VISER_VERSION}: check merrow/console/_viser_hooks.py and update VISER_VERSION"
        )
    server = _viser_hooks.websockets_server(console._server)
    assert server.process_request is not None and server.process_response is not None
    assert server.process_request.__qualname__.startswith("install_request_gate")
    assert _viser_hooks.client_connection(console._server, 10_000) is None


def test_the_console_does_not_start_unguarded(monkeypatch: pytest.MonkeyPatch) -> None:
    def moved(*args: object) -> None:
        raise _viser_hooks.ViserChangedError("viser moved")

    monkeypatch.setattr(_viser_hooks, "install_request_gate", moved)
    console = OperatorConsole({"rov": QueueOperator()}, port=0)
    with pytest.raises(_viser_hooks.ViserChangedError):
        console.setup()
    assert console._server is None


def test_has_session_needs_the_cookie_or_the_token(live: tuple[OperatorConsole, QueueOperator]) -> None:
    console, _ = live
    gate = console._gate
    assert not gate.has_session(Request("/", Headers()))
    assert gate.has_session(Request("/?token=tide-4242-secret", Headers()))
    assert not gate.has_session(Request("/", Headers(Cookie=f"{gate.cookie_name}=nope; other=1")))
    assert not gate.has_session(Request("/", Headers(Cookie='a="unterminated; ;;')))


def test_token_guesses_from_another_site_are_refused_uncounted(live: tuple[OperatorConsole, QueueOperator]) -> None:
    console, _ = live
    for site in ("cross-site", "same-site"):
        request = urllib.request.Request(f"{console.address}/?token=guess", headers={"Sec-Fetch-Site": site})
        assert _fetch(request)[0] == 403
    assert console.access.guard.failures("127.0.0.1") == 0  # the operator's address is not slowed down
    typed = urllib.request.Request(console.url, headers={"Sec-Fetch-Site": "none"})  # typed or opened from a link
    code, headers, _ = _fetch(typed, urllib.request.build_opener(_NoRedirect))
    assert code == 303 and "Set-Cookie" in headers


@pytest.mark.slow
def test_a_console_mission_prints_the_token_url_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("MERROW_CONSOLE_TOKEN", raising=False)
    args = [
        "mission",
        "--console",
        "--port",
        "0",
        "--time-limit",
        "3",
        "--speed",
        "100",
        "--out",
        str(tmp_path / "out"),
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    urls = re.findall(r"http://127\.0\.0\.1:\d+/\?token=[\w-]{40,}", result.output)
    assert len(urls) == 1 and result.output.count("token=") == 1, result.output
