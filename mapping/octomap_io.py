"""OctoMap files: ``.bt`` (binary, occupied/free only) and ``.ot`` (full probabilities).

Reading checks the header, the resolution and the declared node count before it reads
any data (so a device or a huge file is never read whole), then the data against
them: its length, trailing bytes, the tree structure and, for ``.ot``, the log-odds
values. A corrupt, foreign or cut-off file raises :class:`MapFileError` instead of
giving a wrong map;
:func:`fill_from_tree` copies an octree's leaves into a dense view.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import octomap
from numpy.typing import ArrayLike, NDArray

from merrow.mapping.dense_view import DenseView, VoxelState

__all__ = ["MapFileError", "fill_from_tree", "octomap_binary_data", "read_octree", "write_octree"]


class MapFileError(Exception):
    """A map file could not be read (corrupt, not an OctoMap file, other resolution)."""


def write_octree(tree: Any, path: str | os.PathLike[str]) -> None:
    """Write ``tree`` to ``path`` (``.bt`` or ``.ot``) atomically, without altering it."""
    target = Path(path)
    if target.suffix not in (".bt", ".ot"):
        raise ValueError(f"map file must end in .bt or .ot, got {str(target)!r}")
    full = tree.write()  # const in OctoMap; writeBinary would prune this tree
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


MAX_HEADER_BYTES = 4096
"""Longest OctoMap header read before the data (OctoMap writes about 120 bytes)."""
_BT_FIRST_LINE = b"# Octomap OcTree binary file"
_OT_FIRST_LINE = b"# Octomap OcTree file"
_OT_NODE_BYTES = 5  # per node: float32 log-odds, then one byte of child flags
_BT_NODE_BYTES = 2  # per inner node: eight 2-bit child codes
_LOGODDS_TOLERANCE = 1e-3


def _read_map_file(path: Path) -> tuple[bool, float, int, bytes]:
    """The file's kind (binary or not), resolution, node count and data, each checked.

    Only the header and at most the data its node count allows (plus one byte, to see
    trailing data) are read, so a device or a huge file is never read whole.
    """
    shown = str(path)
    try:
        if not path.is_file():
            raise MapFileError(
                f"cannot read map file {shown!r}: {'no such file' if not path.exists() else 'not a regular file'}"
            )
        with path.open("rb") as handle:
            head = handle.read(MAX_HEADER_BYTES)
            first = head.split(b"\n", 1)[0]
            if first not in (_BT_FIRST_LINE, _OT_FIRST_LINE):
                raise MapFileError(f"{shown!r} is not an OctoMap file (first line {first[:60]!r})")
            header, data_at = _parse_header(head)
            if data_at < 0 or "res" not in header or header.get("id") != "OcTree":
                raise MapFileError(f"{shown!r}: OctoMap header incomplete or not an OcTree (got {sorted(header)})")
            try:
                res = float(header["res"])
            except ValueError:
                res = math.nan
            if not (math.isfinite(res) and res > 0):
                raise MapFileError(f"{shown!r}: res: expected a finite resolution > 0 (m), got {header['res']!r}")
            text = header.get("size", "")
            if not text.isdigit():
                raise MapFileError(f"{shown!r}: size: expected the number of nodes (an integer >= 0), got {text!r}")
            size = int(text)
            binary = first == _BT_FIRST_LINE
            most = size * (_BT_NODE_BYTES if binary else _OT_NODE_BYTES)
            data = head[data_at:]
            # never more than the file holds: a declared size can be anything
            want = min(most + 1, os.fstat(handle.fileno()).st_size - data_at + 1) - len(data)
            if want > 0:
                data += handle.read(want)
    except OSError as exc:
        raise MapFileError(f"cannot read map file {shown!r}: {exc}") from exc
    if len(data) > most:
        raise MapFileError(
            f"{shown!r}: corrupt OctoMap data (trailing data after the {size} nodes the header declares)"
        )
    return binary, res, size, data


def _parse_header(head: bytes) -> tuple[dict[str, str], int]:
    """Header keys and the offset of the data (-1 when ``data`` is not found)."""
    header: dict[str, str] = {}
    at = 0
    for _ in range(64):
        end = head.find(b"\n", at)
        if end < 0:
            break
        line = head[at:end].decode("ascii", errors="replace").strip()
        at = end + 1
        if line.startswith("#") or not line:
            continue
        if line == "data":
            return header, at
        key, _, value = line.partition(" ")
        header[key] = value.strip()
    return header, -1


def _check_binary_data(shown: str, data: bytes, size: int) -> None:
    """Check the 2-bit child codes of a ``.bt`` stream (pre-order, one record per inner node).

    They must end exactly at the end of the data and give the declared node count.
    """
    if size == 0:
        if data:
            raise MapFileError(f"{shown!r}: corrupt OctoMap data ({len(data)} data bytes for an empty tree)")
        return
    records = np.frombuffer(data[: len(data) - len(data) % _BT_NODE_BYTES], dtype=np.uint8).reshape(-1, _BT_NODE_BYTES)
    codes = np.stack([(records >> shift) & 3 for shift in (0, 2, 4, 6)], axis=-1).reshape(len(records), -1)
    inner = (codes == 3).sum(axis=1)
    pending = 1 + np.cumsum(inner) - np.arange(1, len(records) + 1)  # inner nodes still to read
    done = np.flatnonzero(pending == 0)
    if len(done) == 0:
        raise MapFileError(f"{shown!r}: corrupt OctoMap data (the node stream is cut off: {len(data)} data bytes)")
    used = int(done[0]) + 1
    if used * _BT_NODE_BYTES != len(data):
        raise MapFileError(
            f"{shown!r}: corrupt OctoMap data (trailing data: the tree ends "
            f"after {used * _BT_NODE_BYTES} of {len(data)} data bytes)"
        )
    leaves = int(((codes[:used] == 1) | (codes[:used] == 2)).sum())
    if used + leaves != size:
        raise MapFileError(
            f"{shown!r}: corrupt OctoMap data (header size {size}, the data holds {used + leaves} nodes)"
        )


def _check_full_data(shown: str, data: bytes, size: int, logodds_range: tuple[float, float] | None) -> None:
    """Check a ``.ot`` stream: 5 bytes per node, pre-order.

    The log-odds must be finite and within the clamping range, and every inner node must
    hold the largest log-odds of its children (as OctoMap keeps it).
    """
    if len(data) != size * _OT_NODE_BYTES:
        raise MapFileError(
            f"{shown!r}: corrupt OctoMap data ({len(data)} data bytes, "
            f"expected {size * _OT_NODE_BYTES} for {size} nodes)"
        )
    if size == 0:
        return
    nodes = np.frombuffer(data, dtype=np.uint8).reshape(size, _OT_NODE_BYTES)
    values = nodes[:, :4].copy().view("<f4").reshape(size)
    counts = np.unpackbits(nodes[:, 4:5], axis=1).sum(axis=1)
    if not np.all(np.isfinite(values)):
        raise MapFileError(
            f"{shown!r}: corrupt OctoMap data (node {int(np.flatnonzero(~np.isfinite(values))[0])} "
            f"has log-odds {values[~np.isfinite(values)][0]})"
        )
    if logodds_range is not None:
        low, high = logodds_range[0] - _LOGODDS_TOLERANCE, logodds_range[1] + _LOGODDS_TOLERANCE
        outside = np.flatnonzero((values < low) | (values > high))
        if len(outside):
            raise MapFileError(
                f"{shown!r}: corrupt OctoMap data (node {int(outside[0])} has log-odds "
                f"{float(values[outside[0]]):.6g}, outside the clamping range "
                f"[{logodds_range[0]:.4g}, {logodds_range[1]:.4g}])"
            )
    if int(counts.sum()) != size - 1:
        raise MapFileError(
            f"{shown!r}: corrupt OctoMap data (header size {size}, the child flags name {int(counts.sum()) + 1} nodes)"
        )
    parents = _preorder_parents(counts.tolist())
    if parents is None:
        raise MapFileError(f"{shown!r}: corrupt OctoMap data (the child flags do not form one tree of {size} nodes)")
    largest = np.full(size, -np.inf, dtype=np.float32)
    np.maximum.at(largest, parents[1:], values[1:])
    inner = counts > 0
    wrong = np.flatnonzero(inner & (np.abs(values - largest) > _LOGODDS_TOLERANCE))
    if len(wrong):
        raise MapFileError(
            f"{shown!r}: corrupt OctoMap data (inner node {int(wrong[0])} has log-odds "
            f"{float(values[wrong[0]]):.6g}, its children at most {float(largest[wrong[0]]):.6g})"
        )


def _preorder_parents(counts: list[int]) -> NDArray[np.int64] | None:
    """Parent index of each node of a pre-order stream given each node's child count, or None if it is not one tree."""
    parents = np.zeros(len(counts), dtype=np.int64)
    stack = [[0, counts[0]]]
    for node in range(1, len(counts)):
        while stack and stack[-1][1] == 0:
            stack.pop()
        if not stack:
            return None
        stack[-1][1] -= 1
        parents[node] = stack[-1][0]
        stack.append([node, counts[node]])
    return parents if all(remaining == 0 for _, remaining in stack) else None


