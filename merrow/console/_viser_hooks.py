"""The only places the console reaches into viser's private state; written against viser 1.1.1.

viser has no hook for its HTTP and websocket handshake: ``WebsockServer._background_worker``
(``viser/infra/_infra.py``) passes its own ``process_request`` to ``websockets.asyncio.server.serve``
and keeps the resulting :class:`websockets.asyncio.server.Server` in the local ``serve_future``
of its ``start_server()`` coroutine. That Server reads its public ``process_request`` and
``process_response`` attributes at every new connection, so :func:`install_request_gate` finds
it and chains the console's gate in front of viser's. :func:`client_connection` finds the raw
connection of a viser client (``WebsockServer._live_connections``) to read its request.
``tests/test_console_access.py`` fails loudly if a viser release moves either.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable

import viser
from websockets.asyncio.server import Server, ServerConnection
from websockets.http11 import Request, Response

VISER_VERSION = "1.1.1"
"""The viser release these hooks were written against."""

ProcessRequest = Callable[[ServerConnection, Request], "Response | None | Awaitable[Response | None]"]
ProcessResponse = Callable[[ServerConnection, Request, Response], "Response | None | Awaitable[Response | None]"]


class ViserChangedError(RuntimeError):
    """The installed viser no longer looks like the one the console's request gate was written for."""


def websockets_server(server: viser.ViserServer, timeout: float = 5.0) -> Server:
    """The ``websockets`` server under a running viser server."""
    infra = getattr(server, "_websock_server", None)
    loop = getattr(infra, "_background_event_loop", None)
    if not isinstance(loop, asyncio.AbstractEventLoop):
        raise ViserChangedError(
            f"viser {viser.__version__}: no _websock_server._background_event_loop (written for {VISER_VERSION})"
        )

    async def find() -> Server | None:
        for task in asyncio.all_tasks():
            frame = getattr(task.get_coro(), "cr_frame", None)
            found = None if frame is None else frame.f_locals.get("serve_future")
            if isinstance(found, Server):
                return found
        return None

    found = asyncio.run_coroutine_threadsafe(find(), loop).result(timeout)
    if found is None:
        raise ViserChangedError(
            f"viser {viser.__version__}: its websockets Server was not found (written for {VISER_VERSION})"
        )
    return found


def install_request_gate(
    server: viser.ViserServer, process_request: ProcessRequest, process_response: ProcessResponse
) -> None:
    """Run ``process_request`` before viser's own at every handshake, and ``process_response`` after.

    Connections accepted before the gate was in place (between the bind and now) are dropped.

    Raises:
        ViserChangedError: when viser's internals moved (the console must not start unguarded).
    """
    ws_server = websockets_server(server)
    if ws_server.process_response is not None:
        raise ViserChangedError(
            f"viser {viser.__version__} sets its own process_response (written for {VISER_VERSION})"
        )
    original = ws_server.process_request

    async def chained(connection: ServerConnection, request: Request) -> Response | None:
        response = process_request(connection, request)
        if isinstance(response, Awaitable):
            response = await response
        if response is not None or original is None:
            return response
        response = original(connection, request)
        if isinstance(response, Awaitable):
            response = await response
        return response

    async def install() -> None:
        # On the server's loop: no handshake can start between the swap and the sweep.
        ws_server.process_request = chained
        ws_server.process_response = process_response
        for connection in list(ws_server.handlers):
            connection.transport.abort()

    asyncio.run_coroutine_threadsafe(install(), ws_server.loop).result(5.0)


def client_connection(server: viser.ViserServer, client_id: int) -> ServerConnection | None:
    """The websocket connection of viser client ``client_id`` (None once it is gone)."""
    live = getattr(getattr(server, "_websock_server", None), "_live_connections", None)
    if not isinstance(live, dict):
        raise ViserChangedError(
            f"viser {viser.__version__}: no _websock_server._live_connections (written for {VISER_VERSION})"
        )
    connection = live.get(client_id)
    return connection if isinstance(connection, ServerConnection) else None
