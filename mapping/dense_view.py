"""Dense voxel view of the map for fast batched queries and ray casting.

The view is a 3D ``int8`` array of voxel states over the map bounds (NED world
frame), aligned with the OctoMap key grid (voxel faces at integer multiples of the
resolution), plus a boolean array of frontier flags. The occupancy map keeps it
in step with the octree after every insertion, touching only the voxels that
insertion changed.

:meth:`DenseView.cast` traverses many rays at once with a vectorised 3D DDA
(Amanatides and Woo): one numpy step advances every live ray by one voxel, so a
batch of thousands of rays (e.g. the simulated sensor of hundreds of candidate
viewpoints) costs a few hundred numpy operations in total, not a Python loop per ray.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from merrow.frames import FloatArray

__all__ = ["VoxelState", "DenseView", "RayCastResult", "SeenCounts", "OUTSIDE"]

IntArray = NDArray[np.int64]

#: State reported for points outside the view's bounds.
OUTSIDE = -1


class VoxelState(IntEnum):
    """Classification of a voxel (values stored in :attr:`DenseView.state`)."""

    UNKNOWN = 0
    FREE = 1
    OCCUPIED = 2


@dataclass(frozen=True)
class RayCastResult:
    """Outcome of :meth:`DenseView.cast` for N rays.

    Attributes:
        distance: (N,) distance (m) from the ray origin to where the ray entered its
            stopping voxel; where nothing stopped it, the distance at which it left
            the view or reached ``max_range``.
        hit: (N,) True when the ray stopped on a voxel of a stopping state within range.
        hit_index: (N, 3) grid index of the stopping voxel, -1 where ``hit`` is False.
        hit_state: (N,) state of the stopping voxel, -1 where ``hit`` is False.
        hit_frontier: (N,) frontier flag of the stopping voxel (False without a hit).
        steps: (N,) number of voxels each ray visited (stopping voxel included).
        ray_ids: (M,) ray of every visited voxel, only with ``record=True`` (else empty).
        voxels: (M,) linear index (C order) of every visited voxel, in visiting order per ray.
        states: (M,) state of every visited voxel.
    """

    distance: FloatArray
    hit: NDArray[np.bool_]
    hit_index: IntArray
    hit_state: NDArray[np.int8]
    hit_frontier: NDArray[np.bool_]
    steps: IntArray
    ray_ids: IntArray
    voxels: IntArray
    states: NDArray[np.int8]

    @property
    def total_steps(self) -> int:
        """Voxel steps done by the whole batch."""
        return int(self.steps.sum())


@dataclass(frozen=True)
class SeenCounts:
    """Distinct voxels seen per group of rays (e.g. per candidate viewpoint).

    Attributes:
        frontier: (G,) distinct frontier voxels seen: among all visited voxels when the
            cast was recorded (so free frontier voxels of the classic rule count), else
            among the stopping voxels (enough for the surface rule, whose frontier
            voxels are occupied and stop rays).
        occupied: (G,) distinct occupied voxels among the stopping voxels.
        unknown: (G,) distinct unknown voxels visited (needs ``record=True``; else 0).
    """

    frontier: IntArray
    occupied: IntArray
    unknown: IntArray


class DenseView:
    """Voxel states over an axis-aligned box.

    Args:
        bounds_min: Lowest corner ``[x, y, z]`` of the region (NED, m).
        bounds_max: Highest corner (NED, m); every component above ``bounds_min``.
        resolution: Voxel size (m).

    Attributes:
        resolution: Voxel size (m).
        key_min: (3,) integer voxel coordinate (``floor(x / resolution)``) of index 0.
        origin: (3,) world position (m) of the lowest corner of voxel index 0.
        shape: Grid shape ``(nx, ny, nz)``.
        state: (nx, ny, nz) ``int8`` voxel states (:class:`VoxelState` values).
        frontier: (nx, ny, nz) frontier flags.
    """

    def __init__(self, bounds_min: ArrayLike, bounds_max: ArrayLike, resolution: float) -> None:
        lo = np.asarray(bounds_min, dtype=float)
        hi = np.asarray(bounds_max, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"bounds must be two finite 3-vectors (m), got {bounds_min!r}, {bounds_max!r}")
        if np.any(hi <= lo):
            raise ValueError(f"bounds_max must exceed bounds_min on every axis, got {lo.tolist()} and {hi.tolist()}")
        if not (np.isfinite(resolution) and resolution > 0.0):
            raise ValueError(f"resolution must be > 0 (m), got {resolution!r}")
        self.resolution = float(resolution)
        inv = 1.0 / self.resolution
        self.key_min = np.floor(lo * inv + 1e-9).astype(np.int64)
        key_max = np.ceil(hi * inv - 1e-9).astype(np.int64)
        self.shape: tuple[int, int, int] = tuple(int(v) for v in (key_max - self.key_min))  # type: ignore[assignment]
        self.origin = self.key_min * self.resolution
        self.state = np.zeros(self.shape, dtype=np.int8)
        self.frontier = np.zeros(self.shape, dtype=bool)
        self._strides = np.array([self.shape[1] * self.shape[2], self.shape[2], 1], dtype=np.int64)

    # ------------------------------------------------------------------ indexing
    @property
    def size(self) -> int:
        """Number of voxels."""
        return int(np.prod(self.shape))

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """The covered box ``(min, max)`` (m), the requested bounds snapped outwards to voxel faces."""
        return self.origin.copy(), self.origin + np.asarray(self.shape) * self.resolution

    def index_of(self, points: ArrayLike) -> IntArray:
        """Grid indices (N, 3) of the voxels containing ``points`` (N, 3) (may lie outside the grid)."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        return np.floor(p * (1.0 / self.resolution)).astype(np.int64) - self.key_min

    def contains_index(self, idx: ArrayLike) -> NDArray[np.bool_]:
        """True for the grid indices (N, 3) that lie inside the grid."""
        i = np.asarray(idx).reshape(-1, 3)
        return np.all((i >= 0) & (i < np.asarray(self.shape)), axis=1)

    def index_to_center(self, idx: ArrayLike) -> FloatArray:
        """World centres (N, 3) (m) of grid indices (N, 3)."""
        return (np.asarray(idx, dtype=float).reshape(-1, 3) + self.key_min + 0.5) * self.resolution

    def linear(self, idx: ArrayLike) -> IntArray:
        """C-order linear indices of grid indices (N, 3) (inside the grid)."""
        return np.asarray(idx, dtype=np.int64).reshape(-1, 3) @ self._strides

    def unravel(self, linear: ArrayLike) -> IntArray:
        """Grid indices (N, 3) of C-order linear indices."""
        return np.stack(np.unravel_index(np.asarray(linear, dtype=np.int64), self.shape), axis=1).astype(np.int64)

    def state_at(self, points: ArrayLike) -> NDArray[np.int8]:
        """States of the voxels containing ``points`` (N, 3); :data:`OUTSIDE` beyond the bounds."""
        idx = self.index_of(points)
        inside = self.contains_index(idx)
        out = np.full(len(idx), OUTSIDE, dtype=np.int8)
        out[inside] = self.state.reshape(-1)[self.linear(idx[inside])]
        return out

    def indices_with_state_occupied(self) -> IntArray:
        """Grid indices (M, 3) of all occupied voxels."""
        return np.argwhere(self.state == VoxelState.OCCUPIED).astype(np.int64)

    def frontier_indices(self) -> IntArray:
        """Grid indices (F, 3) of all frontier voxels."""
        return np.argwhere(self.frontier).astype(np.int64)

    def counts(self) -> dict[VoxelState, int]:
        """Number of voxels in each state."""
        hist = np.bincount(self.state.reshape(-1), minlength=3)
        return {s: int(hist[s]) for s in VoxelState}

    # ------------------------------------------------------------------ ray casting
    def cast(
        self,
        origins: ArrayLike,
        directions: ArrayLike,
        max_range: float | ArrayLike,
        *,
        stop_at_unknown: bool = False,
        record: bool = False,
    ) -> RayCastResult:
        """Cast N rays through the grid at once.

        A ray visits voxels in order from its origin (or from where it enters the
        grid) and stops on the first occupied voxel (and, with ``stop_at_unknown``,
        on the first unknown one), at ``max_range`` or where it leaves the grid.

        Args:
            origins: (N, 3) or (3,) ray origins, NED (m).
            directions: (N, 3) ray directions (normalised here; zero rows are invalid).
            max_range: Range (m), scalar or (N,).
            stop_at_unknown: Also stop on unknown voxels (an optimistic sensor model sees
                nothing past unknown space).
            record: Also return every visited voxel (for counting unknown voxels seen).

        Returns:
            Per-ray results (see :class:`RayCastResult`).
        """
        d = np.asarray(directions, dtype=float).reshape(-1, 3)
        n = len(d)
        o = np.broadcast_to(np.asarray(origins, dtype=float).reshape(-1, 3), (n, 3))
        rng = np.broadcast_to(np.asarray(max_range, dtype=float), (n,))
        norm = np.linalg.norm(d, axis=1)
        if not (np.all(np.isfinite(o)) and np.all(np.isfinite(d)) and np.all(norm > 0.0)):
            raise ValueError("cast: origins and directions must be finite and directions non-zero")
        if np.any(~np.isfinite(rng) | (rng < 0.0)):
            raise ValueError(f"cast: max_range must be finite and >= 0 (m), got {max_range!r}")
        d = d / norm[:, None]
        res = self.resolution
        shape = np.asarray(self.shape)

        # Entry and exit of the grid box (slab method), in metres along each ray.
        g = (o - self.origin) / res  # continuous voxel coordinates
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_d = np.where(d != 0.0, 1.0 / d, np.inf)
            t0 = -g * inv_d * res
            t1 = (shape - g) * inv_d * res
        t0 = np.where(d != 0.0, t0, np.where((g >= 0) & (g < shape), -np.inf, np.inf))
        t1 = np.where(d != 0.0, t1, np.where((g >= 0) & (g < shape), np.inf, -np.inf))
        t_enter = np.maximum(np.minimum(t0, t1).max(axis=1), 0.0)
        t_exit = np.maximum(t0, t1).min(axis=1)
        t_end = np.minimum(t_exit, rng)

        distance = t_end.copy()
        hit = np.zeros(n, dtype=bool)
        hit_lin = np.full(n, -1, dtype=np.int64)
        steps = np.zeros(n, dtype=np.int64)
        rec_rays: list[IntArray] = []
        rec_vox: list[IntArray] = []
        rec_state: list[NDArray[np.int8]] = []

        live = np.flatnonzero(t_enter < t_end)
        if live.size:
            te = t_enter[live]
            start = g[live] + d[live] * (te / res)[:, None]
            idx = np.clip(np.floor(start).astype(np.int64), 0, shape - 1)
            dl = d[live]
            step = np.sign(dl).astype(np.int64)
            with np.errstate(divide="ignore", invalid="ignore"):
                t_max = np.where(dl != 0.0, ((idx + (step > 0)) - g[live]) * res / dl, np.inf)
                t_delta = np.where(dl != 0.0, res / np.abs(dl), np.inf)
            t_max = np.maximum(t_max, te[:, None]).reshape(-1)
            t_delta = t_delta.reshape(-1)
            ray = live
            lin = idx @ self._strides
            t_cur = te
            # Stop a hair before the exit face, so accumulated rounding can never step
            # a ray out of the grid (its linear index would alias another voxel).
            t_stop = np.minimum(t_end[live], t_exit[live] - 1e-7)
            # Flat (A * 3) per-axis arrays: one gather per quantity and step.
            stride_step = (step * self._strides).reshape(-1)
            base = np.arange(live.size) * 3
            # One extra FREE cell past the grid: finished rays park there (with a zero
            # stride and an infinite stop distance), so the loop needs no alive mask.
            sentinel = self.size
            flat_state = np.append(self.state.reshape(-1), np.int8(VoxelState.FREE))
            occupied = np.int8(VoxelState.OCCUPIED)
            unknown_state = np.int8(VoxelState.UNKNOWN)
            n_alive = live.size
            n_rows = live.size
            it = 0
            while n_alive:
                s = flat_state[lin]
                if record:
                    moving = lin != sentinel
                    rec_rays.append(ray[moving])
                    rec_vox.append(lin[moving])
                    rec_state.append(s[moving])
                stop = s == occupied
                if stop_at_unknown:
                    stop |= (s == unknown_state) & (lin != sentinel)
                if stop.any():
                    r = ray[stop]
                    hit[r] = True
                    hit_lin[r] = lin[stop]
                    distance[r] = t_cur[stop]
                # Advance every ray by one voxel along the axis of its nearest face.
                t0, t1, t2 = t_max[base], t_max[base + 1], t_max[base + 2]
                f = base + np.where(t0 < t1, np.where(t0 < t2, 0, 2), np.where(t1 < t2, 1, 2))
                t_next = t_max[f]
                t_max[f] = t_next + t_delta[f]
                lin += stride_step[f]
                it += 1
                ended = stop | (t_next >= t_stop)
                if ended.any():
                    rows = np.flatnonzero(ended)
                    steps[ray[rows]] = it
                    n_alive -= rows.size
                    lin[rows] = sentinel
                    t_stop[rows] = np.inf
                    stride_step[(rows[:, None] * 3 + np.arange(3)).reshape(-1)] = 0
                t_cur = t_next
                # Compact once a quarter of the rows are parked.
                if n_alive and n_alive < 0.75 * n_rows:
                    rows = np.flatnonzero(lin != sentinel)
                    sel = (rows[:, None] * 3 + np.arange(3)).reshape(-1)
                    ray, lin, t_cur, t_stop = ray[rows], lin[rows], t_cur[rows], t_stop[rows]
                    t_max, t_delta, stride_step = t_max[sel], t_delta[sel], stride_step[sel]
                    base = np.arange(rows.size) * 3
                    n_rows = rows.size

        hit_index = np.full((n, 3), -1, dtype=np.int64)
        hit_state = np.full(n, -1, dtype=np.int8)
        hit_frontier = np.zeros(n, dtype=bool)
        if hit.any():
            hl = hit_lin[hit]
            hit_index[hit] = self.unravel(hl)
            hit_state[hit] = self.state.reshape(-1)[hl]
            hit_frontier[hit] = self.frontier.reshape(-1)[hl]
        empty_i = np.zeros(0, dtype=np.int64)
        return RayCastResult(
            distance=distance,
            hit=hit,
            hit_index=hit_index,
            hit_state=hit_state,
            hit_frontier=hit_frontier,
            steps=steps,
            ray_ids=np.concatenate(rec_rays) if rec_rays else empty_i,
            voxels=np.concatenate(rec_vox) if rec_vox else empty_i,
            states=np.concatenate(rec_state) if rec_state else np.zeros(0, dtype=np.int8),
        )

    def seen_counts(self, result: RayCastResult, groups: ArrayLike, n_groups: int) -> SeenCounts:
        """Distinct frontier / occupied / unknown voxels seen by each group of rays.

        Args:
            result: A cast of N rays.
            groups: (N,) group (e.g. viewpoint) number in ``[0, n_groups)`` of every ray.
            n_groups: Number of groups.
        """
        grp = np.asarray(groups, dtype=np.int64).reshape(-1)
        if grp.shape != result.hit.shape:
            raise ValueError(f"groups must have one entry per ray ({result.hit.size}), got {grp.size}")
        if grp.size and (grp.min() < 0 or grp.max() >= n_groups):
            raise ValueError(f"groups must lie in [0, {n_groups}), got range [{grp.min()}, {grp.max()}]")
        size = self.size
        hit_lin = np.where(result.hit, self.linear(np.maximum(result.hit_index, 0)), -1)

        def distinct(mask: NDArray[np.bool_], g: IntArray, lin: IntArray) -> IntArray:
            keys = np.unique(g[mask] * size + lin[mask])
            return np.bincount(keys // size, minlength=n_groups).astype(np.int64)

        occupied = distinct(result.hit & (result.hit_state == VoxelState.OCCUPIED), grp, hit_lin)
        if result.voxels.size:
            visited_groups = grp[result.ray_ids]
            frontier = distinct(self.frontier.reshape(-1)[result.voxels], visited_groups, result.voxels)
            unknown = distinct(result.states == VoxelState.UNKNOWN, visited_groups, result.voxels)
        else:
            frontier = distinct(result.hit & result.hit_frontier, grp, hit_lin)
            unknown = np.zeros(n_groups, dtype=np.int64)
        return SeenCounts(frontier=frontier, occupied=occupied, unknown=unknown)
