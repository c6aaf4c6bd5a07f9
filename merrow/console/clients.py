"""The browsers of the console: the state of each one's panel, and what a headless test browser needs."""

from __future__ import annotations

import threading
from typing import Any

import viser

__all__ = ["HEADLESS_CHROMIUM_ARGS", "ClientState"]

HEADLESS_CHROMIUM_ARGS: tuple[str, ...] = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
"""Command-line flags a headless test browser (Chromium) needs to open the console: no
display, no sandbox (containers, root), software WebGL, and none of the background
traffic (updates, sync, QUIC) a machine without network would stall on. Used by the
browser tests and the console benchmarks; an operator's own browser needs none."""


class ClientState:
    """The per-browser GUI handles and choices."""

    def __init__(self, client: viser.ClientHandle, vehicle: str) -> None:
        self.client = client
        self.vehicle = vehicle
        self.pending: str | None = None
        self.rows: list[viser.GuiButtonHandle] = []
        self.row_suggestions: list[str] = []  # suggestion id shown by each row ("" hidden)
        self.row_ids: tuple[str, ...] = ()
        self.gui: dict[str, Any] = {}
        self.highlight: viser.SceneNodeHandle | None = None
        self.gizmo: viser.TransformControlsHandle | None = None
        self.syncing = False
        self.goal_placed = False
        self.connected = True
        self.address = "unknown"  # the client's IP address, for the token rate limit
        # Render thread and GUI callbacks both rebuild this browser's widgets.
        self.lock = threading.RLock()
