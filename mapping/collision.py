"""Collision world: the vehicle box against a coal octree of the map's obstacles.

The obstacles are voxel cubes (side = map resolution, NED world frame) built from
the occupied voxels of an :class:`~merrow.mapping.occupancy.OccupancyMap` and its
unknown voxels: by default unknown is an obstacle everywhere inside the bounds except
where a sensor ray or the vehicle's body cleared it (rule and the two other policies
in :meth:`CollisionWorld.update_from_map`). The vehicle is an oriented box centred on
the body origin, turned by yaw only (roll and pitch of an ROV stay small), grown
on every side by the safety margin (a sharp inflated box: it contains coal's
rounded ``security_margin`` padding, so it is the conservative choice, and it is
the same geometry in coal and in the python-fcl cross-check).

A rebuild constructs a complete new octree and swaps one reference at the end, so
it can run in a worker thread while another thread (planner, safety monitor) keeps
querying: the reader sees either the old or the new world, never a half-built one.
Queries themselves reuse one request/transform per world: query one world from one
thread at a time (give each thread its own world to query in parallel).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, cast, get_args

import coal

# Optional (merrow[fcl]); only fcl_cross_check uses it. Loading it at import time, when it is
# installed, keeps mission results as they were: it bundles octomap 1.9.8, and whether and when
# it is loaded changes them (C++ symbols of two octomap versions in one process).
try:
    import fcl
except ImportError:
    fcl = None
import numpy as np
import octomap
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from merrow import checks
from merrow.frames import FloatArray, wrap_angle
from merrow.mapping.dense_view import DenseView, VoxelState

if TYPE_CHECKING:
    from merrow.mapping.occupancy import OccupancyMap

logger = logging.getLogger(__name__)

__all__ = ["CollisionSettings", "CollisionWorld", "CrossCheckResult", "UnknownPolicy", "octomap_binary_data"]

UnknownPolicy = Literal["obstacle", "near_structure", "passable"]


@dataclass(frozen=True)
class CollisionSettings:
    """How the vehicle is checked against the map.

    Attributes:
        margin: Safety margin (m) added on every side of the vehicle box for the
            collision queries (not for :meth:`CollisionWorld.clearance`).
        unknown: What unknown voxels inside the map bounds are (rules in
            :meth:`CollisionWorld.update_from_map`): ``obstacle`` everywhere except
            where sensors or the vehicle's body cleared them (the safe default);
            ``near_structure`` only within ``unknown_margin`` of an occupied voxel (the
            former rule: unseen water away from the mapped surfaces counts as free, kept
            to measure what the safe rule costs); ``passable``: never.
        unknown_margin: Distance (m, per axis) from an occupied voxel within which
            unknown voxels are obstacles under ``near_structure``.
        swept_step: Largest distance (m) between two checked poses of a motion
            segment; ``None`` uses ``min(margin / 2, resolution)`` (with a zero margin,
            half the resolution).
        swept_yaw_step: Largest yaw change (rad) between two checked poses of a motion.
    """

    margin: float = 0.5
    unknown: UnknownPolicy = "obstacle"
    unknown_margin: float = 1.5
    swept_step: float | None = None
    swept_yaw_step: float = 0.1

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "unknown", get_args(UnknownPolicy))
        checks.non_negative(self, "margin", "unknown_margin")
        checks.positive(self, "swept_step", "swept_yaw_step")


@dataclass(frozen=True)
class CrossCheckResult:
    """Agreement of coal and python-fcl on the same poses.

    Attributes:
        n_poses: Number of poses checked.
        n_collisions: Poses that coal reports in collision.
        disagreements: Indices of the poses where the two libraries differ.
    """

    n_poses: int
    n_collisions: int
    disagreements: NDArray[np.int64]

    @property
    def agree(self) -> bool:
        """True when both libraries gave the same answer on every pose."""
        return self.disagreements.size == 0


@dataclass(frozen=True)
class _Snapshot:
    """One immutable build of the world; kept whole so coal objects stay referenced."""

    obstacles: FloatArray
    resolution: float
    tree: object | None
    collide: Callable[..., int] | None  # coal.ComputeCollision: (tf1, tf2, request, result) -> contacts
    version: int
    reach: _Reachability | None = None
    occupied: FloatArray | None = None
    # The occupied-only octree, built on first use (it is only asked why a pose is invalid).
    lazy: dict[object, object] = field(default_factory=dict)


@dataclass(frozen=True)
class _Reachability:
    """Connected water on a coarse grid: where the vehicle could possibly get to.

    A coarse cell (``factor`` voxels a side) is blocked when it holds an obstacle voxel;
    ``factor`` is chosen so that then every point of the cell lies closer to that voxel
    than the radius of the sphere inscribed in the vehicle box plus margin, i.e. the
    vehicle centre cannot be anywhere in the cell. Any collision-free path hence only
    crosses unblocked cells, and a place in another 26-connected component of unblocked
    cells than the vehicle is certainly unreachable (the converse need not hold).
    """

    labels: NDArray[np.int32]
    origin: FloatArray
    cell: float
    margin: float

    def blocked_at(self, position: FloatArray) -> bool:
        """True when ``position`` lies in a blocked cell (certainly in collision at ``margin``)."""
        o, c, shape = self.origin, self.cell, self.labels.shape
        i = math.floor((position[0] - o[0]) / c)
        j = math.floor((position[1] - o[1]) / c)
        k = math.floor((position[2] - o[2]) / c)
        if 0 <= i < shape[0] and 0 <= j < shape[1] and 0 <= k < shape[2]:
            return bool(self.labels[i, j, k] == 0)
        return False

    def label_at(self, positions: FloatArray) -> NDArray[np.int64]:
        """Component label of each position (0 blocked, -1 outside the grid)."""
        cells = np.floor((positions - self.origin) / self.cell).astype(np.int64)
        inside = np.all((cells >= 0) & (cells < np.asarray(self.labels.shape)), axis=1)
        out = np.full(len(positions), -1, dtype=np.int64)
        out[inside] = self.labels[tuple(cells[inside].T)]
        return out

    def labels_around(self, position: FloatArray) -> NDArray[np.int64]:
        """Labels of the components the vehicle at ``position`` is in.

        Its cell's, or when that cell is blocked (the vehicle was pushed into the margin)
        its neighbours'.
        """
        own = self.label_at(position[None, :])
        if own[0] > 0:
            return own
        cell = np.floor((position - self.origin) / self.cell).astype(np.int64)
        lo = np.maximum(cell - 1, 0)
        hi = np.minimum(cell + 2, np.asarray(self.labels.shape))
        if np.any(lo >= hi):
            return np.zeros(0, dtype=np.int64)
        around = np.unique(self.labels[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]])
        return around[around > 0].astype(np.int64)


def _yaw_rotations(yaws: FloatArray) -> FloatArray:
    c, s = np.cos(yaws), np.sin(yaws)
    rot = np.zeros((yaws.size, 3, 3))
    rot[:, 0, 0] = c
    rot[:, 0, 1] = -s
    rot[:, 1, 0] = s
    rot[:, 1, 1] = c
    rot[:, 2, 2] = 1.0
    return rot


def _as_positions(positions: ArrayLike, name: str = "positions") -> FloatArray:
    p = np.asarray(positions, dtype=float)
    if p.ndim == 1:
        p = p.reshape(1, -1)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3) (NED, m), got shape {np.shape(positions)}")
    if not np.all(np.isfinite(p)):
        raise ValueError(
            f"{name} must be finite, got non-finite values at rows {np.flatnonzero(~np.isfinite(p).all(1))[:5]}"
        )
    return p


def octomap_binary_data(centers: ArrayLike, resolution: float) -> bytes:
    """OctoMap binary data stream (the part of a .bt file after ``data``) of occupied voxels.

    Args:
        centers: (N, 3) points; the voxel containing each point becomes occupied.
        resolution: Voxel size (m).

    Returns:
        The bytes python-fcl's ``fcl.OcTree(resolution, data)`` reads (as a list of int8).
    """
    tree = octomap.OcTree(float(resolution))
    pts = np.asarray(centers, dtype=float).reshape(-1, 3)
    if len(pts):
        tree.updateNodes(pts, True)
    blob = tree.writeBinary()
    marker = b"\ndata\n"
    at = blob.find(marker)
    if at < 0:
        raise RuntimeError("octomap binary output has no 'data' header line")
    return blob[at + len(marker) :]


class CollisionWorld:
    """The vehicle (a box with a safety margin) against an octree of obstacle voxels.

    Args:
        vehicle_size: Box extents ``[length, width, height]`` (m) in the body frame (FRD),
            centred on the body origin.
        settings: Margin, unknown-voxel policy and swept-check step.

    Attributes:
        version: Incremented on every rebuild of the obstacle octree.
    """

    def __init__(self, vehicle_size: ArrayLike, settings: CollisionSettings = CollisionSettings()) -> None:
        size = np.asarray(vehicle_size, dtype=float)
        if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0.0):
            raise ValueError(f"vehicle_size must be three positive lengths [l, w, h] (m), got {vehicle_size!r}")
        self._size = size
        self._settings = settings
        inflated = size + 2.0 * settings.margin
        # Every coal / fcl object lives in an attribute: temporaries can be freed under coal.
        self._box = coal.Box(float(inflated[0]), float(inflated[1]), float(inflated[2]))
        self._bare_box = coal.Box(float(size[0]), float(size[1]), float(size[2]))
        self._identity = coal.Transform3s()
        self._tf = coal.Transform3s()
        self._request = coal.CollisionRequest()
        self._request.num_max_contacts = 1
        self._result = coal.CollisionResult()
        self._dist_request = coal.DistanceRequest()
        self._dist_result = coal.DistanceResult()
        self._own_snapshot = _Snapshot(np.zeros((0, 3)), 0.0, None, None, 0)
        self._source: CollisionWorld | None = None
        self._map_revision: int | None = None

    # ------------------------------------------------------------------ building
    @classmethod
    def from_points(
        cls,
        points: ArrayLike,
        resolution: float,
        vehicle_size: ArrayLike,
        settings: CollisionSettings = CollisionSettings(),
    ) -> CollisionWorld:
        """A world whose obstacles are the voxels (side ``resolution``, m) containing ``points``.

        Args:
            points: (N, 3) obstacle points or voxel centres, NED (m).
            resolution: Voxel size (m), > 0.
            vehicle_size: Vehicle box extents (m).
            settings: Collision settings.
        """
        world = cls(vehicle_size, settings)
        world.set_obstacles(points, resolution)
        return world

    def with_margin(self, margin: float) -> CollisionWorld:
        """The same obstacles seen with another margin (m), without copying or rebuilding them.

        The returned world shares this one's octree and follows its rebuilds.
        """
        view = CollisionWorld(self._size, dataclasses.replace(self._settings, margin=float(margin)))
        view._source = self
        return view

    @property
    def _snapshot(self) -> _Snapshot:
        source = self._source
        if source is not None and source._snapshot.version != self._own_snapshot.version:
            shared = source._snapshot
            functor = coal.ComputeCollision(self._box, shared.tree) if shared.tree is not None else None
            self._own_snapshot = _Snapshot(
                shared.obstacles,
                shared.resolution,
                shared.tree,
                functor,
                shared.version,
                shared.reach,
                shared.occupied,
                shared.lazy,
            )
        return self._own_snapshot

    @property
    def settings(self) -> CollisionSettings:
        """The settings this world was built with."""
        return self._settings

    @property
    def vehicle_size(self) -> FloatArray:
        """Vehicle box extents (m), without the margin."""
        return self._size.copy()

    @property
    def version(self) -> int:
        """Incremented on every rebuild of the obstacle octree."""
        return self._snapshot.version

    @property
    def map_revision(self) -> int | None:
        """``OccupancyMap.revision`` of the last :meth:`update_from_map` (None if never)."""
        return self._map_revision

    @property
    def resolution(self) -> float:
        """Voxel size (m) of the current obstacle octree (0 before the first build)."""
        return self._snapshot.resolution

    @property
    def obstacle_centers(self) -> FloatArray:
        """(M, 3) centres of the obstacle voxels, NED (m)."""
        return self._snapshot.obstacles.copy()

    @property
    def swept_step(self) -> float:
        """Distance (m) between checked poses along a motion segment."""
        if self._settings.swept_step is not None:
            return self._settings.swept_step
        res = self._snapshot.resolution if self._snapshot.resolution > 0 else np.inf
        if self._settings.margin > 0.0:
            return float(min(self._settings.margin / 2.0, res))
        return float(res / 2.0) if np.isfinite(res) else 0.05

    def set_obstacles(self, points: ArrayLike, resolution: float) -> None:
        """Replace the obstacles by the voxels containing ``points`` (NED, m) and rebuild.

        Args:
            points: (N, 3) points; N may be 0 (an empty world).
            resolution: Voxel size (m), > 0.
        """
        res = float(resolution)
        if not (np.isfinite(res) and res > 0.0):
            raise ValueError(f"resolution must be > 0 (m), got {resolution!r}")
        if self._source is not None:
            raise ValueError("this world shares its obstacles (see with_margin): change the world it came from")
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        if not np.all(np.isfinite(pts)):
            raise ValueError("obstacle points must be finite")
        keys = np.unique(np.floor(pts / res).astype(np.int64), axis=0)
        self._build(cast(FloatArray, (keys + 0.5) * res), res)

    def _build(
        self,
        centers: FloatArray,
        res: float,
        reach: _Reachability | None = None,
        occupied: FloatArray | None = None,
    ) -> None:
        """Build from distinct voxel centres and swap the snapshot in one assignment."""
        tree = coal.makeOctree(centers, res) if len(centers) else None
        functor = coal.ComputeCollision(self._box, tree) if tree is not None else None
        self._own_snapshot = _Snapshot(centers, res, tree, functor, self._own_snapshot.version + 1, reach, occupied)

    def _reach_blocks(self, snap: _Snapshot) -> _Reachability | None:
        """The reachability grid when its blocked cells are collisions at this world's margin."""
        reach = snap.reach
        return reach if reach is not None and reach.margin <= self._settings.margin + 1e-12 else None

    def hits_occupied(self, position: ArrayLike, yaw: float) -> bool | None:
        """Whether the box plus margin at the pose hits an occupied voxel (unknown ones ignored).

        Tells a pose blocked by mapped structure from one blocked by unknown space. None
        for a world not built from a map (it cannot tell them apart).
        """
        snap = self._snapshot
        if snap.occupied is None:
            return None
        lazy = snap.lazy
        if "tree" not in lazy:
            occ = snap.occupied
            lazy["tree"] = coal.makeOctree(occ, snap.resolution) if len(occ) else None
        tree = lazy["tree"]
        if tree is None:
            return False
        key = ("functor", float(self._settings.margin))
        if key not in lazy:
            lazy[("box", key[1])] = box = coal.Box(*map(float, self._size + 2.0 * self._settings.margin))
            lazy[key] = coal.ComputeCollision(box, tree)
        functor = cast(Callable[..., int], lazy[key])
        p = np.asarray(position, dtype=float).reshape(3)
        tf = coal.Transform3s()
        tf.setTranslation(p)
        tf.setRotation(_yaw_rotations(np.array([float(yaw)]))[0])
        request = coal.CollisionRequest()
        result = coal.CollisionResult()
        return bool(functor(tf, self._identity, request, result) > 0)

    def _reachability(
        self,
        blocked: NDArray[np.bool_],
        offset: NDArray[np.int64],
        shape: tuple[int, ...],
        origin: FloatArray,
        res: float,
        outside_blocked: bool = False,
    ) -> _Reachability:
        """Components of unblocked coarse cells of a grid of ``shape`` voxels.

        Of the grid, the block starting at voxel index ``offset`` is ``blocked`` where
        True; the rest is blocked when ``outside_blocked``, free otherwise.
        """
        inscribed = float(self._size.min()) / 2.0 + self._settings.margin
        # Largest factor k with (k - 1) * res * sqrt(3) < inscribed: the farthest point of a
        # k-voxel cell from a voxel inside it is (k - 1) voxel diagonals away.
        k = 1 + int(np.floor(inscribed / (res * np.sqrt(3.0)) - 1e-9))
        coarse = np.full([-(-n // k) for n in shape], outside_blocked, dtype=bool)
        start = (offset // k) * k
        cells = -(-(offset + np.asarray(blocked.shape) - start) // k)
        aligned = np.full(cells * k, outside_blocked, dtype=bool)
        a = offset - start
        aligned[a[0] : a[0] + blocked.shape[0], a[1] : a[1] + blocked.shape[1], a[2] : a[2] + blocked.shape[2]] = (
            blocked
        )
        end = np.asarray(shape) - start  # beyond the grid nothing is blocked (the bounds limit the centre)
        aligned[end[0] :, :, :] = False
        aligned[:, end[1] :, :] = False
        aligned[:, :, end[2] :] = False
        pooled = aligned.reshape(cells[0], k, cells[1], k, cells[2], k).any(axis=(1, 3, 5))
        c = start // k
        coarse[c[0] : c[0] + cells[0], c[1] : c[1] + cells[1], c[2] : c[2] + cells[2]] = pooled
        labels, _ = ndimage.label(~coarse, structure=np.ones((3, 3, 3), dtype=bool))
        return _Reachability(labels.astype(np.int32), np.asarray(origin, dtype=float), k * res, self._settings.margin)

    def reachable(self, positions: ArrayLike, start: ArrayLike) -> NDArray[np.bool_]:
        """False where a position certainly cannot be reached from ``start``.

        Uses the connected water of the last :meth:`update_from_map` (see
        :class:`_Reachability`); unreachable are positions in water enclosed by
        obstacles (e.g. the unseen inside of a hollow structure) and positions the
        vehicle cannot occupy at all. True everywhere for worlds not built from a map,
        and for positions outside the map grid.

        Args:
            positions: (N, 3) positions, NED (m).
            start: (3,) the vehicle's position, NED (m).
        """
        p = _as_positions(positions)
        reach = self._snapshot.reach
        if reach is None:
            return np.ones(len(p), dtype=bool)
        own = reach.labels_around(_as_positions(start, "start")[0])
        if len(own) == 0:
            return np.ones(len(p), dtype=bool)
        labels = reach.label_at(p)
        return (labels < 0) | np.isin(labels, own)

    def update_from_map(
        self,
        occupancy_map: OccupancyMap,
        vehicle_positions: ArrayLike | None = None,
        extra_obstacles: ArrayLike | None = None,
    ) -> None:
        """Rebuild the obstacle octree from a map.

        Obstacles are the map's occupied voxels and, by ``settings.unknown``:

        * ``obstacle``: every unknown voxel inside the map bounds, except in the box
          around each position of ``vehicle_positions`` that holds the vehicle at any
          heading plus ``margin + resolution`` on every side (the water the vehicle has
          been in cannot be solid). Free space is then only what the sensors cleared
          (rays up to their hits, no-return rays up to the clearing range) and what the
          vehicle's body swept.
        * ``near_structure``: the unknown voxels within ``settings.unknown_margin`` of
          an occupied voxel along every axis (and outside those vehicle boxes); unknown
          water away from the structure stays passable.
        * ``passable``: none.

        Only the unknown voxels within two voxels of water the vehicle can be in (free or
        exempted voxels, and under ``near_structure`` the passable unknown) go into the
        octree: the vehicle cannot reach the unknown behind that shell without crossing it,
        and a swept check (steps of at most one voxel) cannot step over two voxels. The
        rest is represented by the coarse reachability grid: a pose whose centre lies in a
        blocked coarse cell is in collision (see :meth:`in_collision`), so a pose deep in
        unseen water is never valid although no voxel of it is in the octree.

        Args:
            occupancy_map: The map to read (its dense view).
            vehicle_positions: (K, 3) positions (NED, m) of the vehicle (e.g. the
                current one and the visited ones), or ``None``.
            extra_obstacles: (E, 3) further obstacle points (NED, m), e.g. other
                vehicles; each becomes the map-aligned voxel containing it.
        """
        if self._source is not None:
            raise ValueError("this world shares its obstacles (see with_margin): update the world it came from")
        view = occupancy_map.view
        occ_idx = view.indices_with_state_occupied()
        obstacle_idx = [occ_idx]
        policy = self._settings.unknown
        shape = np.asarray(view.shape)
        vp = None if vehicle_positions is None else _as_positions(vehicle_positions, "vehicle_positions")
        reach: _Reachability
        if policy == "obstacle":
            free = view.state == VoxelState.FREE
            free_any = [free.any(axis=(1, 2)), free.any(axis=(0, 2)), free.any(axis=(0, 1))]
            lows, highs = [], []
            if all(f.any() for f in free_any):
                lows.append(np.array([int(np.argmax(f)) for f in free_any]))
                highs.append(np.array([len(f) - int(np.argmax(f[::-1])) for f in free_any]))
            boxes = self._vehicle_boxes(vp, view)
            for a, b in boxes:
                lows.append(a)
                highs.append(b)
            if lows:
                lo = np.maximum(np.min(lows, axis=0) - 2, 0)
                hi = np.minimum(np.max(highs, axis=0) + 2, shape)
            else:
                lo = hi = np.zeros(3, dtype=np.int64)
            lo, hi = lo.astype(np.int64), np.maximum(hi, lo).astype(np.int64)
            block = view.state[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
            occupied = block == VoxelState.OCCUPIED
            unknown = block == VoxelState.UNKNOWN
            self._exempt(unknown, boxes, lo)
            if unknown.size:
                water = ~(unknown | occupied)
                # Chebyshev distance <= 2 (two 26-connected dilations), as a separable box filter.
                near = ndimage.maximum_filter(water, size=5, mode="constant", cval=False)
                obstacle_idx.append(np.argwhere(unknown & near) + lo)
            reach = self._reachability(unknown | occupied, lo, view.shape, view.origin, view.resolution, True)
        elif policy == "near_structure" and len(occ_idx):
            grow = int(np.ceil(self._settings.unknown_margin / view.resolution - 1e-9))
            lo = np.maximum(occ_idx.min(axis=0) - grow, 0)
            hi = np.minimum(occ_idx.max(axis=0) + grow + 1, shape)
            block = view.state[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
            # Unknown within unknown_margin (per axis) of an occupied voxel: a box
            # dilation, separable, so cheap on large blocks.
            occupied = block == VoxelState.OCCUPIED
            near_structure = ndimage.maximum_filter(occupied, size=2 * grow + 1, mode="constant", cval=False)
            unknown = (block == VoxelState.UNKNOWN) & near_structure
            self._exempt(unknown, self._vehicle_boxes(vp, view), lo)
            # The shell along the block's sides too: passable unknown water lies beyond them.
            reachable = np.pad(~(unknown | occupied), 2, constant_values=True)
            near = ndimage.binary_dilation(reachable, structure=np.ones((3, 3, 3), dtype=bool), iterations=2)[
                2:-2, 2:-2, 2:-2
            ]
            obstacle_idx.append(np.argwhere(unknown & near) + lo)
            reach = self._reachability(unknown | occupied, lo, view.shape, view.origin, view.resolution)
        else:
            reach = self._reachability(
                view.state == VoxelState.OCCUPIED, np.zeros(3, dtype=np.int64), view.shape, view.origin, view.resolution
            )
        idx = np.concatenate(obstacle_idx, axis=0)
        centers = view.index_to_center(idx)  # view indices are distinct
        occupied_centers = view.index_to_center(occ_idx)
        if extra_obstacles is not None:
            extra = np.asarray(extra_obstacles, dtype=float).reshape(-1, 3)
            if not np.all(np.isfinite(extra)):
                raise ValueError("extra_obstacles must be finite (N, 3) points")
            if len(extra):
                res = view.resolution
                keys = np.floor((extra - view.origin) / res).astype(np.int64)
                known = np.floor((centers - view.origin) / res).astype(np.int64)
                keys = np.unique(np.concatenate([known, keys]), axis=0)
                centers = view.origin + (keys + 0.5) * res
                extra_centers = view.origin + (np.unique(np.floor((extra - view.origin) / res), axis=0) + 0.5) * res
                occupied_centers = np.concatenate([occupied_centers, extra_centers])
        self._build(centers, view.resolution, reach, occupied_centers)
        self._map_revision = occupancy_map.revision
        logger.debug("collision world v%d: %d obstacle voxels (%d occupied)", self.version, len(idx), len(occ_idx))

    def _vehicle_boxes(
        self, positions: FloatArray | None, view: DenseView
    ) -> list[tuple[NDArray[np.int64], NDArray[np.int64]]]:
        """Voxel index ranges ``[a, b)`` of the box around each position that holds the vehicle at any heading."""
        if positions is None:
            return []
        # Any heading: the horizontal half extent of the yawed box (grown by the margin) is
        # its half diagonal; one voxel more so every voxel it touches is exempt.
        m = self._settings.margin
        reach = float(np.hypot(0.5 * self._size[0] + m, 0.5 * self._size[1] + m))
        half = np.array([reach, reach, 0.5 * self._size[2] + m]) + view.resolution
        shape = np.asarray(view.shape)
        out = []
        for p in positions:
            a = np.clip(np.floor((p - half - view.origin) / view.resolution).astype(np.int64), 0, shape)
            b = np.clip(np.floor((p + half - view.origin) / view.resolution).astype(np.int64) + 1, 0, shape)
            if np.all(b > a):
                out.append((a, b))
        return out

    @staticmethod
    def _exempt(
        unknown: NDArray[np.bool_], boxes: list[tuple[NDArray[np.int64], NDArray[np.int64]]], lo: NDArray[np.int64]
    ) -> None:
        """Clear ``unknown`` (a block starting at voxel ``lo``) inside the vehicle boxes."""
        for a, b in boxes:
            a = np.clip(a - lo, 0, unknown.shape)
            b = np.clip(b - lo, 0, unknown.shape)
            unknown[a[0] : b[0], a[1] : b[1], a[2] : b[2]] = False

    # ------------------------------------------------------------------ queries
    def in_collision(self, position: ArrayLike, yaw: float) -> bool:
        """True when the vehicle box plus margin at ``position`` (NED, m), ``yaw`` (rad) hits an obstacle."""
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not (np.isfinite(p).all() and np.isfinite(yaw)):
            raise ValueError(
                f"in_collision expects a finite position (3,) (NED, m) and yaw (rad), got {position!r}, {yaw!r}"
            )
        snap = self._snapshot
        reach = self._reach_blocks(snap)
        if reach is not None and reach.blocked_at(p):
            return True  # in a blocked coarse cell: certainly hits an obstacle (maybe unseen water)
        if snap.collide is None:
            return False
        c, s = np.cos(yaw), np.sin(yaw)
        self._tf.setTranslation(p)
        self._tf.setRotation(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
        self._result.clear()
        return bool(snap.collide(self._tf, self._identity, self._request, self._result))

    def in_collision_batch(self, positions: ArrayLike, yaws: ArrayLike) -> NDArray[np.bool_]:
        """:meth:`in_collision` for (N, 3) positions (NED, m) and (N,) yaws (rad)."""
        p = _as_positions(positions)
        y = np.broadcast_to(np.asarray(yaws, dtype=float), (len(p),))
        if not np.all(np.isfinite(y)):
            raise ValueError("yaws must be finite (rad)")
        out = np.zeros(len(p), dtype=bool)
        snap = self._snapshot
        reach = self._reach_blocks(snap)
        if reach is not None and len(p):
            out = reach.label_at(p) == 0
        if snap.collide is None or len(p) == 0:
            return out
        rot = _yaw_rotations(y)
        tf, ident, req, res, functor = self._tf, self._identity, self._request, self._result, snap.collide
        for i in range(len(p)):
            if out[i]:
                continue
            tf.setTranslation(p[i])
            tf.setRotation(rot[i])
            res.clear()
            out[i] = functor(tf, ident, req, res) > 0
        return out

    def motion_samples(
        self, start: ArrayLike, start_yaw: float, end: ArrayLike, end_yaw: float
    ) -> tuple[FloatArray, FloatArray]:
        """The poses a swept check visits: positions (K, 3) and yaws (K,), ends included."""
        a = np.asarray(start, dtype=float)
        b = np.asarray(end, dtype=float)
        dyaw = float(wrap_angle(end_yaw - start_yaw))
        n = max(
            1,
            int(np.ceil(np.linalg.norm(b - a) / self.swept_step - 1e-9)),
            int(np.ceil(abs(dyaw) / self._settings.swept_yaw_step - 1e-9)),
        )
        s = np.linspace(0.0, 1.0, n + 1)
        return a + s[:, None] * (b - a), start_yaw + s * dyaw

    def motion_in_collision(self, start: ArrayLike, start_yaw: float, end: ArrayLike, end_yaw: float) -> bool:
        """Swept check of the straight segment between two poses (NED m, yaw rad, shortest turn).

        Poses are checked at most ``swept_step`` apart (and ``swept_yaw_step`` in yaw),
        so with the default step the bare box swept between two samples stays inside
        the union of the margin-grown boxes (for translation). Ends first, then the
        middle outwards, so typical failures return early.
        """
        positions, yaws = self.motion_samples(start, start_yaw, end, end_yaw)
        if self._snapshot.collide is None and self._reach_blocks(self._snapshot) is None:
            return False
        k = len(yaws)
        middle = np.arange(1, k - 1)
        order = np.concatenate([[0, k - 1], middle[np.argsort(np.abs(middle - 0.5 * (k - 1)), kind="stable")]])
        return any(self.in_collision(positions[i], float(yaws[i])) for i in order)

    def clearance(self, position: ArrayLike, yaw: float) -> float:
        """Signed distance (m) from the bare vehicle box (no margin) to the nearest obstacle.

        Negative when the box penetrates an obstacle voxel; ``inf`` in an empty world.
        A coal distance query (a few hundred microseconds): use sparingly.
        """
        snap = self._snapshot
        if snap.tree is None:
            return float("inf")
        p = np.asarray(position, dtype=float)
        c, s = np.cos(yaw), np.sin(yaw)
        tf = coal.Transform3s()
        tf.setTranslation(p)
        tf.setRotation(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
        self._dist_result.clear()
        coal.distance(self._bare_box, tf, snap.tree, self._identity, self._dist_request, self._dist_result)
        return float(self._dist_result.min_distance)

    def fcl_cross_check(self, positions: ArrayLike, yaws: ArrayLike) -> CrossCheckResult:
        """Check the same poses with python-fcl on an OcTree read from OctoMap binary data.

        The fcl octree is built independently: the obstacle voxels go into an
        ``octomap.OcTree``, its binary stream is handed to ``fcl.OcTree(resolution,
        data)``, and the same margin-grown box is collided with it.

        Args:
            positions: (N, 3) positions, NED (m).
            yaws: (N,) yaws (rad).

        Returns:
            How often coal (this world) and fcl agree.
        """
        if fcl is None:
            raise ImportError("fcl_cross_check needs python-fcl: pip install 'merrow[fcl]'")
        p = _as_positions(positions)
        y = np.broadcast_to(np.asarray(yaws, dtype=float), (len(p),))
        ours = self.in_collision_batch(p, y)
        snap = self._snapshot
        theirs = np.zeros(len(p), dtype=bool)
        if snap.tree is not None:
            data = np.frombuffer(octomap_binary_data(snap.obstacles, snap.resolution), dtype=np.int8).tolist()
            fcl_tree = fcl.OcTree(snap.resolution, data)
            inflated = self._size + 2.0 * self._settings.margin
            fcl_box = fcl.Box(*map(float, inflated))
            tree_obj = fcl.CollisionObject(fcl_tree, fcl.Transform())
            box_obj = fcl.CollisionObject(fcl_box, fcl.Transform())
            rot = _yaw_rotations(y)
            for i in range(len(p)):
                box_obj.setTransform(fcl.Transform(rot[i], p[i]))
                request = fcl.CollisionRequest()
                result = fcl.CollisionResult()
                theirs[i] = fcl.collide(box_obj, tree_obj, request, result) > 0
        return CrossCheckResult(len(p), int(ours.sum()), np.flatnonzero(ours != theirs))
