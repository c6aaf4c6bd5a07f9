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
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, cast, get_args

import coal

# Optional (merrow[fcl]); only fcl_cross_check uses it. Loading it at import time, when it is
# installed, and before octomap, keeps mission results as they were: it bundles octomap 1.9.8,
# and whether and when it is loaded changes them (C++ symbols of two octomap versions in one process).
try:
    import fcl
except ImportError:
    fcl = None
import numpy as np
from numpy.typing import ArrayLike, NDArray

from merrow import checks
from merrow.frames import FloatArray, wrap_angle
from merrow.mapping.octomap_io import octomap_binary_data
from merrow.mapping.unknown_space import Reachability, select_obstacles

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
        unknown_clearance: Clearance (m) kept between the vehicle box and unknown
            voxels, on every side, in place of ``margin``. Unknown water next to
            ray-cleared or swept water is not structure: a surface there would have
            returned the rays that cleared its neighbours, so only a voxel's worth of
            doubt remains (0.2 m, the default resolution). The full ``margin`` stays
            against occupied voxels. A margin grown with the navigation error (see
            :meth:`CollisionWorld.with_margin`) grows this clearance by the same amount.
        swept_step: Largest distance (m) between two checked poses of a motion
            segment; ``None`` uses ``min(margin / 2, 2 * unknown_clearance,
            resolution)`` (zero terms left out; with a zero margin, half the resolution).
        swept_yaw_step: Largest yaw change (rad) between two checked poses of a motion.
    """

    margin: float = 0.5
    unknown: UnknownPolicy = "obstacle"
    unknown_margin: float = 1.5
    unknown_clearance: float = 0.2
    swept_step: float | None = None
    swept_yaw_step: float = 0.1

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "unknown", get_args(UnknownPolicy))
        checks.non_negative(self, "margin", "unknown_margin", "unknown_clearance")
        checks.positive(self, "swept_step", "swept_yaw_step")

    def unknown_clearance_at(self, margin: float) -> float:
        """The unknown clearance (m) that goes with ``margin`` (m) in force: grown or shrunk alike, not below 0."""
        return max(0.0, self.unknown_clearance + float(margin) - self.margin)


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
    tree: object | None  # structure: checked with the margin
    collide: Callable[..., int] | None  # coal.ComputeCollision: (tf1, tf2, request, result) -> contacts
    version: int
    reach: Reachability | None = None
    occupied: FloatArray | None = None  # the structure voxels of a world built from a map
    unknown_tree: object | None = None  # unknown voxels: checked with the unknown clearance
    unknown_collide: Callable[..., int] | None = None
    unknown: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))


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
        near_unknown = size + 2.0 * settings.unknown_clearance
        # Every coal / fcl object lives in an attribute: temporaries can be freed under coal.
        self._box = coal.Box(float(inflated[0]), float(inflated[1]), float(inflated[2]))
        self._unknown_box = coal.Box(float(near_unknown[0]), float(near_unknown[1]), float(near_unknown[2]))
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

        The returned world shares this one's octrees and follows its rebuilds. The unknown
        clearance changes by as much as the margin (not below 0), so a margin grown with the
        navigation error keeps the vehicle further from unknown space too.
        """
        settings = dataclasses.replace(
            self._settings, margin=float(margin), unknown_clearance=self._settings.unknown_clearance_at(margin)
        )
        view = CollisionWorld(self._size, settings)
        view._source = self
        return view

    @property
    def _snapshot(self) -> _Snapshot:
        source = self._source
        if source is not None and source._snapshot.version != self._own_snapshot.version:
            shared = source._snapshot
            functor = coal.ComputeCollision(self._box, shared.tree) if shared.tree is not None else None
            unknown = shared.unknown_tree
            self._own_snapshot = dataclasses.replace(
                shared,
                collide=functor,
                unknown_collide=coal.ComputeCollision(self._unknown_box, unknown) if unknown is not None else None,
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
        margin, clearance = self._settings.margin, self._settings.unknown_clearance
        if margin > 0.0:
            # The bare box swept between two samples stays inside the union of the grown boxes.
            return float(min(margin / 2.0, 2.0 * clearance if clearance > 0.0 else np.inf, res))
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
        self._build(cast(FloatArray, (keys + 0.5) * res), np.zeros((0, 3)), res)

    def _build(
        self,
        structure: FloatArray,
        unknown: FloatArray,
        res: float,
        reach: Reachability | None = None,
        from_map: bool = False,
    ) -> None:
        """Build from distinct voxel centres of structure and of unknown space; swap the snapshot in one assignment."""
        tree = coal.makeOctree(structure, res) if len(structure) else None
        unknown_tree = coal.makeOctree(unknown, res) if len(unknown) else None
        self._own_snapshot = _Snapshot(
            np.concatenate([structure, unknown]) if len(unknown) else structure,
            res,
            tree,
            coal.ComputeCollision(self._box, tree) if tree is not None else None,
            self._own_snapshot.version + 1,
            reach,
            structure if from_map else None,
            unknown_tree,
            coal.ComputeCollision(self._unknown_box, unknown_tree) if unknown_tree is not None else None,
            unknown,
        )

    def _reach_blocks(self, snap: _Snapshot) -> Reachability | None:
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
        if snap.collide is None:
            return False
        p = np.asarray(position, dtype=float).reshape(3)
        tf = coal.Transform3s()
        tf.setTranslation(p)
        tf.setRotation(_yaw_rotations(np.array([float(yaw)]))[0])
        request = coal.CollisionRequest()
        result = coal.CollisionResult()
        return bool(snap.collide(tf, self._identity, request, result) > 0)

    def reachable(self, positions: ArrayLike, start: ArrayLike) -> NDArray[np.bool_]:
        """False where a position certainly cannot be reached from ``start``.

        Uses the connected water of the last :meth:`update_from_map` (see
        :class:`~merrow.mapping.unknown_space.Reachability`); unreachable are positions in water enclosed by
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

        Occupied voxels (and ``extra_obstacles``) go into the structure octree, checked
        with the box grown by ``margin``; unknown ones into the unknown octree, checked
        with the box grown by ``unknown_clearance``. Only the unknown voxels within two
        voxels of water the vehicle can be in (free or exempted voxels, and under
        ``near_structure`` the passable unknown) go into the octree: the vehicle cannot
        reach the unknown behind that shell without crossing it, and a swept check (steps
        of at most one voxel) cannot step over two voxels. The rest is represented by the
        coarse reachability grid: a pose whose centre lies in a blocked coarse cell is in
        collision (see :meth:`in_collision`), so a pose deep in unseen water is never
        valid although no voxel of it is in the octree.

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
        vp = None if vehicle_positions is None else _as_positions(vehicle_positions, "vehicle_positions")
        occ_idx, unknown_idx, reach = select_obstacles(view, self._settings, self._size, vp)
        occupied_centers = view.index_to_center(occ_idx)  # view indices are distinct
        unknown_centers = view.index_to_center(unknown_idx)
        if extra_obstacles is not None:
            extra = np.asarray(extra_obstacles, dtype=float).reshape(-1, 3)
            if not np.all(np.isfinite(extra)):
                raise ValueError("extra_obstacles must be finite (N, 3) points")
            if len(extra):
                res = view.resolution
                keys = np.unique(np.floor((extra - view.origin) / res).astype(np.int64), axis=0)
                known = np.floor((occupied_centers - view.origin) / res).astype(np.int64)
                keys = np.unique(np.concatenate([known, keys]), axis=0)
                occupied_centers = view.origin + (keys + 0.5) * res
        self._build(occupied_centers, unknown_centers, view.resolution, reach, from_map=True)
        self._map_revision = occupancy_map.revision
        logger.debug(
            "collision world v%d: %d occupied and %d unknown obstacle voxels",
            self.version,
            len(occupied_centers),
            len(unknown_centers),
        )

    # ------------------------------------------------------------------ queries
    def in_collision(self, position: ArrayLike, yaw: float) -> bool:
        """True when the vehicle box at ``position`` (NED, m), ``yaw`` (rad) hits an obstacle.

        The box is grown by the margin against structure and by the unknown clearance
        against unknown voxels.
        """
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not (np.isfinite(p).all() and np.isfinite(yaw)):
            raise ValueError(
                f"in_collision expects a finite position (3,) (NED, m) and yaw (rad), got {position!r}, {yaw!r}"
            )
        snap = self._snapshot
        reach = self._reach_blocks(snap)
        if reach is not None and reach.blocked_at(p):
            return True  # in a blocked coarse cell: certainly hits an obstacle (maybe unseen water)
        if snap.collide is None and snap.unknown_collide is None:
            return False
        c, s = np.cos(yaw), np.sin(yaw)
        self._tf.setTranslation(p)
        self._tf.setRotation(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
        for functor in (snap.collide, snap.unknown_collide):
            if functor is not None:
                self._result.clear()
                if functor(self._tf, self._identity, self._request, self._result):
                    return True
        return False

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
        functors = [f for f in (snap.collide, snap.unknown_collide) if f is not None]
        if not functors or len(p) == 0:
            return out
        rot = _yaw_rotations(y)
        tf, ident, req, res = self._tf, self._identity, self._request, self._result
        for i in range(len(p)):
            if out[i]:
                continue
            tf.setTranslation(p[i])
            tf.setRotation(rot[i])
            for functor in functors:
                res.clear()
                if functor(tf, ident, req, res) > 0:
                    out[i] = True
                    break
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
        snap = self._snapshot
        if snap.collide is None and snap.unknown_collide is None and self._reach_blocks(snap) is None:
            return False
        k = len(yaws)
        middle = np.arange(1, k - 1)
        order = np.concatenate([[0, k - 1], middle[np.argsort(np.abs(middle - 0.5 * (k - 1)), kind="stable")]])
        return any(self.in_collision(positions[i], float(yaws[i])) for i in order)

    def clearance(self, position: ArrayLike, yaw: float) -> float:
        """Signed distance (m) from the bare vehicle box (no margin) to the nearest obstacle, margin-relative.

        The distance to structure, or to unknown space plus ``margin - unknown_clearance``
        when that is smaller: ``margin - clearance`` is then how deep the box is in what it
        must keep clear of. Negative when the box penetrates a structure voxel; ``inf`` in
        an empty world. A coal distance query (a few hundred microseconds): use sparingly.
        """
        snap = self._snapshot
        if snap.tree is None and snap.unknown_tree is None:
            return float("inf")
        p = np.asarray(position, dtype=float)
        c, s = np.cos(yaw), np.sin(yaw)
        tf = coal.Transform3s()
        tf.setTranslation(p)
        tf.setRotation(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
        out = float("inf")
        credit = (0.0, self._settings.margin - self._settings.unknown_clearance)
        for tree, extra in zip((snap.tree, snap.unknown_tree), credit, strict=True):
            if tree is not None:
                self._dist_result.clear()
                coal.distance(self._bare_box, tf, tree, self._identity, self._dist_request, self._dist_result)
                out = min(out, float(self._dist_result.min_distance) + extra)
        return out

    def fcl_cross_check(self, positions: ArrayLike, yaws: ArrayLike) -> CrossCheckResult:
        """Check the same poses with python-fcl on an OcTree read from OctoMap binary data.

        The fcl octree is built independently: the obstacle voxels go into an
        ``octomap.OcTree``, its binary stream is handed to ``fcl.OcTree(resolution,
        data)``, and the same grown boxes are collided with it (the margin-grown one with
        the structure, the clearance-grown one with the unknown voxels).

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
        structure = snap.obstacles[: len(snap.obstacles) - len(snap.unknown)]
        rot = _yaw_rotations(y)
        for centers, grow in ((structure, self._settings.margin), (snap.unknown, self._settings.unknown_clearance)):
            if not len(centers):
                continue
            data = np.frombuffer(octomap_binary_data(centers, snap.resolution), dtype=np.int8).tolist()
            fcl_tree = fcl.OcTree(snap.resolution, data)
            fcl_box = fcl.Box(*map(float, self._size + 2.0 * grow))
            tree_obj = fcl.CollisionObject(fcl_tree, fcl.Transform())
            box_obj = fcl.CollisionObject(fcl_box, fcl.Transform())
            for i in range(len(p)):
                box_obj.setTransform(fcl.Transform(rot[i], p[i]))
                request = fcl.CollisionRequest()
                result = fcl.CollisionResult()
                theirs[i] |= fcl.collide(box_obj, tree_obj, request, result) > 0
        return CrossCheckResult(len(p), int(ours.sum()), np.flatnonzero(ours != theirs))
