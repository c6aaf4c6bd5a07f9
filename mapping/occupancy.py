"""Probabilistic occupancy map over OctoMap with a dense mirror for fast queries.

:class:`OccupancyMap` owns an ``octomap.OcTree`` (the map of record: probabilistic
hit/miss fusion with clamping, saved and loaded as OctoMap ``.bt`` / ``.ot`` files
that standard OctoMap tools open) and a :class:`~merrow.mapping.dense_view.DenseView`
over the bounded exploration volume (NED world frame).

Insertion of a point cloud at a sensor origin:

1. Bad points (NaN / inf), points beyond ``max_range`` and points outside the bounds
   are dropped and counted; a bad origin or an empty cloud leaves the map unchanged.
2. End points are deduplicated per voxel and replaced by the voxel centre (a depth
   image has many pixels per voxel at range), which is what makes the insertion
   fast.
3. The rays from the origin to those centres are traversed (a loop compiled by numba)
   with OctoMap's own key-ray rule (``computeRayKeys``, in OctoMap's single precision), giving the
   same free and occupied key sets ``insertPointCloud`` would. The octree receives
   exactly these sets (``updateNodes``: misses, then hits) and the same log-odds
   arithmetic is applied to a dense float32 mirror, so the two agree voxel for
   voxel; the voxels whose state (unknown / free / occupied) changed are known
   without asking the octree, and the frontier flags are refreshed only around them.
"""

from __future__ import annotations

import logging
import math
import os
from collections import Counter
from dataclasses import dataclass, field, fields, replace
from typing import Any, cast

import numpy as np
import octomap
from numpy.typing import ArrayLike, NDArray

from merrow import checks
from merrow.frames import OPTICAL_TO_MOUNT, FloatArray, Pose
from merrow.mapping.dense_view import DenseView, VoxelState
from merrow.mapping.frontier import (
    FrontierCluster,
    FrontierSettings,
    cluster_frontiers,
    recompute_frontiers,
    update_frontiers,
)
from merrow.mapping.kernels import octomap_ray_keys
from merrow.mapping.octomap_io import MapFileError, fill_from_tree, read_octree, write_octree
from merrow.types import CameraIntrinsics, DepthFrame

logger = logging.getLogger(__name__)

__all__ = [
    "InsertResult",
    "MapFileError",
    "MapSettings",
    "OccupancyMap",
    "OccupancySettings",
    "no_return_ends",
    "thinned_frame",
]

IntArray = NDArray[np.int64]


@dataclass(frozen=True, kw_only=True)
class OccupancySettings:
    """How the occupancy map fuses depth (everything of :class:`MapSettings` but its volume).

    Attributes:
        resolution: Voxel size (m).
        max_range: Points farther than this from the sensor (m) are dropped.
        prob_hit: Probability of occupancy after a hit (OctoMap ``probHit``), in (0.5, 1).
        prob_miss: Probability after a ray passes through (OctoMap ``probMiss``), in (0, 0.5).
        clamp_min: Lower clamping probability (OctoMap ``clampingThresMin``).
        clamp_max: Upper clamping probability (OctoMap ``clampingThresMax``).
        occupancy_threshold: Probability from which a voxel counts as occupied
            (``0 < clamp_min < occupancy_threshold < clamp_max < 1``).
        frontier: Frontier rule and clustering.
    """

    resolution: float = 0.2
    max_range: float = 10.0
    prob_hit: float = 0.7
    prob_miss: float = 0.4
    clamp_min: float = 0.1192
    clamp_max: float = 0.971
    occupancy_threshold: float = 0.5
    frontier: FrontierSettings = FrontierSettings()

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "resolution", "max_range")
        checks.in_range(self, "prob_hit", 0.5, 1.0, low_open=True, high_open=True)
        checks.in_range(self, "prob_miss", 0.0, 0.5, low_open=True, high_open=True)
        checks.require(
            0.0 < self.clamp_min < self.occupancy_threshold < self.clamp_max < 1.0,
            "occupancy_threshold",
            "expected 0 < clamp_min < occupancy_threshold < clamp_max < 1, got "
            f"{self.clamp_min!r}, {self.occupancy_threshold!r}, {self.clamp_max!r}",
        )


