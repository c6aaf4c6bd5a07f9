"""The operator console: a viser web page showing the mission and taking operator actions.

The mission publishes a :class:`ConsoleSnapshot` (map, frontier, one :class:`VehicleView`
per vehicle) through :meth:`OperatorConsole.update`; a render thread turns the latest one
into a 3D scene. Operator actions from the page (select a suggestion, inject a goal, hold,
resume, finish) are checked by :class:`ConsoleAccess` (token, one controlling browser per
vehicle) and pushed to that vehicle's :class:`~merrow.planner.operators.QueueOperator`.

Everything arriving here is NED (x north, y east, z down) with FRD bodies; the
conversion to the viewer's z-up frame (x east, y north, z up, FLU bodies) happens only
in this module, with :func:`merrow.frames.ned_to_zup` and
:func:`merrow.frames.ned_rotation_to_zup`. Both maps are their own inverse, which is
how goals placed in the page are turned back into NED.

Security: binding to anything but loopback needs an operator token (argument or the
``MERROW_CONSOLE_TOKEN`` environment variable). With a token, each browser must enter it
before its commands are accepted; refused commands are logged and kept in the action log.
"""

from __future__ import annotations

import functools
import hmac
import ipaddress
import logging
import os
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Literal

import numpy as np
import trimesh
import viser
from matplotlib import colormaps
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from merrow.frames import FloatArray, ned_rotation_to_zup, ned_to_zup, rotation_matrix
from merrow.planner.operators import (
    Action,
    MissionStatus,
    PresentedSuggestion,
    QueueOperator,
)

logger = logging.getLogger(__name__)

TOKEN_ENV = "MERROW_CONSOLE_TOKEN"
"""Environment variable read for the operator token when none is passed."""

_LOOPBACK_NAMES = {"localhost", "localhost.localdomain", "ip6-localhost"}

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


# ----------------------------------------------------------------------------- data


@dataclass(frozen=True)
class VehicleView:
    """What the console shows of one vehicle (all NED, metres and radians).

    Attributes:
        name: Vehicle name; also the key of its :class:`QueueOperator`.
        estimated_pose: Estimated ``eta = [x, y, z, roll, pitch, yaw]`` (6,).
        true_pose: True ``eta`` (6,) in simulation, else None.
        trail: Past positions (K, 3), decimated by the mission.
        planned_path: Planned waypoints (P, 4) ``[x, y, z, yaw]``, or None.
        trajectory: Sampled reference positions (S, 3), or None.
        status: Mission status (mode, countdown to autonomy, active goal).
        suggestions: The suggestions presented to the operator.
        suggestion_breakdowns: Suggestion id -> utility term name -> value.
        selected_rays: Starts (R, 3) and ends (R, 3) of the simulated sensor rays of the
            suggestion the mission highlights, or None.
        sampling_box: Min and max corners (3,) of the local sampling box, or None.
        current_ned: Estimated water current (3,) in m/s.
        last_rejection: Reason the motion layer gave for the last refused operator goal.
    """

    name: str
    estimated_pose: FloatArray
    true_pose: FloatArray | None = None
    trail: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    planned_path: FloatArray | None = None
    trajectory: FloatArray | None = None
    status: MissionStatus = field(default_factory=lambda: MissionStatus(0.0, "shared", None, None))
    suggestions: tuple[PresentedSuggestion, ...] = ()
    suggestion_breakdowns: dict[str, dict[str, float]] = field(default_factory=dict)
    selected_rays: tuple[FloatArray, FloatArray] | None = None
    sampling_box: tuple[FloatArray, FloatArray] | None = None
    current_ned: FloatArray = field(default_factory=lambda: np.zeros(3))
    last_rejection: str | None = None

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("VehicleView.name must be a non-empty string")
        object.__setattr__(self, "estimated_pose", _array(self.estimated_pose, (6,), "estimated_pose"))
        if self.true_pose is not None:
            object.__setattr__(self, "true_pose", _array(self.true_pose, (6,), "true_pose"))
        object.__setattr__(self, "trail", _array(self.trail, (-1, 3), "trail"))
        if self.planned_path is not None:
            object.__setattr__(self, "planned_path", _array(self.planned_path, (-1, 4), "planned_path"))
        if self.trajectory is not None:
            object.__setattr__(self, "trajectory", _array(self.trajectory, (-1, 3), "trajectory"))
        if self.selected_rays is not None:
            starts = _array(self.selected_rays[0], (-1, 3), "selected_rays starts")
            ends = _array(self.selected_rays[1], starts.shape, "selected_rays ends")
            object.__setattr__(self, "selected_rays", (starts, ends))
        if self.sampling_box is not None:
            low = _array(self.sampling_box[0], (3,), "sampling_box min")
            high = _array(self.sampling_box[1], (3,), "sampling_box max")
            if np.any(high < low):
                raise ValueError(f"sampling_box: max corner {high} below min corner {low}")
            object.__setattr__(self, "sampling_box", (low, high))
        object.__setattr__(self, "current_ned", _array(self.current_ned, (3,), "current_ned"))
        object.__setattr__(self, "suggestions", tuple(self.suggestions))


