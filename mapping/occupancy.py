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
import os
import tempfile
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numba
import numpy as np
import octomap
from numpy.typing import ArrayLike, NDArray

from merrow.frames import FloatArray
from merrow.mapping.dense_view import DenseView, VoxelState
from merrow.mapping.frontier import (
    FrontierCluster,
    FrontierSettings,
    cluster_frontiers,
    recompute_frontiers,
    update_frontiers,
)
from merrow.types import DepthFrame

logger = logging.getLogger(__name__)

__all__ = ["MapSettings", "InsertResult", "OccupancyMap", "MapFileError"]

IntArray = NDArray[np.int64]


class MapFileError(Exception):
    """A map file could not be read (corrupt, not an OctoMap file, other resolution)."""


@dataclass(frozen=True)
class MapSettings:
    """Occupancy map settings.

    Attributes:
        resolution: Voxel size (m).
        max_range: Points farther than this from the sensor (m) are dropped.
        prob_hit: Probability of occupancy after a hit (OctoMap ``probHit``).
        prob_miss: Probability after a ray passes through (OctoMap ``probMiss``).
        clamp_min: Lower clamping probability (OctoMap ``clampingThresMin``).
        clamp_max: Upper clamping probability (OctoMap ``clampingThresMax``).
        occupancy_threshold: Probability from which a voxel counts as occupied.
        bounds_min: Lowest corner of the exploration volume, NED (m).
        bounds_max: Highest corner of the exploration volume, NED (m).
        frontier: Frontier rule and clustering.
    """

    resolution: float = 0.2
    max_range: float = 10.0
    prob_hit: float = 0.7
    prob_miss: float = 0.4
    clamp_min: float = 0.1192
    clamp_max: float = 0.971
    occupancy_threshold: float = 0.5
    bounds_min: tuple[float, float, float] = (-20.0, -20.0, 0.0)
    bounds_max: tuple[float, float, float] = (20.0, 20.0, 30.0)
    frontier: FrontierSettings = field(default_factory=FrontierSettings)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.resolution) and self.resolution > 0.0):
            raise ValueError(f"MapSettings.resolution must be > 0 (m), got {self.resolution!r}")
        if not (np.isfinite(self.max_range) and self.max_range > 0.0):
            raise ValueError(f"MapSettings.max_range must be > 0 (m), got {self.max_range!r}")
        if not 0.5 < self.prob_hit < 1.0:
            raise ValueError(f"MapSettings.prob_hit must lie in (0.5, 1), got {self.prob_hit!r}")
        if not 0.0 < self.prob_miss < 0.5:
            raise ValueError(f"MapSettings.prob_miss must lie in (0, 0.5), got {self.prob_miss!r}")
        if not 0.0 < self.clamp_min < self.occupancy_threshold < self.clamp_max < 1.0:
            raise ValueError(
                "MapSettings expects 0 < clamp_min < occupancy_threshold < clamp_max < 1, got "
                f"{self.clamp_min!r}, {self.occupancy_threshold!r}, {self.clamp_max!r}"
            )
        lo, hi = np.asarray(self.bounds_min, dtype=float), np.asarray(self.bounds_max, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo) or not np.all(np.isfinite(np.r_[lo, hi])):
            raise ValueError(f"MapSettings bounds must be finite with min < max per axis, got {self.bounds_min!r}, {self.bounds_max!r}")

    @classmethod
    def from_bounds(cls, bounds: Any, base: MapSettings | None = None) -> MapSettings:
        """``base`` (default settings when ``None``) with the exploration volume of a config ``Bounds``."""
        return replace(base or cls(), bounds_min=tuple(map(float, bounds.min)), bounds_max=tuple(map(float, bounds.max)))


