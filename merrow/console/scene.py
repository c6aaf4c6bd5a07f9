"""The console's 3D scene: NED -> z-up conversion and the viser scene nodes drawn from a snapshot.

Everything arriving here is NED (x north, y east, z down) with FRD bodies; the
conversion to the viewer's z-up frame (x east, y north, z up, FLU bodies) happens only
in this module, with :func:`merrow.frames.ned_to_zup` and
:func:`merrow.frames.ned_rotation_to_zup`. Both maps are their own inverse, which is
how goals placed in the page are turned back into NED.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Literal

import numpy as np
import viser
from matplotlib import colormaps
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from merrow.console.snapshot import ConsoleSnapshot, VehicleView
from merrow.frames import FloatArray, ned_rotation_to_zup, ned_to_zup, rotation_matrix

if TYPE_CHECKING:
    import trimesh

_GREEN = (40, 220, 60)
_FRONTIER = (0, 255, 0)
_ESTIMATED = (255, 140, 0)
_TRUE = (230, 230, 230)
TRAIL_COLOUR = (255, 255, 255)
"""Colour of a vehicle's trail outside a fleet that divides its work."""
_PATH = (0, 170, 255)
_TRAJECTORY = (255, 60, 200)
_RAYS = (255, 235, 80)
_BOX = (255, 230, 0)
_CURRENT = (80, 160, 255)
SHARE_COLOURS: tuple[tuple[str, tuple[int, int, int]], ...] = (
    ("green", (0, 255, 0)),
    ("magenta", (255, 0, 255)),
    ("cyan", (0, 230, 255)),
    ("red", (255, 60, 60)),
    ("yellow", (255, 230, 0)),
    ("blue", (70, 110, 255)),
)
"""Colour (name, RGB) of the frontier in each vehicle's share, by vehicle index (repeating)."""


def share_colour(index: int) -> tuple[str, tuple[int, int, int]]:
    """Name and RGB of the share colour of the vehicle at ``index``."""
    return SHARE_COLOURS[index % len(SHARE_COLOURS)]


def status_table(snapshot: ConsoleSnapshot, you: str | None) -> str:
    """The vehicles' status as a markdown table.

    Mode and time to autonomy and, for a fleet that divides its work, the colour and
    size (frontier voxels) of each one's share.
    """
    owner = snapshot.frontier_owner
    shares = None if owner is None else np.bincount(owner, minlength=len(snapshot.vehicles))
    header = "| vehicle | mode | to autonomy |" + ("" if shares is None else " frontier share (trail colour) |")
    rows = [header, "|---|---|---|" + ("" if shares is None else "---|")]
    for index, v in enumerate(snapshot.vehicles):
        countdown = "-" if v.status.seconds_to_autonomy is None else f"{v.status.seconds_to_autonomy:.0f} s"
        marker = " (you)" if v.name == you else ""
        share = "" if shares is None else f" {share_colour(index)[0]}: {shares[index]} |"
        rows.append(f"| {v.name}{marker} | {v.status.mode} | {countdown} |{share}")
    return f"**t = {snapshot.t:.1f} s**\n\n" + "\n".join(rows)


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
    index = (
        np.zeros(depths.shape, dtype=np.intp)
        if high <= low
        else ((depths - low) * (255.0 / (high - low))).astype(np.intp)
    )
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
        suggestions.append(
            SuggestionScene(s.id, s.rank, s.source, float(s.utility), position, wxyz, np.asarray(s.goal, dtype=float))
        )
    rays = None
    if view.selected_rays is not None and len(view.selected_rays[0]) > 0:
        starts, ends = view.selected_rays
        keep = (
            np.linspace(0, len(starts) - 1, min(len(starts), settings.max_rays)).astype(int)
            if settings.max_rays
            else np.zeros(0, int)
        )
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


ClickFactory = Callable[[str, int], Callable[[viser.SceneNodePointerEvent], None]]
"""Makes the click handler of suggestion slot ``slot`` of vehicle ``vehicle``."""