@dataclass(frozen=True)
class ConsoleSnapshot:
    """One console update published by the mission (NED).

    Attributes:
        t: Mission time (s).
        occupied: Occupied voxel centres (N, 3).
        frontier: Frontier voxel centres (M, 3).
        resolution: Voxel size (m).
        vehicles: One view per vehicle.
        structure_mesh: The structure (NED vertices), drawn once: later snapshots may
            pass the same object or None.
    """

    t: float
    occupied: FloatArray
    frontier: FloatArray
    resolution: float
    vehicles: tuple[VehicleView, ...]
    structure_mesh: trimesh.Trimesh | None = None

    def __post_init__(self) -> None:
        if not np.isfinite(self.t):
            raise ValueError(f"ConsoleSnapshot.t: expected a finite mission time in s, got {self.t}")
        if not (np.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"ConsoleSnapshot.resolution: expected a voxel size > 0 m, got {self.resolution}")
        object.__setattr__(self, "occupied", _array(self.occupied, (-1, 3), "occupied"))
        object.__setattr__(self, "frontier", _array(self.frontier, (-1, 3), "frontier"))
        vehicles = tuple(self.vehicles)
        names = [v.name for v in vehicles]
        if len(set(names)) != len(names):
            raise ValueError(f"ConsoleSnapshot.vehicles: vehicle names must be unique, got {names}")
        object.__setattr__(self, "vehicles", vehicles)


@dataclass(frozen=True)
class ActionRecord:
    """One operator action taken on the console (accepted or refused).

    Attributes:
        t: Mission time of the latest snapshot when the action arrived (s).
        client: Browser client id (or ``-1`` for a command issued from code).
        vehicle: Vehicle the action was meant for.
        action: ``select``, ``inject``, ``hold``, ``resume``, ``finish``, or an access
            action: ``unlock``, ``take_control``, ``release_control``.
        accepted: Whether it went through.
        detail: Suggestion id or goal, for the log.
        reason: Why it was refused (None when accepted).
    """

    t: float
    client: int
    vehicle: str
    action: str
    accepted: bool
    detail: str = ""
    reason: str | None = None


@dataclass(frozen=True)
class ConsoleSettings:
    """How the console draws things.

    Attributes:
        vehicle_size: Box ``[length, width, height]`` drawn for vehicles and suggestions (m).
        current_arrow_scale: Arrow length per unit of current speed (m per m/s).
        point_precision: Precision of the voxel point clouds sent to the browser;
            ``float16`` halves the bytes but has about 3 cm steps beyond 32 m.
        depth_colormap: Matplotlib colormap for occupied voxels, shallow to deep.
        max_rays: At most this many sensor rays are drawn (evenly thinned).
        goal_gizmo_scale: Size of the goal gizmo (m).
        max_rate_hz: The page is redrawn at most this often (wall time); snapshots
            published faster replace each other.
        label: Title of the GUI panel.
    """

    vehicle_size: tuple[float, float, float] = (0.46, 0.58, 0.26)
    current_arrow_scale: float = 4.0
    point_precision: Literal["float16", "float32"] = "float32"
    depth_colormap: str = "viridis"
    max_rays: int = 400
    goal_gizmo_scale: float = 1.5
    max_rate_hz: float = 10.0
    label: str = "merrow operator console"

    def __post_init__(self) -> None:
        if len(self.vehicle_size) != 3 or min(self.vehicle_size) <= 0:
            raise ValueError(f"vehicle_size: expected three lengths > 0 m, got {self.vehicle_size}")
        if self.current_arrow_scale <= 0:
            raise ValueError(f"current_arrow_scale: expected > 0 m per m/s, got {self.current_arrow_scale}")
        if self.point_precision not in ("float16", "float32"):
            raise ValueError(f"point_precision: expected 'float16' or 'float32', got {self.point_precision!r}")
        if self.depth_colormap not in colormaps:
            raise ValueError(f"depth_colormap: unknown matplotlib colormap {self.depth_colormap!r}")
        if not self.max_rate_hz > 0:
            raise ValueError(f"max_rate_hz: expected > 0 Hz, got {self.max_rate_hz}")
        if self.max_rays < 0:
            raise ValueError(f"max_rays: expected >= 0, got {self.max_rays}")


class ConsoleSecurityError(RuntimeError):
    """The console refuses to start with an unsafe setting (non-loopback host without token)."""


# ----------------------------------------------------------------------------- frames