@dataclass(frozen=True, kw_only=True)
class MapSettings(OccupancySettings):
    """Occupancy map settings: the fusion settings and the bounded exploration volume.

    Attributes:
        bounds_min: Lowest corner of the exploration volume, NED (m).
        bounds_max: Highest corner of the exploration volume, NED (m).
    """

    bounds_min: tuple[float, float, float] = (-20.0, -20.0, 0.0)
    bounds_max: tuple[float, float, float] = (20.0, 20.0, 30.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.length(self, "bounds_min", 3)
        checks.length(self, "bounds_max", 3)
        checks.require(
            all(lo < hi for lo, hi in zip(self.bounds_min, self.bounds_max, strict=True)),
            "bounds_min",
            f"expected bounds_min < bounds_max per axis, got {list(self.bounds_min)}, {list(self.bounds_max)}",
        )

    @classmethod
    def from_bounds(cls, bounds: Any, base: OccupancySettings | None = None) -> MapSettings:
        """The fusion settings of ``base`` (defaults when ``None``) over the volume of ``bounds``.

        ``bounds`` is a :class:`merrow.types.Bounds` (any object with ``min`` and ``max`` corners).
        """
        base = base if base is not None else OccupancySettings()
        shared = {f.name: getattr(base, f.name) for f in fields(OccupancySettings)}
        # __post_init__ checks that each corner holds three values
        lo = cast(tuple[float, float, float], tuple(map(float, bounds.min)))
        hi = cast(tuple[float, float, float], tuple(map(float, bounds.max)))
        return cls(**shared, bounds_min=lo, bounds_max=hi)


@dataclass(frozen=True)
class InsertResult:
    """What one insertion did.

    Attributes:
        n_input: Points given.
        n_inserted: Points used (finite, within range and bounds).
        n_endpoints: Distinct end voxels inserted.
        n_invalid: Points dropped for NaN / inf.
        n_out_of_range: Points dropped beyond ``max_range``.
        n_out_of_bounds: Points outside the exploration volume: not hits, but their rays
            clear the part inside it.
        n_touched: Voxels the rays touched (free along rays and occupied end voxels),
            including those already at a clamping bound (left as they were).
        changed: (K, 3) grid indices of the voxels whose state changed.
        frontier_delta: Change of the frontier voxel count (0 when not updated).
        skipped: Why the whole insertion was skipped (``None`` when it was not).
    """

    n_input: int
    n_inserted: int = 0
    n_endpoints: int = 0
    n_invalid: int = 0
    n_out_of_range: int = 0
    n_out_of_bounds: int = 0
    n_touched: int = 0
    changed: IntArray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))
    frontier_delta: int = 0
    skipped: str | None = None


def thinned_frame(frame: DepthFrame, stride: int, camera_pose: Pose | None = None) -> DepthFrame:
    """Every ``stride``-th pixel of a frame in each direction (the pinhole model scaled to match).

    Args:
        frame: The depth frame.
        stride: Pixel step (>= 1).
        camera_pose: Pose to give the thinned frame (e.g. the estimated one); the frame's own when None.
    """
    pose = frame.camera_pose if camera_pose is None else camera_pose
    if stride <= 1:
        return replace(frame, camera_pose=pose)
    k = frame.intrinsics
    depth = frame.depth[::stride, ::stride]
    intrinsics = CameraIntrinsics(
        depth.shape[1], depth.shape[0], k.fx / stride, k.fy / stride, k.cx / stride, k.cy / stride
    )
    return replace(frame, camera_pose=pose, intrinsics=intrinsics, depth=depth)


