"""A raw websocket client of the console, speaking viser's wire format as a hostile script would.

It opens the console's websocket with chosen headers, sends the camera message a viser
page sends first, decodes the message batches it receives and clicks the buttons it is
shown. The access tests and ``benchmarks/console_attack.py`` use it to check that a
foreign Origin, a DNS-rebinding Host or a missing token get neither scene data nor a
command through.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Iterable
from dataclasses import dataclass, field

import msgspec
import viser
import zstandard
from websockets.asyncio.client import connect
from websockets.exceptions import InvalidStatus, WebSocketException
from websockets.typing import Subprotocol

SUBPROTOCOL = f"viser-v{viser.__version__}"
"""The websocket subprotocol of the installed viser."""

TAKE_CONTROL = "Take control"
"""The label of the button that must be clicked before any command."""


@dataclass
class ProbeResult:
    """What one client got.

    Attributes:
        opened: Whether the websocket handshake was accepted.
        frames: The websocket frames (viser message batches) received.
        status: HTTP status of a refused handshake (None when accepted).
        clicked: Labels of the buttons clicked, in order.
        error: The connection error that ended an opened client early (None when it ran its time).
    """

    opened: bool
    frames: list[bytes] = field(default_factory=list)
    status: int | None = None
    clicked: list[str] = field(default_factory=list)
    error: str | None = None

    def messages(self) -> list[dict]:
        """Every viser message received, in order."""
        return [m for frame in self.frames for m in decode_frame(frame)]


def hello() -> bytes:
    """The first message a viser page sends (its camera): viser only sets a client up once it arrives."""
    camera = {
        "type": "ViewerCameraMessage",
        "wxyz": [1.0, 0.0, 0.0, 0.0],
        "position": [5.0, 5.0, 5.0],
        "fov": 1.0,
        "near": 0.01,
        "far": 1000.0,
        "image_height": 600,
        "image_width": 800,
        "look_at": [0.0, 0.0, 0.0],
        "up_direction": [0.0, 0.0, 1.0],
    }
    return msgspec.msgpack.encode(camera)


def decode_frame(frame: bytes) -> list[dict]:
    """The viser messages in one server -> client websocket frame (zstd-compressed msgpack)."""
    size = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + size])
    return list(msgspec.msgpack.decode(inner).get("messages", ()))


def button_uuids(frames: Iterable[bytes], labels: Iterable[str]) -> dict[str, str]:
    """Button label -> uuid for the buttons among ``labels`` in the GUI messages received so far."""
    wanted = set(labels)
    found: dict[str, str] = {}
    for frame in frames:
        for message in decode_frame(frame):
            props = message.get("props") or {}
            if message.get("type") == "GuiButtonMessage" and props.get("label") in wanted:
                found[props["label"]] = message["uuid"]
    return found


def click(uuid: str) -> bytes:
    """The client -> server message of a button click."""
    return msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": True}})


def next_click(shown: dict[str, str], clicked: list[str], clicks: tuple[str, ...]) -> str | None:
    """The next of ``clicks`` to click among the ``shown`` buttons: "Take control" first, then the others in order."""
    for label in clicks:
        if label in shown and label not in clicked and (label == TAKE_CONTROL or TAKE_CONTROL in clicked):
            return label
    return None


async def probe(
    port: int,
    headers: dict[str, str],
    path: str = "/",
    host: str = "127.0.0.1",
    seconds: float = 2.0,
    clicks: tuple[str, ...] = (TAKE_CONTROL, "Hold station"),
    open_timeout: float = 5.0,
) -> ProbeResult:
    """Open ``ws://<host>:<port><path>`` (connecting to 127.0.0.1) and stay ``seconds`` (s), clicking what it can.

    Args:
        port: The console's port on loopback.
        headers: Extra handshake headers (Origin, Cookie).
        path: Request path (e.g. ``/?token=guess``).
        host: Host name in the URL and the ``Host`` header (the connection always goes to 127.0.0.1).
        seconds: How long an opened client listens and clicks.
        clicks: Button labels to click when shown ("Take control" before the others).
        open_timeout: Time allowed for the handshake (s).
    """
    result = ProbeResult(opened=False)
    try:
        async with connect(
            f"ws://{host}:{port}{path}",
            host="127.0.0.1",
            port=port,
            additional_headers=headers,
            subprotocols=[Subprotocol(SUBPROTOCOL)],
            open_timeout=open_timeout,
        ) as ws:
            result.opened = True
            await ws.send(hello())
            deadline = time.monotonic() + seconds
            while time.monotonic() < deadline:
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.2)
                except TimeoutError:
                    frame = None
                if isinstance(frame, bytes):
                    result.frames.append(frame)
                shown = button_uuids(result.frames, clicks)
                label = next_click(shown, result.clicked, clicks)
                if label is not None:
                    await ws.send(click(shown[label]))
                    result.clicked.append(label)
                    await asyncio.sleep(0.3)
    except InvalidStatus as exc:
        result.status = exc.response.status_code
    except (OSError, TimeoutError, WebSocketException) as exc:
        result.error = f"{type(exc).__name__}: {exc}"
    return result