@dataclass(frozen=True)
class InsertResult:
    """What one insertion did.

    Attributes:
        n_input: Points given.
        n_inserted: Points used (finite, within range and bounds).
        n_endpoints: Distinct end voxels inserted.
        n_invalid: Points dropped for NaN / inf.
        n_out_of_range: Points dropped beyond ``max_range``.
        n_out_of_bounds: Points dropped outside the exploration volume.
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


@numba.njit(cache=True, nogil=True)
def _trace_octomap_rays(
    origin32: NDArray[np.float32],
    ends32: NDArray[np.float32],
    res: float,
    key_o: IntArray,
    code_o: int,
    code_e: IntArray,
    pstride: IntArray,
    mark: NDArray[np.bool_],
) -> None:
    """Mark the padded-box codes OctoMap's ``computeRayKeys`` visits on each ray.

    Per ray, in OctoMap's arithmetic: the direction is normalised in single precision,
    the face distances are stepped in double precision, a ray ends on its end key or
    once its nearest face lies beyond its length; the end key itself is not marked.
    """
    inv_inf = np.inf
    o0 = np.float64(origin32[0])
    o1 = np.float64(origin32[1])
    o2 = np.float64(origin32[2])
    mark[code_o] = True
    for e in range(ends32.shape[0]):
        d0 = ends32[e, 0] - origin32[0]
        d1 = ends32[e, 1] - origin32[1]
        d2 = ends32[e, 2] - origin32[2]
        length = np.float32(np.sqrt(np.float64(d0 * d0 + d1 * d1 + d2 * d2)))
        d0 = d0 / length
        d1 = d1 / length
        d2 = d2 / length
        length64 = np.float64(length)
        s0 = 1 if d0 > 0 else (-1 if d0 < 0 else 0)
        s1 = 1 if d1 > 0 else (-1 if d1 < 0 else 0)
        s2 = 1 if d2 > 0 else (-1 if d2 < 0 else 0)
        tx = inv_inf
        ty = inv_inf
        tz = inv_inf
        dx = inv_inf
        dy = inv_inf
        dz = inv_inf
        if s0 != 0:
            half = np.float64(np.float32(s0 * res * 0.5))
            tx = ((key_o[0] + 0.5) * res + half - o0) / np.float64(d0)
            dx = res / abs(np.float64(d0))
        if s1 != 0:
            half = np.float64(np.float32(s1 * res * 0.5))
            ty = ((key_o[1] + 0.5) * res + half - o1) / np.float64(d1)
            dy = res / abs(np.float64(d1))
        if s2 != 0:
            half = np.float64(np.float32(s2 * res * 0.5))
            tz = ((key_o[2] + 0.5) * res + half - o2) / np.float64(d2)
            dz = res / abs(np.float64(d2))
        cur = code_o
        end = code_e[e]
        while True:
            if tx < ty:
                if tx < tz:
                    cur += s0 * pstride[0]
                    tx += dx
                else:
                    cur += s2 * pstride[2]
                    tz += dz
            elif ty < tz:
                cur += s1 * pstride[1]
                ty += dy
            else:
                cur += s2 * pstride[2]
                tz += dz
            if cur == end or min(min(tx, ty), tz) > length64:
                break
            mark[cur] = True


def _octomap_ray_keys(
    origin32: NDArray[np.float32], ends32: NDArray[np.float32], res: float, key_min: IntArray, shape: tuple[int, int, int]
) -> IntArray:
    """Distinct voxels OctoMap's ``computeRayKeys`` visits from ``origin`` to the end points.

    Keys are ``floor(x / res)`` per axis (OctoMap's key without its 2^15 offset). The
    end voxel of a ray is excluded, its origin voxel included (unless it is the end
    voxel). Single precision is used where OctoMap uses it. Returns the sorted C-order
    linear indices in the grid of ``shape`` whose index 0 has key ``key_min``; keys
    outside that grid are dropped.
    """
    inv = 1.0 / res
    o64 = origin32.astype(np.float64)
    key_o = np.floor(o64 * inv).astype(np.int64)
    key_e = np.floor(ends32.astype(np.float64) * inv).astype(np.int64)
    differ = np.any(key_e != key_o, axis=1)
    ends32, key_e = ends32[differ], key_e[differ]
    if len(ends32) == 0:
        return np.zeros(0, dtype=np.int64)
    # Codes in the rays' bounding box padded by one voxel on each side: a numerical
    # overshoot of one voxel past an end point cannot alias another voxel, and the
    # box is small enough to deduplicate by marking.
    lo = np.minimum(key_o, key_e.min(axis=0)) - 1
    pshape = np.maximum(key_o, key_e.max(axis=0)) + 2 - lo
    pstride = np.array([pshape[1] * pshape[2], pshape[2], 1], dtype=np.int64)
    code_o = int((key_o - lo) @ pstride)
    code_e = (key_e - lo) @ pstride
    mark = np.zeros(int(np.prod(pshape)), dtype=bool)
    _trace_octomap_rays(
        np.ascontiguousarray(origin32, dtype=np.float32),
        np.ascontiguousarray(ends32, dtype=np.float32),
        float(res),
        key_o,
        code_o,
        code_e,
        pstride,
        mark,
    )
    keys = np.stack(np.unravel_index(np.flatnonzero(mark), tuple(pshape)), axis=1) + (lo - key_min)
    keys = keys[np.all((keys >= 0) & (keys < np.asarray(shape)), axis=1)]
    return keys[:, 0] * (shape[1] * shape[2]) + keys[:, 1] * shape[2] + keys[:, 2]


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
    ) -> InsertResult:
        """Insert end points seen from a sensor origin, clearing free space along the rays.

        Args:
            points: (N, 3) end points, NED (m).
            origin: Sensor position, NED (m); must lie inside the bounds.
            max_range: Range limit (m); default ``settings.max_range`` (the smaller wins).
            update_frontiers: Refresh the frontier flags around the changed voxels (set
                False to call :meth:`update_frontiers` yourself, e.g. to time it).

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
        if n_input == 0:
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
        idx = idx[inside]
        for reason, count in (("invalid_points", n_invalid), ("out_of_range", n_out_of_range), ("out_of_bounds", n_out_of_bounds)):
            if count:
                self.warnings[reason] += count
                logger.debug("dropped %d points (%s)", count, reason)
        if len(idx) == 0:
            return self._skip("empty_cloud", n_input, "no valid points left")

        res = self.settings.resolution
        end_lin = np.unique(view.linear(idx))
        end_idx = view.unravel(end_lin)
        centers32 = view.index_to_center(end_idx).astype(np.float32)
        origin32 = o.astype(np.float32)
        ray_lin = _octomap_ray_keys(origin32, centers32, res, view.key_min, view.shape)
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

    def insert_depth_frame(self, frame: DepthFrame, *, update_frontiers: bool = True) -> InsertResult:
        """Insert a depth image at its camera pose (pixels without a return are not used).

        Args:
            frame: Depth image with the camera pose in the world (NED).
            update_frontiers: See :meth:`insert_point_cloud`.
        """
        origin = np.asarray(frame.camera_pose.position, dtype=float)
        if not (np.all(np.isfinite(origin)) and np.all(np.isfinite(frame.camera_pose.rpy))):
            return self._skip("invalid_origin", int(np.isfinite(frame.depth).sum()), "camera pose contains NaN / inf")
        return self.insert_point_cloud(
            frame.points_world(), origin, max_range=frame.max_range, update_frontiers=update_frontiers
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
            raise ValueError(f"mark_free_box expects a finite centre and half extents >= 0, got {center!r}, {half_extents!r}")
        view = self.view
        lo = np.clip(view.index_of(c - h)[0], 0, np.asarray(view.shape) - 1)
        hi = np.clip(view.index_of(c + h)[0], 0, np.asarray(view.shape) - 1)
        grid = np.stack(np.meshgrid(*[np.arange(a, b + 1) for a, b in zip(lo, hi)], indexing="ij"), axis=-1).reshape(-1, 3)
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
        target = Path(path)
        if target.suffix not in (".bt", ".ot"):
            raise ValueError(f"map file must end in .bt or .ot, got {str(target)!r}")
        full = self._tree.write()  # const in OctoMap; writeBinary would prune this tree
        blob = octomap.OcTree.read(full).writeBinary() if target.suffix == ".bt" else full
        fd, tmp = tempfile.mkstemp(dir=target.parent if str(target.parent) else ".", suffix=target.suffix)
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(blob)
            os.replace(tmp, target)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    @staticmethod
    def _read_header(path: Path) -> tuple[bytes, dict[str, str]]:
        try:
            blob = path.read_bytes()
        except OSError as exc:
            raise MapFileError(f"cannot read map file {str(path)!r}: {exc}") from exc
        first = blob.split(b"\n", 1)[0]
        if first not in (b"# Octomap OcTree binary file", b"# Octomap OcTree file"):
            raise MapFileError(f"{str(path)!r} is not an OctoMap file (first line {first[:60]!r})")
        header: dict[str, str] = {}
        at = 0
        for _ in range(64):
            end = blob.find(b"\n", at)
            if end < 0:
                break
            line = blob[at:end].decode("ascii", errors="replace").strip()
            at = end + 1
            if line.startswith("#") or not line:
                continue
            if line == "data":
                header["data"] = str(at)
                break
            key, _, value = line.partition(" ")
            header[key] = value.strip()
        if "data" not in header or "res" not in header or header.get("id") != "OcTree":
            raise MapFileError(f"{str(path)!r}: OctoMap header incomplete or not an OcTree (got {sorted(header)})")
        return blob, header

    def load(self, path: str | os.PathLike[str]) -> None:
        """Replace this map by a saved one; on any error the map is left as it was.

        Raises:
            MapFileError: The file is missing, corrupt, not an OcTree, or of another resolution.
        """
        src = Path(path)
        blob, header = self._read_header(src)
        try:
            res = float(header["res"])
            size = int(header.get("size", "-1"))
        except ValueError as exc:
            raise MapFileError(f"{str(src)!r}: bad header value ({exc})") from exc
        if abs(res - self.settings.resolution) > 1e-9:
            raise MapFileError(f"{str(src)!r} has resolution {res} m, this map expects {self.settings.resolution} m")
        try:
            binary = blob.startswith(b"# Octomap OcTree binary file")
            tree = octomap.OcTree(res) if binary else octomap.OcTree.read(blob)
            ok = tree.readBinary(str(src)) if binary else True
        except Exception as exc:  # the binding raises on malformed streams
            raise MapFileError(f"{str(src)!r}: cannot parse OctoMap data ({exc})") from exc
        if not ok or tree is None or (size >= 0 and tree.size() != size):
            got = None if tree is None else tree.size()
            raise MapFileError(f"{str(src)!r}: corrupt OctoMap data (header size {size}, read {got})")
        if not binary:
            # A full-probability file holds a fixed number of bytes per node: a cut-off
            # tail still parses, so compare with the tree written back.
            expected = len(tree.write()) - tree.write().find(b"\ndata\n")
            found = len(blob) - blob.find(b"\ndata\n")
            if expected != found:
                raise MapFileError(f"{str(src)!r}: corrupt OctoMap data ({found} data bytes, expected {expected})")
        # The file's sensor model is not stored in .bt: apply ours for future updates.
        s = self.settings
        tree.setProbHit(s.prob_hit)
        tree.setProbMiss(s.prob_miss)
        tree.setClampingThresMin(s.clamp_min)
        tree.setClampingThresMax(s.clamp_max)
        tree.setOccupancyThres(s.occupancy_threshold)
        view = DenseView(s.bounds_min, s.bounds_max, s.resolution)
        logodds = np.zeros(view.shape, dtype=np.float32)
        self._fill_from_tree(tree, view, logodds)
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

    @staticmethod
    def _fill_from_tree(tree: Any, view: DenseView, logodds: NDArray[np.float32]) -> None:
        lo, hi = view.bounds
        depth_max = tree.getTreeDepth()
        occ = np.float32(tree.getOccupancyThresLog())
        shape = np.asarray(view.shape)
        keys, depths, values = [], [], []
        for leaf in tree.begin_leafs_bbx(lo + 1e-6, hi - 1e-6):
            key = leaf.getKey()
            keys.append((key[0], key[1], key[2]))
            depths.append(leaf.getDepth())
            values.append(leaf.getValue())
        if not keys:
            return
        offset = 1 << (depth_max - 1)
        k = np.asarray(keys, dtype=np.int64) - offset
        dep = np.asarray(depths, dtype=np.int64)
        val = np.asarray(values, dtype=np.float32)
        for d in np.unique(dep):
            sel = dep == d
            span = 1 << int(depth_max - d)
            # A pruned leaf covers span^3 voxels starting at its key aligned down to span.
            base = (k[sel] >> int(depth_max - d)) << int(depth_max - d) if span > 1 else k[sel]
            offs = np.stack(np.meshgrid(*[np.arange(span)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
            cells = (base[:, None, :] + offs[None, :, :]).reshape(-1, 3) - view.key_min
            vals = np.repeat(val[sel], len(offs))
            inside = np.all((cells >= 0) & (cells < shape), axis=1)
            cells, vals = cells[inside], vals[inside]
            logodds[cells[:, 0], cells[:, 1], cells[:, 2]] = vals
            view.state[cells[:, 0], cells[:, 1], cells[:, 2]] = np.where(vals >= occ, VoxelState.OCCUPIED, VoxelState.FREE)