def pose_to_zup(eta: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """A NED/FRD pose ``eta`` (6,) as viewer position (3,) and quaternion ``wxyz`` (4,) in z-up/FLU."""
    eta = np.asarray(eta, dtype=float)
    rotation = ned_rotation_to_zup(rotation_matrix(eta[3:6]))
    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return ned_to_zup(eta[:3]), np.array([w, x, y, z])


def goal_to_eta(goal: ArrayLike) -> FloatArray:
    """A goal ``[x, y, z, yaw]`` as ``eta`` with zero roll and pitch."""
    goal = np.asarray(goal, dtype=float)
    return np.array([goal[0], goal[1], goal[2], 0.0, 0.0, goal[3]])


def goal_from_zup(position: ArrayLike, wxyz: ArrayLike) -> FloatArray:
    """A viewer pose (z-up position, FLU-to-z-up ``wxyz``) as a NED goal ``[x, y, z, yaw]``.

    Roll and pitch of the viewer pose are dropped: goals are heading-only.
    """
    w, x, y, z = np.asarray(wxyz, dtype=float)
    rotation_zup = Rotation.from_quat([x, y, z, w]).as_matrix()
    # Both conversions are involutions, so applying them again goes back to NED / FRD.
    rotation_ned = ned_rotation_to_zup(rotation_zup)
    forward = rotation_ned[:, 0]
    yaw = float(np.arctan2(forward[1], forward[0]))
    return np.concatenate([ned_to_zup(position), [yaw]])


def depth_colors(depths: ArrayLike, colormap: str = "viridis") -> np.ndarray:
    """RGB colours (N, 3) uint8 for depths (N,) in metres: shallowest to deepest on the map."""
    depths = np.asarray(depths, dtype=float)
    if depths.size == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    lut = _colormap_lut(colormap)
    low, high = float(depths.min()), float(depths.max())
    index = np.zeros(depths.shape, dtype=np.intp) if high <= low else ((depths - low) * (255.0 / (high - low))).astype(np.intp)
    return lut[np.clip(index, 0, 255)]


@functools.lru_cache(maxsize=8)
def _colormap_lut(name: str) -> np.ndarray:
    lut = (colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3] * 255).astype(np.uint8)
    lut.flags.writeable = False
    return lut


def _segments(points: FloatArray) -> FloatArray:
    """Consecutive points (K, 3) as line segments (K-1, 2, 3)."""
    return np.stack([points[:-1], points[1:]], axis=1)


@dataclass(frozen=True)
class SuggestionScene:
    """A suggestion ready to draw (z-up).

    Attributes:
        id: Suggestion id.
        rank: Rank over all sets.
        source: Generator name.
        utility: Total utility.
        position: Viewer position (3,).
        wxyz: Viewer orientation.
        goal: The NED goal ``[x, y, z, yaw]``.
    """

    id: str
    rank: int
    source: str
    utility: float
    position: FloatArray
    wxyz: FloatArray
    goal: FloatArray


@dataclass(frozen=True)
class VehicleScene:
    """One vehicle ready to draw (z-up; positions in metres).

    Attributes:
        name: Vehicle name.
        estimated: Estimated (position, wxyz).
        true: True (position, wxyz), or None.
        trail: Line segments (K-1, 2, 3) of the trail.
        path: Line segments of the planned path, or None.
        path_points: Planned waypoints (P, 3), or None.
        trajectory: Line segments of the sampled reference, or None.
        suggestions: Suggestions to draw.
        rays: Ray segments (R, 2, 3), or None.
        sampling_box: Centre (3,) and dimensions (3,) of the local box, or None.
        current_arrow: Arrow segment (1, 2, 3) from the vehicle, or None when no current.
    """

    name: str
    estimated: tuple[FloatArray, FloatArray]
    true: tuple[FloatArray, FloatArray] | None
    trail: FloatArray
    path: FloatArray | None
    path_points: FloatArray | None
    trajectory: FloatArray | None
    suggestions: tuple[SuggestionScene, ...]
    rays: FloatArray | None
    sampling_box: tuple[FloatArray, FloatArray] | None
    current_arrow: FloatArray | None


def vehicle_scene(view: VehicleView, settings: ConsoleSettings = ConsoleSettings()) -> VehicleScene:
    """Convert one :class:`VehicleView` (NED) to what is drawn (z-up)."""
    estimated = pose_to_zup(view.estimated_pose)
    trail = ned_to_zup(view.trail)
    path = path_points = None
    if view.planned_path is not None and len(view.planned_path) >= 1:
        path_points = ned_to_zup(view.planned_path[:, :3])
        path = _segments(path_points) if len(path_points) >= 2 else None
    trajectory = None
    if view.trajectory is not None and len(view.trajectory) >= 2:
        trajectory = _segments(ned_to_zup(view.trajectory))
    suggestions = []
    for s in view.suggestions:
        position, wxyz = pose_to_zup(goal_to_eta(s.goal))
        suggestions.append(SuggestionScene(s.id, s.rank, s.source, float(s.utility), position, wxyz, np.asarray(s.goal, dtype=float)))
    rays = None
    if view.selected_rays is not None and len(view.selected_rays[0]) > 0:
        starts, ends = view.selected_rays
        keep = np.linspace(0, len(starts) - 1, min(len(starts), settings.max_rays)).astype(int) if settings.max_rays else np.zeros(0, int)
        rays = np.stack([ned_to_zup(starts[keep]), ned_to_zup(ends[keep])], axis=1)
    box = None
    if view.sampling_box is not None:
        corners = ned_to_zup(np.stack(view.sampling_box))
        box = ((corners[0] + corners[1]) / 2.0, np.abs(corners[1] - corners[0]))
    arrow = None
    if np.linalg.norm(view.current_ned) > 1e-6:
        start = estimated[0]
        arrow = np.stack([start, start + settings.current_arrow_scale * ned_to_zup(view.current_ned)])[None]
    return VehicleScene(
        name=view.name,
        estimated=estimated,
        true=None if view.true_pose is None else pose_to_zup(view.true_pose),
        trail=_segments(trail) if len(trail) >= 2 else np.zeros((0, 2, 3)),
        path=path,
        path_points=path_points,
        trajectory=trajectory,
        suggestions=tuple(suggestions),
        rays=rays,
        sampling_box=box,
        current_arrow=arrow,
    )