def no_return_ends(frame: DepthFrame, reach: float) -> FloatArray:
    """World points (M, 3), NED, at range ``reach`` (m) along the rays of the ``+inf`` pixels."""
    k = frame.intrinsics
    v, u = np.nonzero(np.isposinf(frame.depth))
    optical = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones(len(u))], axis=1)
    optical *= reach / np.linalg.norm(optical, axis=1, keepdims=True)
    return frame.camera_pose.transform_points(optical @ OPTICAL_TO_MOUNT.T)


class OccupancyMap:
    """OctoMap occupancy over a bounded volume, with frontiers and a dense view.

    Args:
        settings: Resolution, sensor model, bounds and frontier rule.

    Attributes:
        settings: The settings.
        view: The dense view (voxel states and frontier flags over the bounds).
        warnings: Counts of skipped input by reason (``"invalid_points"``,
            ``"out_of_range"``, ``"out_of_bounds"``, ``"invalid_origin"``, ``"empty_cloud"``).
        revision: Incremented whenever a voxel state changes (insertion, marking,
            loading), so consumers (collision world, planner caches) can tell when to refresh.
    """

    def __init__(self, settings: MapSettings = MapSettings()) -> None:
        self.settings = settings
        self.warnings: Counter[str] = Counter()
        self._tree = self._new_tree()
        self.view = DenseView(settings.bounds_min, settings.bounds_max, settings.resolution)
        self._logodds = np.zeros(self.view.shape, dtype=np.float32)
        self._read_tree_constants()
        self._frontier_count = 0
        self.revision = 0

    def _new_tree(self) -> Any:
        s = self.settings
        tree = octomap.OcTree(s.resolution)
        tree.setProbHit(s.prob_hit)
        tree.setProbMiss(s.prob_miss)
        tree.setClampingThresMin(s.clamp_min)
        tree.setClampingThresMax(s.clamp_max)
        tree.setOccupancyThres(s.occupancy_threshold)
        return tree

    def _read_tree_constants(self) -> None:
        # Exactly the single-precision constants OctoMap uses internally.
        t = self._tree
        self._hit = np.float32(t.getProbHitLog())
        self._miss = np.float32(t.getProbMissLog())
        self._lmin = np.float32(t.getClampingThresMinLog())
        self._lmax = np.float32(t.getClampingThresMaxLog())
        self._locc = np.float32(t.getOccupancyThresLog())

    # ------------------------------------------------------------------ properties
    @property
    def octree(self) -> Any:
        """The underlying ``octomap.OcTree`` (read it; insert through this class)."""
        return self._tree

    @property
    def resolution(self) -> float:
        """Voxel size (m)."""
        return self.settings.resolution

    @property
    def frontier_count(self) -> int:
        """Number of frontier voxels."""
        return self._frontier_count

    # ------------------------------------------------------------------ insertion
    def _skip(self, reason: str, n_input: int, message: str) -> InsertResult:
        self.warnings[reason] += 1
        logger.debug("insertion skipped (%s): %s", reason, message)
        return InsertResult(n_input=n_input, skipped=reason)

    def insert_point_cloud(
        self,
        points: ArrayLike,
        origin: ArrayLike,
        *,
        max_range: float | None = None,
        update_frontiers: bool = True,
        clear_points: ArrayLike | None = None,
    ) -> InsertResult:
        """Insert end points seen from a sensor origin, clearing free space along the rays.

        Args:
            points: (N, 3) end points, NED (m).
            origin: Sensor position, NED (m); must lie inside the bounds.
            max_range: Range limit (m); default ``settings.max_range`` (the smaller wins).
            update_frontiers: Refresh the frontier flags around the changed voxels (set
                False to call :meth:`update_frontiers` yourself, e.g. to time it).
            clear_points: (M, 3) ends (NED, m) of rays that returned nothing: free space
                up to them (their end voxel excluded, as for a hit), no hit. Their length
                is the caller's business (see :meth:`insert_depth_frame`); non-finite
                ones are dropped. A voxel hit in this insertion is never cleared by
                them (nor by the rays to the hits).

        Returns:
            Counts and the changed voxels.
        """
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3) (NED, m), got shape {pts.shape}")
        n_input = len(pts)
        o = np.asarray(origin, dtype=float).reshape(-1)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            return self._skip("invalid_origin", n_input, f"sensor origin {origin!r} is not a finite 3-vector")
        if not self.view.contains_index(self.view.index_of(o))[0]:
            return self._skip("invalid_origin", n_input, f"sensor origin {o.tolist()} lies outside the map bounds")
        clear = np.zeros((0, 3)) if clear_points is None else np.asarray(clear_points, dtype=float).reshape(-1, 3)
        clear = clear[np.all(np.isfinite(clear), axis=1)]
        if n_input == 0 and len(clear) == 0:
            return self._skip("empty_cloud", 0, "empty point cloud")
        rng = self.settings.max_range if max_range is None else min(float(max_range), self.settings.max_range)

        finite = np.all(np.isfinite(pts), axis=1)
        n_invalid = int(n_input - finite.sum())
        pts = pts[finite]
        in_range = np.linalg.norm(pts - o, axis=1) <= rng
        n_out_of_range = int(len(pts) - in_range.sum())
        pts = pts[in_range]
        view = self.view
        idx = view.index_of(pts)
        inside = view.contains_index(idx)
        n_out_of_bounds = int(len(pts) - inside.sum())
        # a return beyond the map's box (the seabed under its floor, a structure past its
        # edge) still saw clear water along the part of its ray inside the box
        clear = np.vstack([clear, pts[~inside]])
        idx = idx[inside]
        for reason, count in (
            ("invalid_points", n_invalid),
            ("out_of_range", n_out_of_range),
            ("out_of_bounds", n_out_of_bounds),
        ):
            if count:
                self.warnings[reason] += count
                logger.debug("dropped %d points (%s)", count, reason)
        if len(idx) == 0 and len(clear) == 0:
            return self._skip("empty_cloud", n_input, "no valid points left")

        res = self.settings.resolution
        end_lin = np.unique(view.linear(idx))
        end_idx = view.unravel(end_lin)
        centers32 = view.index_to_center(end_idx).astype(np.float32)
        origin32 = o.astype(np.float32)
        ray_lin = octomap_ray_keys(origin32, centers32, res, view.key_min, view.shape)
        if len(clear):
            # Each ray to its exact end: moved to its end voxel's centre (as the hits are),
            # a ray that passed beside a thin structure would be traced through its edge.
            # Ends outside the grid still clear the part of their ray inside it.
            miss_lin = octomap_ray_keys(origin32, clear.astype(np.float32), res, view.key_min, view.shape)
            ray_lin = np.union1d(ray_lin, miss_lin)
        # A voxel hit in this insertion stays a hit: rays passing by a thin structure
        # (through its voxel, beside the surface) must not erase it in the same frame.
        free_lin = np.setdiff1d(ray_lin, end_lin, assume_unique=True)
        n_touched = len(free_lin) + len(end_lin)

        # OctoMap skips an update that cannot change a voxel already at its clamping
        # bound ("early abort"); skip those here too, before the octree sees them.
        flat_l = self._logodds.reshape(-1)
        flat_s = view.state.reshape(-1)
        known_free = flat_s[free_lin] != VoxelState.UNKNOWN
        free_lin = free_lin[~(known_free & (flat_l[free_lin] <= self._lmin))]
        known_end = flat_s[end_lin] != VoxelState.UNKNOWN
        end_lin = end_lin[~(known_end & (flat_l[end_lin] >= self._lmax))]
        # The octree gets exactly these key sets (what its insertPointCloud would
        # compute), misses first, then hits; the mirror applies the same updates.
        if len(free_lin):
            self._tree.updateNodes(view.index_to_center(view.unravel(free_lin)), False)
        if len(end_lin):
            self._tree.updateNodes(view.index_to_center(view.unravel(end_lin)), True)
        touched = np.concatenate([free_lin, end_lin])
        old_state = flat_s[touched].copy()
        for lin, delta in ((free_lin, self._miss), (end_lin, self._hit)):
            known = flat_s[lin] != VoxelState.UNKNOWN
            value = np.where(known, flat_l[lin], np.float32(0.0)) + delta
            flat_l[lin] = np.clip(value, self._lmin, self._lmax).astype(np.float32)
        new_state = np.where(flat_l[touched] >= self._locc, VoxelState.OCCUPIED, VoxelState.FREE).astype(np.int8)
        flat_s[touched] = new_state
        changed = view.unravel(touched[new_state != old_state])
        if len(changed):
            self.revision += 1
        delta_f = self.update_frontiers(changed) if update_frontiers else 0
        return InsertResult(
            n_input=n_input,
            n_inserted=int(len(idx)),
            n_endpoints=int(len(end_idx)),
            n_invalid=n_invalid,
            n_out_of_range=n_out_of_range,
            n_out_of_bounds=n_out_of_bounds,
            n_touched=int(n_touched),
            changed=changed,
            frontier_delta=delta_f,
        )

    def insert_depth_frame(
        self, frame: DepthFrame, *, update_frontiers: bool = True, clearing_range: float | None = None
    ) -> InsertResult:
        """Insert a depth image at its camera pose.

        Pixels with a return are hits (free space up to them); pixels without a return
        (``+inf``) clear their ray up to ``min(clearing_range, frame.max_range,
        settings.max_range)`` (range along the ray) when ``clearing_range`` is given;
        invalid pixels (``nan``) are not used.

        Args:
            frame: Depth image with the camera pose in the world (NED).
            update_frontiers: See :meth:`insert_point_cloud`.
            clearing_range: How far (m) a ray without a return is taken as free; None
                (or 0) uses no-return pixels not at all.
        """
        origin = np.asarray(frame.camera_pose.position, dtype=float)
        if not (np.all(np.isfinite(origin)) and np.all(np.isfinite(frame.camera_pose.rpy))):
            return self._skip("invalid_origin", int(np.isfinite(frame.depth).sum()), "camera pose contains NaN / inf")
        clear = None
        if clearing_range is not None and clearing_range > 0:
            reach = min(float(clearing_range), float(frame.max_range), self.settings.max_range)
            clear = no_return_ends(frame, reach)
        return self.insert_point_cloud(
            frame.points_world(),
            origin,
            max_range=frame.max_range,
            update_frontiers=update_frontiers,
            clear_points=clear,
        )

    def update_frontiers(self, changed: ArrayLike) -> int:
        """Refresh the frontier flags around voxels (K, 3 grid indices) whose state changed."""
        delta = update_frontiers(self.view, changed, self.settings.frontier)
        self._frontier_count += delta
        return delta

    def mark_free_box(self, center: ArrayLike, half_extents: ArrayLike, *, only_unknown: bool = False) -> int:
        """Mark every voxel of a box free (e.g. water the vehicle's body has occupied).

        Free voxels are set to the lower clamping value in the octree and the view.

        Args:
            center: Box centre, NED (m).
            half_extents: Half sizes (m) along x, y, z.
            only_unknown: Leave voxels already known (free or occupied) as they are.

        Returns:
            Number of voxels whose state changed.
        """
        c = np.asarray(center, dtype=float).reshape(3)
        h = np.asarray(half_extents, dtype=float).reshape(3)
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(h)) and np.all(h >= 0.0)):
            raise ValueError(
                f"mark_free_box expects a finite centre and half extents >= 0, got {center!r}, {half_extents!r}"
            )
        view = self.view
        lo = np.clip(view.index_of(c - h)[0], 0, np.asarray(view.shape) - 1)
        hi = np.clip(view.index_of(c + h)[0], 0, np.asarray(view.shape) - 1)
        grid = np.stack(
            np.meshgrid(*[np.arange(a, b + 1) for a, b in zip(lo, hi, strict=True)], indexing="ij"), axis=-1
        ).reshape(-1, 3)
        lin = view.linear(grid)
        flat_s = view.state.reshape(-1)
        if only_unknown:
            keep = flat_s[lin] == VoxelState.UNKNOWN
            grid, lin = grid[keep], lin[keep]
        old = flat_s[lin].copy()
        centers = view.index_to_center(grid)
        for p in centers:
            node = self._tree.updateNode(p, False)
            node.setLogOdds(float(self._lmin))
        self._tree.updateInnerOccupancy()
        self._logodds.reshape(-1)[lin] = self._lmin
        flat_s[lin] = VoxelState.FREE
        changed = grid[old != VoxelState.FREE]
        if len(changed):
            self.revision += 1
        self.update_frontiers(changed)
        return int(len(changed))

    # ------------------------------------------------------------------ queries
    def state_at(self, points: ArrayLike) -> NDArray[np.int8]:
        """States (:class:`VoxelState` values, -1 outside the bounds) of the voxels containing ``points``."""
        return self.view.state_at(points)

    def occupied_centers(self) -> FloatArray:
        """(M, 3) centres (NED, m) of the occupied voxels in the bounds."""
        return self.view.index_to_center(self.view.indices_with_state_occupied())

    def frontier_centers(self) -> FloatArray:
        """(F, 3) centres (NED, m) of the frontier voxels."""
        return self.view.index_to_center(self.view.frontier_indices())

    def frontier_clusters(self) -> list[FrontierCluster]:
        """Clusters of the current frontier voxels (see :func:`cluster_frontiers`), largest first."""
        return cluster_frontiers(self.view, self.settings.frontier)

    def octree_labels(self, points: ArrayLike) -> NDArray[np.int8]:
        """States of ``points`` asked of the octree itself (for cross-checks of the view)."""
        labels = np.asarray(self._tree.getLabels(np.asarray(points, dtype=float).reshape(-1, 3)))
        # octomap labels: -1 unknown, 0 free, 1 occupied
        return (labels + 1).astype(np.int8)

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the octree: ``.bt`` (OctoMap binary, occupied/free only) or ``.ot`` (full).

        The file is written next to the target and renamed over it, so a failed write
        leaves an existing file intact. Saving does not alter the map in memory.
        """
        write_octree(self._tree, path)

    def load(self, path: str | os.PathLike[str]) -> None:
        """Replace this map by a saved one; on any error the map is left as it was.

        Raises:
            MapFileError: The file is missing, corrupt, not an OcTree, or of another resolution.
        """
        s = self.settings
        clamping = (math.log(s.clamp_min / (1.0 - s.clamp_min)), math.log(s.clamp_max / (1.0 - s.clamp_max)))
        tree = read_octree(path, s.resolution, clamping)
        # The file's sensor model is not stored in .bt: apply ours for future updates.
        s = self.settings
        tree.setProbHit(s.prob_hit)
        tree.setProbMiss(s.prob_miss)
        tree.setClampingThresMin(s.clamp_min)
        tree.setClampingThresMax(s.clamp_max)
        tree.setOccupancyThres(s.occupancy_threshold)
        view = DenseView(s.bounds_min, s.bounds_max, s.resolution)
        logodds = np.zeros(view.shape, dtype=np.float32)
        fill_from_tree(tree, view, logodds)
        recompute_frontiers(view, s.frontier)
        self._tree, self.view, self._logodds = tree, view, logodds
        self._read_tree_constants()
        self._frontier_count = int(view.frontier.sum())
        self.revision += 1

    @classmethod
    def from_file(cls, path: str | os.PathLike[str], settings: MapSettings = MapSettings()) -> OccupancyMap:
        """A map loaded from a ``.bt`` / ``.ot`` file (see :meth:`load`)."""
        m = cls(settings)
        m.load(path)
        return m
