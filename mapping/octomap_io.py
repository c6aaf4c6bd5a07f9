"""OctoMap files: ``.bt`` (binary, occupied/free only) and ``.ot`` (full probabilities).

Reading checks the header, the resolution and the data length, so a corrupt, foreign
or cut-off file raises :class:`MapFileError` instead of giving a wrong map;
:func:`fill_from_tree` copies an octree's leaves into a dense view.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import octomap
from numpy.typing import NDArray

from merrow.mapping.dense_view import DenseView, VoxelState

__all__ = ["MapFileError", "fill_from_tree", "read_octree", "write_octree"]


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


def read_octree(path: str | os.PathLike[str], resolution: float) -> Any:
    """The ``octomap.OcTree`` saved in ``path``, checked to have ``resolution`` (m).

    Raises:
        MapFileError: The file is missing, corrupt, not an OcTree, or of another resolution.
    """
    src = Path(path)
    blob, header = _read_header(src)
    try:
        res = float(header["res"])
        size = int(header.get("size", "-1"))
    except ValueError as exc:
        raise MapFileError(f"{str(src)!r}: bad header value ({exc})") from exc
    if abs(res - resolution) > 1e-9:
        raise MapFileError(f"{str(src)!r} has resolution {res} m, this map expects {resolution} m")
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
