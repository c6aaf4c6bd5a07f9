"""The compiled loops of the map.

Ray walks over the dense view, distinct counts per group, 26-connected components and
OctoMap's key rays.

Each is a numba kernel (``cache=True``: compiled once per machine) with a plain NumPy
interface; ``tests/mapping/test_kernels.py`` checks them against brute-force references.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from merrow.frames import FloatArray

__all__ = ["cast_rays", "distinct_per_group", "octomap_ray_keys", "touching_components"]

IntArray = NDArray[np.int64]


@numba.njit(cache=True, nogil=True)
def cast_rays(
    origins: FloatArray,
    directions: FloatArray,
    max_range: FloatArray,
    grid_origin: FloatArray,
    shape: IntArray,
    strides: IntArray,
    res: float,
    flat_state: NDArray[np.int8],
    stop_at_unknown: bool,
    record: bool,
    distance: FloatArray,
    hit: NDArray[np.bool_],
    hit_lin: IntArray,
    steps: IntArray,
) -> tuple[IntArray, IntArray, NDArray[np.int8]]:
    """3D DDA of every ray through the grid (fills the per-ray outputs in place).

    Per ray: normalise the direction, clip the ray to the grid box (slab method), then
    step along the axis of the nearest face (ties go to the later axis) until a
    stopping voxel or until the next face lies at or past the end (range, or a hair
    before the grid's exit face so rounding never steps out of the grid). A ray
    parallel to an axis' faces and outside that axis' slab misses the grid. Returns
    the recorded (ray, voxel, state) triples, ray by ray in visiting order.
    """
    cap = 1024 if record else 1
    rec_ray = np.empty(cap, dtype=np.int64)
    rec_vox = np.empty(cap, dtype=np.int64)
    rec_state = np.empty(cap, dtype=np.int8)
    m = 0
    occupied = np.int8(2)
    unknown = np.int8(0)
    d = np.empty(3)
    g = np.empty(3)
    t_max = np.empty(3)
    t_delta = np.empty(3)
    stride_step = np.empty(3, dtype=np.int64)
    for r in range(directions.shape[0]):
        norm = np.sqrt(
            directions[r, 0] * directions[r, 0]
            + directions[r, 1] * directions[r, 1]
            + directions[r, 2] * directions[r, 2]
        )
        t_enter = -np.inf
        t_exit = np.inf
        for k in range(3):
            d[k] = directions[r, k] / norm
            g[k] = (origins[r, k] - grid_origin[k]) / res
            size = np.float64(shape[k])
            if d[k] != 0.0:
                inv = 1.0 / d[k]
                t0 = -g[k] * inv * res
                t1 = (size - g[k]) * inv * res
                lo = min(t0, t1)
                hi = max(t0, t1)
            elif g[k] >= 0.0 and g[k] < size:
                lo = -np.inf
                hi = np.inf
            else:
                lo = np.inf
                hi = -np.inf
            t_enter = max(t_enter, lo)
            t_exit = min(t_exit, hi)
        t_enter = max(t_enter, 0.0)
        t_end = min(t_exit, max_range[r])
        distance[r] = max(t_end, 0.0)
        if not t_enter < t_end:
            continue
        lin = 0
        for k in range(3):
            start = g[k] + d[k] * (t_enter / res)
            i = np.int64(np.floor(start))
            i = min(max(i, np.int64(0)), shape[k] - 1)
            lin += i * strides[k]
            step = 1 if d[k] > 0.0 else (-1 if d[k] < 0.0 else 0)
            stride_step[k] = step * strides[k]
            if d[k] != 0.0:
                t_max[k] = max((np.float64(i + (1 if step > 0 else 0)) - g[k]) * res / d[k], t_enter)
                t_delta[k] = res / abs(d[k])
            else:
                t_max[k] = max(np.inf, t_enter)
                t_delta[k] = np.inf
        t_stop = min(t_end, t_exit - 1e-7)
        t_cur = t_enter
        it = 0
        while True:
            s = flat_state[lin]
            if record:
                if m == cap:
                    cap *= 2
                    grown_r = np.empty(cap, dtype=np.int64)
                    grown_v = np.empty(cap, dtype=np.int64)
                    grown_s = np.empty(cap, dtype=np.int8)
                    grown_r[:m] = rec_ray[:m]
                    grown_v[:m] = rec_vox[:m]
                    grown_s[:m] = rec_state[:m]
                    rec_ray, rec_vox, rec_state = grown_r, grown_v, grown_s
                rec_ray[m] = r
                rec_vox[m] = lin
                rec_state[m] = s
                m += 1
            stop = s == occupied or (stop_at_unknown and s == unknown)
            if stop:
                hit[r] = True
                hit_lin[r] = lin
                distance[r] = t_cur
            # Axis of the nearest face, without branches (they mispredict on
            # slanted rays): x if it beats y and z, else y if it beats z, else z.
            c01 = t_max[0] < t_max[1]
            f = (2 - 2 * (t_max[0] < t_max[2])) if c01 else (2 - (t_max[1] < t_max[2]))
            t_next = t_max[f]
            t_max[f] = t_next + t_delta[f]
            lin += stride_step[f]
            it += 1
            if stop or t_next >= t_stop:
                steps[r] = it
                break
            t_cur = t_next
    return rec_ray[:m], rec_vox[:m], rec_state[:m]


@numba.njit(cache=True, nogil=True)
def distinct_per_group(
    group: IntArray, voxel: IntArray, mask: NDArray[np.bool_], n_groups: int, stamp: NDArray[np.int32], tag0: int
) -> IntArray:
    """Number of distinct voxels per group among the entries where ``mask`` holds.

    Entries are bucketed by group (counting sort); a voxel counts for group ``g`` when
    its stamp is not yet ``tag0 + g`` (stamps below ``tag0`` are from earlier calls).
    """
    n = group.size
    start = np.zeros(n_groups + 1, dtype=np.int64)
    for e in range(n):
        if mask[e]:
            start[group[e] + 1] += 1
    for g in range(n_groups):
        start[g + 1] += start[g]
    fill = start[:-1].copy()
    order = np.empty(start[n_groups], dtype=np.int64)
    for e in range(n):
        if mask[e]:
            g = group[e]
            order[fill[g]] = voxel[e]
            fill[g] += 1
    counts = np.zeros(n_groups, dtype=np.int64)
    for g in range(n_groups):
        tag = np.int32(tag0 + g)
        c = 0
        for k in range(start[g], start[g + 1]):
            v = order[k]
            if stamp[v] != tag:
                stamp[v] = tag
                c += 1
        counts[g] = c
    return counts


@numba.njit(cache=True, nogil=True)
def touching_components(lin: IntArray, idx: IntArray, shape: IntArray) -> IntArray:
    """Component labels of voxels under 26-connectivity, numbered by each component's first voxel.

    The voxels are given by their sorted C-order linear indices ``lin`` and grid indices ``idx``.

    Union-find over the 13 forward neighbours of every voxel (found by binary search in
    ``lin``); the numbering matches a graph search started from voxel 0, 1, ... in turn.
    """
    n = lin.size
    parent = np.arange(n)
    s0 = shape[1] * shape[2]
    s1 = shape[2]
    for a in range(n):
        for di in range(-1, 2):
            for dj in range(-1, 2):
                for dk in range(-1, 2):
                    off = di * s0 + dj * s1 + dk
                    if off <= 0:
                        continue  # each pair once, from its lower voxel
                    i, j, k = idx[a, 0] + di, idx[a, 1] + dj, idx[a, 2] + dk
                    if i < 0 or j < 0 or k < 0 or i >= shape[0] or j >= shape[1] or k >= shape[2]:
                        continue
                    b = np.searchsorted(lin, lin[a] + off)
                    if b >= n or lin[b] != lin[a] + off:
                        continue
                    ra = a
                    while parent[ra] != ra:
                        parent[ra] = parent[parent[ra]]
                        ra = parent[ra]
                    rb = b
                    while parent[rb] != rb:
                        parent[rb] = parent[parent[rb]]
                        rb = parent[rb]
                    if ra != rb:
                        if ra < rb:
                            parent[rb] = ra
                        else:
                            parent[ra] = rb
    labels = np.empty(n, dtype=np.int64)
    label_of_root = np.full(n, -1, dtype=np.int64)
    count = 0
    for a in range(n):
        r = a
        while parent[r] != r:
            r = parent[r]
        if label_of_root[r] < 0:
            label_of_root[r] = count
            count += 1
        labels[a] = label_of_root[r]
    return labels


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


def octomap_ray_keys(
    origin32: NDArray[np.float32],
    ends32: NDArray[np.float32],
    res: float,
    key_min: IntArray,
    shape: tuple[int, int, int],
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