def read_octree(
    path: str | os.PathLike[str], resolution: float, logodds_range: tuple[float, float] | None = None
) -> Any:
    """The ``octomap.OcTree`` saved in ``path``, checked to have ``resolution`` (m).

    The header, the resolution and the declared node count are checked before any data
    is read, and the data must hold exactly the declared nodes (no trailing bytes).

    Args:
        path: A ``.bt`` or ``.ot`` file.
        resolution: The resolution the map must have (m).
        logodds_range: For ``.ot``: the clamping range ``(min, max)`` of log-odds every
            node must lie in (None checks only that they are finite).

    Raises:
        MapFileError: The file is missing, corrupt, not an OcTree, or of another resolution.
    """
    src = Path(path)
    shown = str(src)
    binary, res, size, data = _read_map_file(src)
    if abs(res - resolution) > 1e-9:
        raise MapFileError(f"{shown!r} has resolution {res} m, this map expects {resolution} m")
    if binary:
        _check_binary_data(shown, data, size)
    else:
        _check_full_data(shown, data, size, logodds_range)
    header = (_OT_FIRST_LINE + b"\nid OcTree\nsize %d\nres %r\ndata\n") % (size, res)
    try:
        tree = octomap.OcTree(res) if binary else octomap.OcTree.read(header + data)
        ok = tree.readBinary(shown) if binary else True
    except Exception as exc:  # the binding raises on malformed streams
        raise MapFileError(f"{shown!r}: cannot parse OctoMap data ({exc})") from exc
    if not ok or tree is None or tree.size() != size:
        got = None if tree is None else tree.size()
        raise MapFileError(f"{shown!r}: corrupt OctoMap data (header size {size}, read {got})")
    return tree


def fill_from_tree(tree: Any, view: DenseView, logodds: NDArray[np.float32]) -> None:
    """Copy the leaves of ``tree`` inside the view's bounds into ``view.state`` and ``logodds``."""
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