# ----------------------------------------------------------------------------- access


def is_loopback(host: str) -> bool:
    """Whether ``host`` only accepts connections from this machine."""
    if host.lower() in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class ConsoleAccess:
    """Who may command which vehicle: token check, one controller per vehicle, the action log.

    Thread-safe; knows nothing about viser, so it is testable without a browser.

    Args:
        operators: Vehicle name -> the queue its mission polls.
        token: Operator token; None means every client is trusted (loopback only).
    """

    def __init__(self, operators: dict[str, QueueOperator], token: str | None = None) -> None:
        if not operators:
            raise ValueError("operators: expected at least one vehicle name -> QueueOperator")
        for name, operator in operators.items():
            if not isinstance(operator, QueueOperator):
                raise TypeError(f"operators[{name!r}]: expected a QueueOperator, got {type(operator).__name__}")
        if token is not None and not token:
            raise ValueError("token: expected a non-empty string or None")
        self._operators = dict(operators)
        self._token = token
        self._lock = threading.Lock()
        self._authenticated: set[int] = set()
        self._controllers: dict[str, int] = {}
        self._log: list[ActionRecord] = []
        self._t = 0.0

    @property
    def vehicles(self) -> tuple[str, ...]:
        """Vehicle names, in the order given."""
        return tuple(self._operators)

    @property
    def token_required(self) -> bool:
        """Whether clients must enter a token before commanding."""
        return self._token is not None

    @property
    def actions(self) -> tuple[ActionRecord, ...]:
        """Every action so far, accepted or refused, in order."""
        with self._lock:
            return tuple(self._log)

    def set_time(self, t: float) -> None:
        """Mission time (s) used to stamp the following actions."""
        with self._lock:
            self._t = float(t)

    def is_authenticated(self, client: int) -> bool:
        """Whether ``client`` may issue commands (token entered, or none required)."""
        with self._lock:
            return self._token is None or client in self._authenticated

    def controller(self, vehicle: str) -> int | None:
        """The client controlling ``vehicle``, or None."""
        with self._lock:
            return self._controllers.get(vehicle)

    def unlock(self, client: int, token: str) -> bool:
        """Check a token entered by ``client``; logged either way."""
        with self._lock:
            ok = self._token is None or hmac.compare_digest(token.encode(), self._token.encode())
            if ok:
                self._authenticated.add(client)
            self._record(client, "*", "unlock", ok, "", None if ok else "wrong token")
        return ok

    def take_control(self, client: int, vehicle: str) -> ActionRecord:
        """Make ``client`` the controller of ``vehicle`` if nobody else is."""
        with self._lock:
            reason = self._refusal(client, vehicle, need_control=False)
            holder = self._controllers.get(vehicle)
            if reason is None and holder is not None and holder != client:
                reason = f"vehicle {vehicle!r} is controlled by client {holder}; view-only"
            if reason is None:
                self._controllers[vehicle] = client
            return self._record(client, vehicle, "take_control", reason is None, "", reason)

    def release_control(self, client: int, vehicle: str) -> ActionRecord:
        """Give up control of ``vehicle`` (if ``client`` had it)."""
        with self._lock:
            ok = self._controllers.get(vehicle) == client
            if ok:
                del self._controllers[vehicle]
            return self._record(client, vehicle, "release_control", ok, "", None if ok else "not the controller")

    def disconnect(self, client: int) -> None:
        """Forget a client: it loses its token and any control it held."""
        with self._lock:
            self._authenticated.discard(client)
            for vehicle in [v for v, c in self._controllers.items() if c == client]:
                del self._controllers[vehicle]
                logger.info("console: client %d disconnected, %s has no controller", client, vehicle)

    def command(self, client: int, vehicle: str, action: Action | str, *, suggestion_id: str | None = None, goal: ArrayLike | None = None) -> ActionRecord:
        """Check and forward one operator command to the vehicle's queue.

        Args:
            client: Browser client id.
            vehicle: Vehicle name.
            action: What is asked for.
            suggestion_id: For ``select``.
            goal: For ``inject``: ``[x, y, z, yaw]`` NED (m, rad).

        Returns:
            The record of the action (``accepted`` False with a reason when refused).
        """
        try:
            action = Action(action)
        except ValueError:
            return self._locked_record(client, vehicle, str(action), False, "", f"unknown action; expected one of {[a.value for a in Action]}")
        goal_array = None
        detail = ""
        reason = None
        if action is Action.SELECT:
            detail = str(suggestion_id)
            if not suggestion_id:
                reason = "select needs a suggestion id"
        elif action is Action.INJECT:
            goal_array = None if goal is None else np.asarray(goal, dtype=float)
            detail = str(None if goal_array is None else np.round(goal_array, 3).tolist())
            if goal_array is None or goal_array.shape != (4,) or not np.all(np.isfinite(goal_array)):
                reason = f"inject needs a finite goal [x, y, z, yaw], got {goal}"
        with self._lock:
            reason = self._refusal(client, vehicle, need_control=True) or reason
            if reason is None:
                self._operators[vehicle].push(action, suggestion_id=suggestion_id if action is Action.SELECT else None, goal=goal_array)
            return self._record(client, vehicle, action.value, reason is None, detail, reason)

    def _refusal(self, client: int, vehicle: str, need_control: bool) -> str | None:
        if vehicle not in self._operators:
            return f"unknown vehicle {vehicle!r}; expected one of {list(self._operators)}"
        if self._token is not None and client not in self._authenticated:
            return "no operator token entered"
        holder = self._controllers.get(vehicle)
        if need_control and holder != client:
            return "take control first" if holder is None else f"vehicle {vehicle!r} is controlled by client {holder}; view-only"
        return None

    def _locked_record(self, client: int, vehicle: str, action: str, accepted: bool, detail: str, reason: str | None) -> ActionRecord:
        with self._lock:
            return self._record(client, vehicle, action, accepted, detail, reason)

    def _record(self, client: int, vehicle: str, action: str, accepted: bool, detail: str, reason: str | None) -> ActionRecord:
        record = ActionRecord(self._t, client, vehicle, action, accepted, detail, reason)
        self._log.append(record)
        if accepted:
            logger.info("console t=%.2f s client %d %s %s %s", record.t, client, vehicle, action, detail)
        else:
            logger.warning("console t=%.2f s client %d %s %s %s refused: %s", record.t, client, vehicle, action, detail, reason)
        return record