class SceneNodes:
    """The scene nodes shared by every browser: structure, map, vehicles, suggestions.

    Nodes are made once and then moved or hidden (a new node per update keeps the page
    busy building and freeing geometry for hours). Used by the console's render thread only.

    Args:
        settings: Drawing settings.
        on_click: Makes the click handler of a suggestion slot.
    """

    def __init__(self, settings: ConsoleSettings, on_click: ClickFactory) -> None:
        self.settings = settings
        self._on_click = on_click
        self.drawn: dict[str, object] = {}
        """Node name -> handle (and ``name:shape`` / ``name:data`` -> what it was drawn from)."""
        self.slot_ids: dict[str, list[str]] = {}
        """Vehicle name -> suggestion id shown by each slot (``""`` hidden)."""
        self._structure: trimesh.Trimesh | None = None
        self._suggestion_nodes: dict[str, list[tuple[viser.BoxHandle, viser.BoxHandle, viser.LabelHandle]]] = {}
        self._suggestion_keys: dict[str, tuple] = {}

    def draw_structure(self, scene: viser.SceneApi, snapshot: ConsoleSnapshot) -> None:
        """Draw the structure mesh when the snapshot brings a new one."""
        if snapshot.structure_mesh is not None and snapshot.structure_mesh is not self._structure:
            vertices = ned_to_zup(snapshot.structure_mesh.vertices).astype(np.float32)
            scene.add_mesh_simple(
                "/structure",
                vertices,
                np.asarray(snapshot.structure_mesh.faces, np.uint32),
                color=(150, 150, 160),
                opacity=0.35,
            )
            self._structure = snapshot.structure_mesh

    def draw_map(self, scene: viser.SceneApi, snapshot: ConsoleSnapshot, previous: ConsoleSnapshot | None) -> None:
        """Draw the occupied and frontier voxels where they changed since ``previous``."""
        size = snapshot.resolution
        if previous is None or not _same(previous.occupied, snapshot.occupied) or previous.resolution != size:
            points = ned_to_zup(snapshot.occupied)
            scene.add_point_cloud(
                "/map/occupied",
                points,
                depth_colors(snapshot.occupied[:, 2], self.settings.depth_colormap),
                point_size=size,
                point_shape="square",
                precision=self.settings.point_precision,
                point_shading="flat",
            )
        owner = snapshot.frontier_owner
        if (
            previous is None
            or not _same(previous.frontier, snapshot.frontier)
            or previous.resolution != size
            or not _same_key(previous.frontier_owner, owner)
        ):
            colours: Any = _FRONTIER
            if owner is not None:
                palette = np.array([share_colour(i)[1] for i in range(len(snapshot.vehicles))], dtype=np.uint8)
                colours = palette[owner].reshape(-1, 3)
            scene.add_point_cloud(
                "/map/frontier",
                ned_to_zup(snapshot.frontier),
                colours,
                point_size=size,
                point_shape="square",
                precision=self.settings.point_precision,
                point_shading="flat",
            )

    def draw_vehicle(
        self, scene: viser.SceneApi, v: VehicleScene, trail_colour: tuple[int, int, int] = TRAIL_COLOUR
    ) -> None:
        """Draw one vehicle: boxes, trail, path, trajectory, rays, sampling box, current, suggestions.

        ``trail_colour`` is the colour of its trail (a fleet's vehicle: its share colour).
        """
        base = "/vehicles/" + v.name.replace("/", "_")
        dims = self.settings.vehicle_size
        self._pose_node(f"{base}/estimated", v.estimated, lambda name: scene.add_box(name, _ESTIMATED, dims))
        if v.true is not None:
            self._pose_node(f"{base}/true", v.true, lambda name: scene.add_box(name, _TRUE, dims, wireframe=True))
        true_box = self.drawn.get(f"{base}/true")
        if true_box is not None:
            true_box.visible = v.true is not None  # type: ignore[attr-defined]
        self._lines(scene, f"{base}/trail", v.trail, trail_colour, 0.03)
        self._lines(scene, f"{base}/path", v.path, _PATH, 0.05)
        self._lines(scene, f"{base}/trajectory", v.trajectory, _TRAJECTORY, 0.03)
        self._lines(scene, f"{base}/rays", v.rays, _RAYS, 0.01)
        # The box and the current arrow follow the vehicle every update: their nodes are
        # moved, and only made anew when their shape changes.
        self._moving_node(
            f"{base}/sampling_box",
            None if v.sampling_box is None else v.sampling_box[0],
            None if v.sampling_box is None else np.round(v.sampling_box[1], 3),
            lambda name, dims: scene.add_box(name, _BOX, tuple(dims), wireframe=True),
        )
        arrow = None if v.current_arrow is None else v.current_arrow[0]
        self._moving_node(
            f"{base}/current",
            None if arrow is None else arrow[0],
            None if arrow is None else np.round(arrow[1] - arrow[0], 2),
            lambda name, vector: scene.add_arrows(
                name,
                np.stack([np.zeros(3), vector])[None],
                _CURRENT,
                shaft_radius=0.04,
                head_radius=0.12,
                head_length=0.3,
            ),
        )
        suggestion_key = tuple(
            (s.id, s.rank, s.source, round(s.utility, 3), tuple(np.round(s.goal, 4))) for s in v.suggestions
        )
        if self._suggestion_keys.get(v.name) != suggestion_key:
            self._draw_suggestions(scene, base, v)
            self._suggestion_keys[v.name] = suggestion_key

    def _draw_suggestions(self, scene: viser.SceneApi, base: str, v: VehicleScene) -> None:
        # One slot (box, nose, label) per rank position, reused across suggestion
        # cycles: moving a node is much cheaper than creating it.
        dims = self.settings.vehicle_size
        slots = self._suggestion_nodes.setdefault(v.name, [])
        ids = self.slot_ids.setdefault(v.name, [])
        while len(slots) < len(v.suggestions):
            index = len(slots)
            node = f"{base}/suggestions/s{index}"
            box = scene.add_box(node, _GREEN, dims, opacity=0.8)
            nose = scene.add_box(
                f"{node}/nose",
                _GREEN,
                (dims[0] * 0.3, dims[1] * 0.3, dims[2] * 0.3),
                position=(dims[0] * 0.6, 0.0, 0.0),
            )
            label = scene.add_label(f"{node}/label", "", position=(0.0, 0.0, dims[2]))
            for handle in (box, nose):
                handle.on_click(self._on_click(v.name, index))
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

    def _moving_node(
        self, name: str, position: FloatArray | None, shape: FloatArray | None, make: Callable[[str, FloatArray], Any]
    ) -> None:
        """Show a node at ``position`` whose geometry depends only on ``shape``.

        It is made again only when ``shape`` changes, else moved; hidden when ``shape`` is None.
        """
        handle: Any = self.drawn.get(name)
        drawn_shape = self.drawn.get(name + ":shape")
        if shape is None or position is None:
            if handle is not None:
                handle.visible = False
            return
        if handle is None or drawn_shape is None or not _same(drawn_shape, shape):  # type: ignore[arg-type]
            handle = make(name, shape)
            self.drawn[name] = handle
            self.drawn[name + ":shape"] = shape
        handle.position = position
        handle.visible = True

    def _pose_node(self, name: str, pose: tuple[FloatArray, FloatArray], make: Callable[[str], Any]) -> None:
        handle: Any = self.drawn.get(name)
        if handle is None:
            handle = make(name)
            self.drawn[name] = handle
        handle.position = pose[0]
        handle.wxyz = pose[1]

    def _lines(
        self,
        scene: viser.SceneApi,
        name: str,
        segments: FloatArray | None,
        color: tuple[int, int, int],
        thickness: float,
    ) -> None:
        key = name + ":data"
        if _same_key(self.drawn.get(key), segments):
            return
        handle: Any = self.drawn.get(name)
        if segments is None or len(segments) == 0:
            if handle is not None:
                handle.visible = False
        elif handle is None:
            self.drawn[name] = scene.add_line_segments(name, segments, color, thickness=thickness)
        else:
            handle.points = np.asarray(segments, dtype=np.float32)
            handle.visible = True
        self.drawn[key] = segments


def _same(a: FloatArray, b: FloatArray) -> bool:
    return a is b or (a.shape == b.shape and np.array_equal(a, b))


def _same_key(a: object, b: object) -> bool:
    if a is None or b is None:
        return a is b
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and _same(a, b)
