"""The operator console's web server: :class:`OperatorConsole`, a viser page per browser.

The mission publishes a :class:`~merrow.console.snapshot.ConsoleSnapshot` through
:meth:`OperatorConsole.update`; a render thread turns the latest one into the 3D scene
(:class:`~merrow.console.scene.SceneNodes`) and refreshes every browser's panel. Operator
actions from the page are checked by :class:`~merrow.console.access.ConsoleAccess` and
pushed to that vehicle's :class:`~merrow.planner.operators.QueueOperator`.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections import deque
from typing import Any, Callable
from urllib.parse import quote

import numpy as np
import viser

from merrow.console import _viser_hooks
from merrow.console.access import AccessSettings, ActionRecord, ConsoleAccess, load_token
from merrow.console.clients import ClientState
from merrow.console.gate import RequestGate
from merrow.console.origins import OriginPolicy
from merrow.console.scene import (
    TRAIL_COLOUR,
    ConsoleSettings,
    SceneNodes,
    goal_from_zup,
    goal_to_eta,
    pose_to_zup,
    share_colour,
    status_table,
    vehicle_scene,
)
from merrow.console.snapshot import ConsoleSnapshot, VehicleView
from merrow.frames import FloatArray, ned_to_zup
from merrow.planner.behaviour import status_text
from merrow.planner.operators import Action, QueueOperator

logger = logging.getLogger(__name__)

_HIGHLIGHT = (255, 210, 0)  # the suggestion a browser has picked


class OperatorConsole:
    """Web operator console served by viser.

    Every request is checked by a :class:`~merrow.console.gate.RequestGate` before viser sees
    it: Host and Origin must be the console's own, and the page and its websocket (so the scene)
    need the operator token unless ``access_settings.public_view``; commanding always needs it.

    Args:
        operators: Vehicle name -> :class:`QueueOperator` polled by that vehicle's mission.
        host: Interface to bind.
        port: TCP port (0 picks a free one; see :attr:`port`).
        token: Operator token (from code); when None, ``MERROW_CONSOLE_TOKEN`` if set, else a new
            random one (see :attr:`url`, which carries it).
        settings: Drawing settings.
        access_settings: Public view, extra origins (a TLS reverse proxy), wrong-token rate limits.
    """

    def __init__(
        self,
        operators: dict[str, QueueOperator],
        host: str = "127.0.0.1",
        port: int = 8080,
        token: str | None = None,
        settings: ConsoleSettings = ConsoleSettings(),
        access_settings: AccessSettings = AccessSettings(),
    ) -> None:
        if token is None:
            token, self.token_source = load_token()
        else:
            self.token_source = "argument"
        if not token or any(c.isspace() for c in token):
            raise ValueError("token: expected a non-empty token without spaces")
        if not (0 <= int(port) <= 65535):
            raise ValueError(f"port: expected 0..65535, got {port}")
        self.access = ConsoleAccess(operators, token, access_settings)
        self._token = token
        self._gate: RequestGate | None = None
        self.host = host
        self._requested_port = int(port)
        self.settings = settings
        self._server: viser.ViserServer | None = None
        self._clients: dict[int, ClientState] = {}
        self._lock = threading.RLock()
        self._latest: ConsoleSnapshot | None = None
        self._shown: ConsoleSnapshot | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._frames = 0
        self._render_seconds: deque[float] = deque(maxlen=500)
        self._camera_on_map = False
        self._min_period = 1.0 / settings.max_rate_hz
        self._last_render_start = -np.inf
        self._nodes = SceneNodes(settings, self._make_click)
        self._drawn = self._nodes.drawn  # the same dict: node name -> handle

    # -- lifecycle

    def setup(self) -> None:
        """Start the web server and the render thread."""
        if self._server is not None:
            return
        self._stop.clear()
        self._server = viser.ViserServer(
            host=self.host, port=self._requested_port, label=self.settings.label, verbose=False
        )
        try:
            policy = OriginPolicy(self.host, self._server.get_port(), self.access.settings.origins)
            self._gate = RequestGate(policy, self.access, f"merrow_console_{self._server.get_port()}")
            _viser_hooks.install_request_gate(self._server, self._gate.process_request, self._gate.process_response)
        except BaseException:
            self._server.stop()  # never serve unguarded
            self._server = None
            raise
        # Any browser may ask viser for a public share tunnel; never open one from an
        # operator console (it would bypass the host binding and the token).
        self._server.request_share_url = self._refuse_share_url  # type: ignore[method-assign]
        self._server.scene.set_up_direction("+z")
        # Plain lights, no image-based lighting or shadows: cheap on laptops without a GPU.
        self._server.scene.configure_environment_map(hdri=None)
        self._server.scene.configure_default_lights(enabled=True, cast_shadow=False)
        self._server.scene.add_light_ambient("/ambient", intensity=1.5)
        self._server.gui.configure_theme(dark_mode=True, control_width="large", show_share_button=False)
        self._server.on_client_connect(self._on_connect)
        self._server.on_client_disconnect(self._on_disconnect)
        self._thread = threading.Thread(target=self._run, name="merrow-console", daemon=True)
        self._thread.start()
        public = self.access.settings.public_view
        view = "public view, commands need the token" if public else "the token is needed to view and command"
        logger.info("operator console on %s (%s)", self.address, view)

    @staticmethod
    def _refuse_share_url(verbose: bool = True) -> None:
        logger.warning("console: a browser asked for a public share URL; refused")

    @property
    def port(self) -> int:
        """The bound TCP port (after :meth:`setup`)."""
        if self._server is None:
            raise RuntimeError("the console is not started: call setup() first")
        return self._server.get_port()

    @property
    def address(self) -> str:
        """Address of the page without the token, e.g. ``http://127.0.0.1:8080`` (safe to log)."""
        host = self.host if self.host not in ("", "0.0.0.0", "::") else socket.gethostname()
        return f"http://{f'[{host}]' if ':' in host else host}:{self.port}"

    @property
    def url(self) -> str:
        """Address of the page with the operator token: opening it unlocks the console (print it once, never log it)."""
        return f"{self.address}/?token={quote(self._token, safe='')}"

    @property
    def requests_refused(self) -> int:
        """HTTP requests and websocket handshakes refused so far (foreign Host or Origin, no or wrong token)."""
        return 0 if self._gate is None else self._gate.refused

    @property
    def actions(self) -> tuple[ActionRecord, ...]:
        """Every operator action so far (see :class:`ActionRecord`)."""
        return self.access.actions

    @property
    def frames_rendered(self) -> int:
        """How many snapshots were drawn so far."""
        return self._frames

    @property
    def render_seconds(self) -> tuple[float, ...]:
        """Wall time (s) spent drawing each of the last (up to 500) snapshots, for profiling."""
        return tuple(self._render_seconds)

    def ready(self) -> bool:
        """Whether a snapshot published now would be drawn without waiting.

        True when the previous one is drawn and the rate limit allows another. Lets the mission
        skip building snapshots nobody would see (it runs faster than real time; the page is
        refreshed in wall time).
        """
        with self._lock:
            drawn = self._latest is None or self._latest is self._shown
        return drawn and time.perf_counter() - self._last_render_start >= self._min_period

    def update(self, snapshot: ConsoleSnapshot) -> None:
        """Publish a snapshot; returns at once, the render thread draws the latest one."""
        if not isinstance(snapshot, ConsoleSnapshot):
            raise TypeError(f"update: expected a ConsoleSnapshot, got {type(snapshot).__name__}")
        if self._server is None:
            raise RuntimeError("the console is not started: call setup() first")
        self.access.set_time(snapshot.t)
        with self._lock:
            self._latest = snapshot
        self._wake.set()

    def close(self) -> None:
        """Stop the render thread and the web server."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None

    def __enter__(self) -> OperatorConsole:
        self.setup()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- render thread

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait()
            self._wake.clear()
            if self._stop.is_set():
                return
            with self._lock:
                snapshot = self._latest
            if snapshot is None or snapshot is self._shown:
                continue
            # At most max_rate_hz: wait out the rest of the period, then draw the latest.
            wait = self._last_render_start + self._min_period - time.perf_counter()
            if wait > 0 and self._stop.wait(wait):
                return
            with self._lock:
                if self._latest is not None:  # never reset to None once set
                    snapshot = self._latest
            start = time.perf_counter()
            self._last_render_start = start
            try:
                self._render(snapshot)
            except Exception:  # a drawing error must not kill the console thread
                logger.exception("console: drawing the snapshot at t=%.2f s failed", snapshot.t)
            self._render_seconds.append(time.perf_counter() - start)
            self._frames += 1

    def _render(self, snapshot: ConsoleSnapshot) -> None:
        server = self._server
        if server is None:
            return
        scene = server.scene
        self._nodes.draw_structure(scene, snapshot)
        previous = self._shown
        if previous is None or (not self._camera_on_map and len(snapshot.occupied)):
            self._place_camera(snapshot)
            self._camera_on_map = len(snapshot.occupied) > 0
        self._nodes.draw_map(scene, snapshot, previous)
        for index, view in enumerate(snapshot.vehicles):
            shares = snapshot.frontier_owner is not None
            colour = share_colour(index)[1] if shares else TRAIL_COLOUR
            self._nodes.draw_vehicle(scene, vehicle_scene(view, self.settings), colour)
        self._shown = snapshot
        with self._lock:
            clients = list(self._clients.values())
        for state in clients:
            self._refresh_client(state, snapshot)

    def _place_camera(self, snapshot: ConsoleSnapshot) -> None:
        # Frame the map and the vehicles, seen from the south-west, above.
        vehicles = np.array([v.estimated_pose[:3] for v in snapshot.vehicles]).reshape(-1, 3)
        points = np.concatenate([snapshot.occupied, vehicles])
        if len(points) == 0 or self._server is None:
            return
        zup = ned_to_zup(points)
        centre = (zup.min(axis=0) + zup.max(axis=0)) / 2.0
        reach = float(np.max(zup.max(axis=0) - zup.min(axis=0))) + 4.0
        position = centre + reach * np.array([-0.45, -0.8, 0.45])
        camera = self._server.initial_camera
        camera.position = position
        camera.look_at = centre
        with self._lock:
            clients = list(self._clients.values())
        for state in clients:
            state.client.camera.position = position
            state.client.camera.look_at = centre

    # -- clients

    def _on_connect(self, client: viser.ClientHandle) -> None:
        state = ClientState(client, self.access.vehicles[0])
        gui = client.gui
        g = state.gui
        g["status"] = gui.add_markdown("Waiting for the mission...")
        g["access"] = gui.add_markdown("")
        connection = None if self._server is None else _viser_hooks.client_connection(self._server, client.client_id)
        state.address = "unknown" if connection is None else str(connection.remote_address[0])
        if (
            connection is not None
            and connection.request is not None
            and self._gate is not None
            and self._gate.has_session(connection.request)
        ):
            self.access.authenticate(client.client_id, state.address)
        if not self.access.is_authenticated(client.client_id):
            g["token"] = gui.add_text("Operator token", initial_value="")
            g["unlock"] = gui.add_button("Unlock")
            g["unlock"].on_click(lambda event: self._unlock(state))
        if len(self.access.vehicles) > 1:
            g["vehicle"] = gui.add_dropdown("Vehicle", self.access.vehicles, initial_value=state.vehicle)
            g["vehicle"].on_update(lambda event: self._switch_vehicle(state))
        g["take"] = gui.add_button("Take control")
        g["take"].on_click(lambda event: self._take(state))
        g["release"] = gui.add_button("Release control")
        g["release"].on_click(lambda event: self._release(state))
        with gui.add_folder("Suggestions"):
            g["pending"] = gui.add_markdown("Click a green vehicle or a row below.")
            g["confirm"] = gui.add_button("Confirm selection", color="green")
            g["confirm"].on_click(lambda event: self._confirm(state))
            g["rows"] = gui.add_folder("Ranked")
        with gui.add_folder("Own goal"):
            g["goal_xyz"] = gui.add_vector3("Goal N E D (m)", (0.0, 0.0, 0.0), step=0.1)
            g["goal_yaw"] = gui.add_number("Goal yaw (deg)", 0.0, step=1.0)
            g["goal_here"] = gui.add_button("Goal at vehicle")
            g["goal_here"].on_click(lambda event: self._goal_at_vehicle(state))
            g["inject"] = gui.add_button("Inject goal", color="blue")
            g["inject"].on_click(lambda event: self._inject(state))
            g["rejection"] = gui.add_markdown("")
        g["hold"] = gui.add_button("Hold station", color="yellow")
        g["hold"].on_click(lambda event: self._simple(state, Action.HOLD))
        g["resume"] = gui.add_button("Resume autonomy")
        g["resume"].on_click(lambda event: self._simple(state, Action.RESUME))
        g["finish"] = gui.add_button("Finish mission", color="red")
        g["finish"].on_click(lambda event: self._simple(state, Action.FINISH))
        with gui.add_folder("Behaviour tree", expand_by_default=False):
            g["tree"] = gui.add_markdown("")
        g["goal_xyz"].on_update(lambda event: self._goal_fields_changed(state))
        g["goal_yaw"].on_update(lambda event: self._goal_fields_changed(state))
        state.gizmo = client.scene.add_transform_controls(
            "/goal_gizmo", scale=self.settings.goal_gizmo_scale, disable_sliders=True
        )
        state.gizmo.on_update(lambda handle: self._gizmo_moved(state))
        with self._lock:
            self._clients[client.client_id] = state
            snapshot = self._shown
        self._refresh_access(state)
        if snapshot is not None:
            self._refresh_client(state, snapshot)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            gone = self._clients.pop(client.client_id, None)
        if gone is not None:
            with gone.lock:
                gone.connected = False  # the render thread may still hold it
        self.access.disconnect(client.client_id)
        with self._lock:
            others = list(self._clients.values())
        for state in others:
            self._refresh_access(state)

    def _make_click(self, vehicle: str, slot: int) -> Callable[[viser.SceneNodePointerEvent], None]:
        def on_click(event: viser.SceneNodePointerEvent) -> None:
            with self._lock:
                state = self._clients.get(event.client_id)
                ids = self._nodes.slot_ids.get(vehicle, [])
                suggestion_id = ids[slot] if slot < len(ids) else ""
            if state is not None and suggestion_id:
                if state.vehicle != vehicle:
                    self._set_vehicle(state, vehicle)
                self._pend(state, suggestion_id)

        return on_click

    def _notify(self, state: ClientState, record: ActionRecord) -> None:
        if not record.accepted:
            state.client.add_notification(
                f"{record.action} refused", record.reason or "", color="red", auto_close_seconds=5.0
            )

    def _unlock(self, state: ClientState) -> None:
        check = self.access.unlock(state.client.client_id, str(state.gui["token"].value), state.address)
        state.gui["token"].value = ""
        if check.ok:
            state.gui["token"].visible = False
            state.gui["unlock"].visible = False
        else:
            title = "Wrong token" if check.checked else "Token not checked"
            body = f"{check.reason}; commands stay refused"
            state.client.add_notification(title, body, color="red", auto_close_seconds=5.0)
        self._refresh_access(state)

    def _take(self, state: ClientState) -> None:
        self._notify(state, self.access.take_control(state.client.client_id, state.vehicle))
        self._refresh_all_access()

    def _release(self, state: ClientState) -> None:
        self.access.release_control(state.client.client_id, state.vehicle)
        self._refresh_all_access()

    def _simple(self, state: ClientState, action: Action) -> None:
        self._notify(state, self.access.command(state.client.client_id, state.vehicle, action))

    def _confirm(self, state: ClientState) -> None:
        if state.pending is None:
            state.client.add_notification(
                "Nothing selected", "click a suggestion first", color="yellow", auto_close_seconds=4.0
            )
            return
        record = self.access.command(state.client.client_id, state.vehicle, Action.SELECT, suggestion_id=state.pending)
        self._notify(state, record)
        if record.accepted:
            state.gui["pending"].content = f"Sent: select **{state.pending}**"

    def _goal(self, state: ClientState) -> FloatArray:
        xyz = np.asarray(state.gui["goal_xyz"].value, dtype=float)
        return np.array([xyz[0], xyz[1], xyz[2], np.deg2rad(float(state.gui["goal_yaw"].value))])

    def _inject(self, state: ClientState) -> None:
        self._notify(
            state, self.access.command(state.client.client_id, state.vehicle, Action.INJECT, goal=self._goal(state))
        )

    def _goal_at_vehicle(self, state: ClientState) -> None:
        view = self._view(state)
        if view is None:
            return
        eta = view.estimated_pose
        self._set_goal_fields(state, np.array([eta[0], eta[1], eta[2], eta[5]]))
        state.goal_placed = True

    def _set_goal_fields(self, state: ClientState, goal: FloatArray) -> None:
        state.syncing = True
        try:
            state.gui["goal_xyz"].value = tuple(float(v) for v in np.round(goal[:3], 3))
            state.gui["goal_yaw"].value = float(np.round(np.rad2deg(goal[3]), 2))
            if state.gizmo is not None:
                position, wxyz = pose_to_zup(goal_to_eta(goal))
                state.gizmo.position = position
                state.gizmo.wxyz = wxyz
        finally:
            state.syncing = False

    def _goal_fields_changed(self, state: ClientState) -> None:
        if state.syncing or state.gizmo is None:
            return
        position, wxyz = pose_to_zup(goal_to_eta(self._goal(state)))
        state.gizmo.position = position
        state.gizmo.wxyz = wxyz

    def _gizmo_moved(self, state: ClientState) -> None:
        if state.syncing or state.gizmo is None:
            return
        goal = goal_from_zup(state.gizmo.position, state.gizmo.wxyz)
        state.syncing = True
        try:
            state.gui["goal_xyz"].value = tuple(float(v) for v in np.round(goal[:3], 3))
            state.gui["goal_yaw"].value = float(np.round(np.rad2deg(goal[3]), 2))
        finally:
            state.syncing = False

    def _switch_vehicle(self, state: ClientState) -> None:
        self._set_vehicle(state, str(state.gui["vehicle"].value))

    def _set_vehicle(self, state: ClientState, vehicle: str) -> None:
        state.vehicle = vehicle
        state.pending = None
        if "vehicle" in state.gui and state.gui["vehicle"].value != vehicle:
            state.gui["vehicle"].value = vehicle
        self._clear_highlight(state)
        self._refresh_access(state)
        if self._shown is not None:
            self._refresh_client(state, self._shown)

    def _row_handler(self, state: ClientState, slot: int) -> Callable[[Any], None]:
        """The click handler of the suggestion button at rank position ``slot``."""
        return lambda event: self._pend_row(state, slot)

    def _pend_row(self, state: ClientState, slot: int) -> None:
        with state.lock:
            suggestion_id = state.row_suggestions[slot] if slot < len(state.row_suggestions) else ""
            if suggestion_id:
                self._pend_locked(state, suggestion_id)

    def _pend(self, state: ClientState, suggestion_id: str) -> None:
        with state.lock:
            self._pend_locked(state, suggestion_id)

    def _pend_locked(self, state: ClientState, suggestion_id: str) -> None:
        view = self._view(state)
        if view is None:
            return
        suggestion = next((s for s in view.suggestions if s.id == suggestion_id), None)
        if suggestion is None:
            return
        state.pending = suggestion_id
        terms = view.suggestion_breakdowns.get(suggestion_id, {})
        lines = [
            f"Selected **{suggestion_id}** (#{suggestion.rank}, {suggestion.source}), "
            f"utility **{suggestion.utility:.3f}**"
        ]
        lines += [f"- {name}: {value:.3f}" for name, value in terms.items()]
        state.gui["pending"].content = "\n".join(lines)
        self._clear_highlight(state)
        position, wxyz = pose_to_zup(goal_to_eta(suggestion.goal))
        length, width, height = self.settings.vehicle_size
        dims = (1.3 * length, 1.3 * width, 1.3 * height)
        state.highlight = state.client.scene.add_box(
            "/highlight", _HIGHLIGHT, dims, wireframe=True, position=position, wxyz=wxyz
        )

    def _clear_highlight(self, state: ClientState) -> None:
        if state.highlight is not None:
            state.highlight.remove()
            state.highlight = None

    def _view(self, state: ClientState) -> VehicleView | None:
        snapshot = self._shown
        if snapshot is None:
            return None
        return next((v for v in snapshot.vehicles if v.name == state.vehicle), None)

    def _refresh_all_access(self) -> None:
        with self._lock:
            states = list(self._clients.values())
        for state in states:
            self._refresh_access(state)

    def _refresh_access(self, state: ClientState) -> None:
        client_id = state.client.client_id
        holder = self.access.controller(state.vehicle)
        if not self.access.is_authenticated(client_id):
            text = "**Locked**: enter the operator token to command."
        elif holder == client_id:
            text = f"**Controlling** {state.vehicle}."
        elif holder is None:
            text = f"View-only: nobody controls {state.vehicle}; take control to command."
        else:
            text = f"View-only: {state.vehicle} is controlled by another browser."
        state.gui["access"].content = text

    def _refresh_client(self, state: ClientState, snapshot: ConsoleSnapshot) -> None:
        with state.lock:
            self._refresh_client_locked(state, snapshot)

    def _refresh_client_locked(self, state: ClientState, snapshot: ConsoleSnapshot) -> None:
        if not state.connected:
            return
        state.gui["status"].content = status_table(snapshot, state.vehicle)
        view = self._view(state)
        if view is None:
            return
        if not state.goal_placed:
            self._goal_at_vehicle(state)
        state.gui["rejection"].content = (
            "" if view.last_rejection is None else f"Last goal refused: {view.last_rejection}"
        )
        tree = f"```\n{status_text(view.behaviour_tree)}\n```" if view.behaviour_tree else ""
        if state.gui["tree"].content != tree:
            state.gui["tree"].content = tree
        ids = tuple(f"{s.id}:{s.utility:.3f}" for s in view.suggestions)
        if ids != state.row_ids:
            # One button per rank position, relabelled at each cycle (removing and adding
            # widgets every cycle churns the page for as long as the mission runs).
            while len(state.rows) < len(view.suggestions):
                with state.gui["rows"]:
                    row = state.client.gui.add_button("")
                row.on_click(self._row_handler(state, len(state.rows)))
                state.rows.append(row)
                state.row_suggestions.append("")
            for index, row in enumerate(state.rows):
                if index < len(view.suggestions):
                    s = view.suggestions[index]
                    label = f"#{s.rank} {s.source} u={s.utility:.2f} [{s.id}]"
                    if row.label != label:
                        row.label = label
                    row.visible = True
                    state.row_suggestions[index] = s.id
                else:
                    if row.visible:
                        row.visible = False
                    state.row_suggestions[index] = ""
            state.row_ids = ids
            if state.pending is not None and state.pending not in {s.id for s in view.suggestions}:
                # Kept: the operator may be about to confirm it. The vehicle still flies
                # it shortly after a new cycle if its goal is valid, else logs why not.
                state.gui["pending"].content = (
                    f"Selected **{state.pending}** was replaced by a newer suggestion cycle: confirm now to fly it "
                    "anyway (the vehicle checks that its goal is still valid), or pick another."
                )