# ----------------------------------------------------------------------------- console

_GREEN = (40, 220, 60)
_FRONTIER = (0, 255, 0)
_HIGHLIGHT = (255, 210, 0)
_ESTIMATED = (255, 140, 0)
_TRUE = (230, 230, 230)
_TRAIL = (255, 255, 255)
_PATH = (0, 170, 255)
_TRAJECTORY = (255, 60, 200)
_RAYS = (255, 235, 80)
_BOX = (255, 230, 0)
_CURRENT = (80, 160, 255)


class _ClientState:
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
        # Render thread and GUI callbacks both rebuild this browser's widgets.
        self.lock = threading.RLock()


class OperatorConsole:
    """Web operator console served by viser.

    Args:
        operators: Vehicle name -> :class:`QueueOperator` polled by that vehicle's mission.
        host: Interface to bind; anything but loopback requires a token.
        port: TCP port (0 picks a free one; see :attr:`port`).
        token: Operator token; when None, ``MERROW_CONSOLE_TOKEN`` is used if set.
        settings: Drawing settings.

    Raises:
        ConsoleSecurityError: when binding to a non-loopback host without a token.
    """

    def __init__(
        self,
        operators: dict[str, QueueOperator],
        host: str = "127.0.0.1",
        port: int = 8080,
        token: str | None = None,
        settings: ConsoleSettings = ConsoleSettings(),
    ) -> None:
        if token is None:
            token = os.environ.get(TOKEN_ENV) or None
        if not is_loopback(host) and token is None:
            raise ConsoleSecurityError(
                f"refusing to serve the operator console on {host!r} without an operator token: "
                f"pass one (--token) or set {TOKEN_ENV}, or bind to 127.0.0.1"
            )
        if not (0 <= int(port) <= 65535):
            raise ValueError(f"port: expected 0..65535, got {port}")
        self.access = ConsoleAccess(operators, token)
        self.host = host
        self._requested_port = int(port)
        self.settings = settings
        self._server: viser.ViserServer | None = None
        self._clients: dict[int, _ClientState] = {}
        self._lock = threading.RLock()
        self._latest: ConsoleSnapshot | None = None
        self._shown: ConsoleSnapshot | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._frames = 0
        self._render_seconds: deque[float] = deque(maxlen=500)
        self._structure: trimesh.Trimesh | None = None
        self._camera_on_map = False
        self._min_period = 1.0 / settings.max_rate_hz
        self._last_render_start = -np.inf
        self._drawn: dict[str, object] = {}
        self._suggestion_nodes: dict[str, list[tuple[viser.BoxHandle, viser.BoxHandle, viser.LabelHandle]]] = {}
        self._slot_ids: dict[str, list[str]] = {}
        self._suggestion_keys: dict[str, tuple] = {}

    # -- lifecycle

    def setup(self) -> None:
        """Start the web server and the render thread."""
        if self._server is not None:
            return
        self._stop.clear()
        self._server = viser.ViserServer(host=self.host, port=self._requested_port, label=self.settings.label, verbose=False)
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
        logger.info("operator console on http://%s:%d (token %s)", self.host, self.port, "required" if self.access.token_required else "not required")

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
    def url(self) -> str:
        """Address of the page."""
        return f"http://{self.host}:{self.port}"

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
        """Whether a snapshot published now would be drawn without waiting: the previous one
        is drawn and the rate limit allows another. Lets the mission skip building snapshots
        nobody would see (it runs faster than real time; the page is refreshed in wall time)."""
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
        size = snapshot.resolution
        if snapshot.structure_mesh is not None and snapshot.structure_mesh is not self._structure:
            vertices = ned_to_zup(snapshot.structure_mesh.vertices).astype(np.float32)
            scene.add_mesh_simple("/structure", vertices, np.asarray(snapshot.structure_mesh.faces, np.uint32), color=(150, 150, 160), opacity=0.35)
            self._structure = snapshot.structure_mesh
        previous = self._shown
        if previous is None or (not self._camera_on_map and len(snapshot.occupied)):
            self._place_camera(snapshot)
            self._camera_on_map = len(snapshot.occupied) > 0
        if previous is None or not _same(previous.occupied, snapshot.occupied) or previous.resolution != size:
            points = ned_to_zup(snapshot.occupied)
            scene.add_point_cloud("/map/occupied", points, depth_colors(snapshot.occupied[:, 2], self.settings.depth_colormap), point_size=size, point_shape="square", precision=self.settings.point_precision, point_shading="flat")
        if previous is None or not _same(previous.frontier, snapshot.frontier) or previous.resolution != size:
            scene.add_point_cloud("/map/frontier", ned_to_zup(snapshot.frontier), _FRONTIER, point_size=size, point_shape="square", precision=self.settings.point_precision, point_shading="flat")
        for view in snapshot.vehicles:
            self._render_vehicle(scene, vehicle_scene(view, self.settings))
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

    def _render_vehicle(self, scene: viser.SceneApi, v: VehicleScene) -> None:
        base = "/vehicles/" + v.name.replace("/", "_")
        dims = self.settings.vehicle_size
        self._pose_node(scene, f"{base}/estimated", v.estimated, lambda name: scene.add_box(name, _ESTIMATED, dims))
        if v.true is not None:
            self._pose_node(scene, f"{base}/true", v.true, lambda name: scene.add_box(name, _TRUE, dims, wireframe=True))
        true_box = self._drawn.get(f"{base}/true")
        if true_box is not None:
            true_box.visible = v.true is not None
        self._lines(scene, f"{base}/trail", v.trail, _TRAIL, 0.03)
        self._lines(scene, f"{base}/path", v.path, _PATH, 0.05)
        self._lines(scene, f"{base}/trajectory", v.trajectory, _TRAJECTORY, 0.03)
        self._lines(scene, f"{base}/rays", v.rays, _RAYS, 0.01)
        # The box and the current arrow follow the vehicle every update: their nodes are
        # moved, and only made anew when their shape changes (a new node per update
        # keeps the page busy building and freeing geometry for hours).
        self._moving_node(
            scene,
            f"{base}/sampling_box",
            None if v.sampling_box is None else v.sampling_box[0],
            None if v.sampling_box is None else np.round(v.sampling_box[1], 3),
            lambda name, dims: scene.add_box(name, _BOX, tuple(dims), wireframe=True),
        )
        arrow = None if v.current_arrow is None else v.current_arrow[0]
        self._moving_node(
            scene,
            f"{base}/current",
            None if arrow is None else arrow[0],
            None if arrow is None else np.round(arrow[1] - arrow[0], 2),
            lambda name, vector: scene.add_arrows(name, np.stack([np.zeros(3), vector])[None], _CURRENT, shaft_radius=0.04, head_radius=0.12, head_length=0.3),
        )
        suggestion_key = tuple((s.id, s.rank, s.source, round(s.utility, 3), tuple(np.round(s.goal, 4))) for s in v.suggestions)
        if self._suggestion_keys.get(v.name) != suggestion_key:
            self._draw_suggestions(scene, base, v)
            self._suggestion_keys[v.name] = suggestion_key

    def _draw_suggestions(self, scene: viser.SceneApi, base: str, v: VehicleScene) -> None:
        # One slot (box, nose, label) per rank position, reused across suggestion
        # cycles: moving a node is much cheaper than creating it.
        dims = self.settings.vehicle_size
        slots = self._suggestion_nodes.setdefault(v.name, [])
        ids = self._slot_ids.setdefault(v.name, [])
        while len(slots) < len(v.suggestions):
            index = len(slots)
            node = f"{base}/suggestions/s{index}"
            box = scene.add_box(node, _GREEN, dims, opacity=0.8)
            nose = scene.add_box(f"{node}/nose", _GREEN, (dims[0] * 0.3, dims[1] * 0.3, dims[2] * 0.3), position=(dims[0] * 0.6, 0.0, 0.0))
            label = scene.add_label(f"{node}/label", "", position=(0.0, 0.0, dims[2]))
            for handle in (box, nose):
                handle.on_click(self._make_click(v.name, index))
            slots.append((box, nose, label))
            ids.append("")
        for index, (box, _, label) in enumerate(slots):
            if index < len(v.suggestions):
                s = v.suggestions[index]
                box.position = s.position
                box.wxyz = s.wxyz
                label.text = f"#{s.rank} {s.source} u={s.utility:.2f}"
                box.visible = True
                ids[index] = s.id
            elif box.visible:
                box.visible = False
                ids[index] = ""

    def _moving_node(self, scene: viser.SceneApi, name: str, position: FloatArray | None, shape: FloatArray | None, make: Callable[[str, FloatArray], Any]) -> None:
        """A node at ``position`` whose geometry depends only on ``shape``: made again only
        when ``shape`` changes, else moved; hidden when ``shape`` is None."""
        handle = self._drawn.get(name)
        drawn_shape = self._drawn.get(name + ":shape")
        if shape is None or position is None:
            if handle is not None:
                handle.visible = False
            return
        if handle is None or drawn_shape is None or not _same(drawn_shape, shape):  # type: ignore[arg-type]
            handle = make(name, shape)
            self._drawn[name] = handle
            self._drawn[name + ":shape"] = shape
        handle.position = position
        handle.visible = True

    def _pose_node(self, scene: viser.SceneApi, name: str, pose: tuple[FloatArray, FloatArray], make: Callable[[str], Any]) -> None:
        handle = self._drawn.get(name)
        if handle is None:
            handle = make(name)
            self._drawn[name] = handle
        handle.position = pose[0]
        handle.wxyz = pose[1]

    def _lines(self, scene: viser.SceneApi, name: str, segments: FloatArray | None, color: tuple[int, int, int], thickness: float) -> None:
        key = name + ":data"
        if _same_key(self._drawn.get(key), segments):
            return
        handle = self._drawn.get(name)
        if segments is None or len(segments) == 0:
            if handle is not None:
                handle.visible = False
        elif handle is None:
            self._drawn[name] = scene.add_line_segments(name, segments, color, thickness=thickness)
        else:
            handle.points = np.asarray(segments, dtype=np.float32)
            handle.visible = True
        self._drawn[key] = segments

    # -- clients

    def _on_connect(self, client: viser.ClientHandle) -> None:
        state = _ClientState(client, self.access.vehicles[0])
        gui = client.gui
        g = state.gui
        g["status"] = gui.add_markdown("Waiting for the mission...")
        g["access"] = gui.add_markdown("")
        if self.access.token_required:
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
        g["goal_xyz"].on_update(lambda event: self._goal_fields_changed(state))
        g["goal_yaw"].on_update(lambda event: self._goal_fields_changed(state))
        state.gizmo = client.scene.add_transform_controls("/goal_gizmo", scale=self.settings.goal_gizmo_scale, disable_sliders=True)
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
                ids = self._slot_ids.get(vehicle, [])
                suggestion_id = ids[slot] if slot < len(ids) else ""
            if state is not None and suggestion_id:
                if state.vehicle != vehicle:
                    self._set_vehicle(state, vehicle)
                self._pend(state, suggestion_id)

        return on_click

    def _notify(self, state: _ClientState, record: ActionRecord) -> None:
        if not record.accepted:
            state.client.add_notification(f"{record.action} refused", record.reason or "", color="red", auto_close_seconds=5.0)

    def _unlock(self, state: _ClientState) -> None:
        ok = self.access.unlock(state.client.client_id, str(state.gui["token"].value))
        state.gui["token"].value = ""
        if ok:
            state.gui["token"].visible = False
            state.gui["unlock"].visible = False
        else:
            state.client.add_notification("Wrong token", "commands stay refused", color="red", auto_close_seconds=5.0)
        self._refresh_access(state)

    def _take(self, state: _ClientState) -> None:
        self._notify(state, self.access.take_control(state.client.client_id, state.vehicle))
        self._refresh_all_access()

    def _release(self, state: _ClientState) -> None:
        self.access.release_control(state.client.client_id, state.vehicle)
        self._refresh_all_access()

    def _simple(self, state: _ClientState, action: Action) -> None:
        self._notify(state, self.access.command(state.client.client_id, state.vehicle, action))

    def _confirm(self, state: _ClientState) -> None:
        if state.pending is None:
            state.client.add_notification("Nothing selected", "click a suggestion first", color="yellow", auto_close_seconds=4.0)
            return
        record = self.access.command(state.client.client_id, state.vehicle, Action.SELECT, suggestion_id=state.pending)
        self._notify(state, record)
        if record.accepted:
            state.gui["pending"].content = f"Sent: select **{state.pending}**"

    def _goal(self, state: _ClientState) -> FloatArray:
        xyz = np.asarray(state.gui["goal_xyz"].value, dtype=float)
        return np.array([xyz[0], xyz[1], xyz[2], np.deg2rad(float(state.gui["goal_yaw"].value))])

    def _inject(self, state: _ClientState) -> None:
        self._notify(state, self.access.command(state.client.client_id, state.vehicle, Action.INJECT, goal=self._goal(state)))

    def _goal_at_vehicle(self, state: _ClientState) -> None:
        view = self._view(state)
        if view is None:
            return
        eta = view.estimated_pose
        self._set_goal_fields(state, np.array([eta[0], eta[1], eta[2], eta[5]]))
        state.goal_placed = True

    def _set_goal_fields(self, state: _ClientState, goal: FloatArray) -> None:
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

    def _goal_fields_changed(self, state: _ClientState) -> None:
        if state.syncing or state.gizmo is None:
            return
        position, wxyz = pose_to_zup(goal_to_eta(self._goal(state)))
        state.gizmo.position = position
        state.gizmo.wxyz = wxyz

    def _gizmo_moved(self, state: _ClientState) -> None:
        if state.syncing or state.gizmo is None:
            return
        goal = goal_from_zup(state.gizmo.position, state.gizmo.wxyz)
        state.syncing = True
        try:
            state.gui["goal_xyz"].value = tuple(float(v) for v in np.round(goal[:3], 3))
            state.gui["goal_yaw"].value = float(np.round(np.rad2deg(goal[3]), 2))
        finally:
            state.syncing = False

    def _switch_vehicle(self, state: _ClientState) -> None:
        self._set_vehicle(state, str(state.gui["vehicle"].value))

    def _set_vehicle(self, state: _ClientState, vehicle: str) -> None:
        state.vehicle = vehicle
        state.pending = None
        if "vehicle" in state.gui and state.gui["vehicle"].value != vehicle:
            state.gui["vehicle"].value = vehicle
        self._clear_highlight(state)
        self._refresh_access(state)
        if self._shown is not None:
            self._refresh_client(state, self._shown)

    def _pend_row(self, state: _ClientState, slot: int) -> None:
        with state.lock:
            suggestion_id = state.row_suggestions[slot] if slot < len(state.row_suggestions) else ""
            if suggestion_id:
                self._pend_locked(state, suggestion_id)

    def _pend(self, state: _ClientState, suggestion_id: str) -> None:
        with state.lock:
            self._pend_locked(state, suggestion_id)

    def _pend_locked(self, state: _ClientState, suggestion_id: str) -> None:
        view = self._view(state)
        suggestion = None if view is None else next((s for s in view.suggestions if s.id == suggestion_id), None)
        if suggestion is None:
            return
        state.pending = suggestion_id
        terms = view.suggestion_breakdowns.get(suggestion_id, {})
        lines = [f"Selected **{suggestion_id}** (#{suggestion.rank}, {suggestion.source}), utility **{suggestion.utility:.3f}**"]
        lines += [f"- {name}: {value:.3f}" for name, value in terms.items()]
        state.gui["pending"].content = "\n".join(lines)
        self._clear_highlight(state)
        position, wxyz = pose_to_zup(goal_to_eta(suggestion.goal))
        dims = tuple(1.3 * d for d in self.settings.vehicle_size)
        state.highlight = state.client.scene.add_box("/highlight", _HIGHLIGHT, dims, wireframe=True, position=position, wxyz=wxyz)

    def _clear_highlight(self, state: _ClientState) -> None:
        if state.highlight is not None:
            state.highlight.remove()
            state.highlight = None

    def _view(self, state: _ClientState) -> VehicleView | None:
        snapshot = self._shown
        if snapshot is None:
            return None
        return next((v for v in snapshot.vehicles if v.name == state.vehicle), None)

    def _refresh_all_access(self) -> None:
        with self._lock:
            states = list(self._clients.values())
        for state in states:
            self._refresh_access(state)

    def _refresh_access(self, state: _ClientState) -> None:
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

    def _refresh_client(self, state: _ClientState, snapshot: ConsoleSnapshot) -> None:
        with state.lock:
            self._refresh_client_locked(state, snapshot)

    def _refresh_client_locked(self, state: _ClientState, snapshot: ConsoleSnapshot) -> None:
        if not state.connected:
            return
        rows = []
        for v in snapshot.vehicles:
            countdown = "-" if v.status.seconds_to_autonomy is None else f"{v.status.seconds_to_autonomy:.0f} s"
            marker = " (you)" if v.name == state.vehicle else ""
            rows.append(f"| {v.name}{marker} | {v.status.mode} | {countdown} |")
        state.gui["status"].content = f"**t = {snapshot.t:.1f} s**\n\n| vehicle | mode | to autonomy |\n|---|---|---|\n" + "\n".join(rows)
        view = self._view(state)
        if view is None:
            return
        if not state.goal_placed:
            self._goal_at_vehicle(state)
        state.gui["rejection"].content = "" if view.last_rejection is None else f"Last goal refused: {view.last_rejection}"
        ids = tuple(f"{s.id}:{s.utility:.3f}" for s in view.suggestions)
        if ids != state.row_ids:
            # One button per rank position, relabelled at each cycle (removing and adding
            # widgets every cycle churns the page for as long as the mission runs).
            while len(state.rows) < len(view.suggestions):
                with state.gui["rows"]:
                    row = state.client.gui.add_button("")
                row.on_click(lambda event, slot=len(state.rows): self._pend_row(state, slot))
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


def _array(value: ArrayLike, shape: tuple[int, ...], what: str) -> FloatArray:
    array = np.asarray(value, dtype=float)
    if array.size == 0 and len(shape) == 2:
        array = array.reshape(0, shape[1])
    if array.ndim != len(shape) or any(s not in (-1, a) for s, a in zip(shape, array.shape)):
        raise ValueError(f"{what}: expected shape {tuple('N' if s == -1 else s for s in shape)}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what}: expected finite values")
    return array


def _same(a: FloatArray, b: FloatArray) -> bool:
    return a is b or (a.shape == b.shape and np.array_equal(a, b))


def _same_key(a: object, b: object) -> bool:
    if a is None or b is None:
        return a is b
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and _same(a, b)
