"""Corrupt map files: each is one clear MapFileError, read without reading more than the header allows."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from merrow.mapping.occupancy import MapSettings, OccupancyMap
from merrow.mapping.octomap_io import MapFileError, read_octree

RES = 0.2
CLAMPING = (math.log(0.1192 / 0.8808), math.log(0.971 / 0.029))


def _small_map() -> OccupancyMap:
    occupancy = OccupancyMap(MapSettings(resolution=RES, bounds_min=(-4.0, -4.0, 0.0), bounds_max=(4.0, 4.0, 8.0)))
    rng = np.random.default_rng(0)
    occupancy.insert_point_cloud(rng.uniform([1.0, -2.0, 2.0], [3.0, 2.0, 6.0], (300, 3)), [-3.0, 0.0, 4.0])
    return occupancy


@pytest.fixture(scope="module")
def blobs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    folder = tmp_path_factory.mktemp("maps")
    occupancy = _small_map()
    out = {}
    for suffix in (".bt", ".ot"):
        occupancy.save(folder / f"small{suffix}")
        out[suffix] = (folder / f"small{suffix}").read_bytes()
    return out


def _data_at(blob: bytes) -> int:
    return blob.find(b"\ndata\n") + 6


def _header(blob: bytes, key: bytes, value: bytes) -> bytes:
    return re.sub(rb"\n" + key + rb" [^\n]*\n", b"\n" + key + b" " + value + b"\n", blob, count=1)


def _flip_value(blob: bytes, node: int, value: float) -> bytes:
    at = _data_at(blob) + 5 * node
    return blob[:at] + np.float32(value).tobytes() + blob[at + 4 :]


def _sign_flipped_leaf(blob: bytes) -> bytes:
    """The largest-valued leaf's sign flipped: a value in range that only the inner nodes betray."""
    at = _data_at(blob)
    nodes = np.frombuffer(blob[at:], dtype=np.uint8).reshape(-1, 5)
    values = nodes[:, :4].copy().view("<f4").reshape(-1)
    leaves = np.flatnonzero(nodes[:, 4] == 0)
    node = int(leaves[np.argmax(values[leaves])])
    return _flip_value(blob, node, -float(values[node]))


CASES = [
    (".bt", "trailing garbage", lambda b: b + b"\x00\x01garbage", "trailing data"),
    (".bt", "a copy of the data appended", lambda b: b + b[_data_at(b) :], "trailing data"),
    (".ot", "trailing garbage", lambda b: b + b"\x07" * 11, "trailing data"),
    (".bt", "cut off", lambda b: b[: len(b) - 40], "cut off|corrupt"),
    (".ot", "cut off", lambda b: b[: len(b) - 10], "corrupt"),
    (".bt", "res nan", lambda b: _header(b, b"res", b"nan"), "res: expected a finite resolution > 0"),
    (".ot", "res inf", lambda b: _header(b, b"res", b"inf"), "res: expected a finite resolution > 0"),
    (".bt", "res negative", lambda b: _header(b, b"res", b"-0.2"), "res: expected a finite resolution > 0"),
    (".bt", "res text", lambda b: _header(b, b"res", b"fine"), "res: expected a finite resolution > 0"),
    (".bt", "size too large", lambda b: _header(b, b"size", b"1000000000000"), "corrupt"),
    (".ot", "size too large", lambda b: _header(b, b"size", b"1000000000000"), "corrupt"),
    (
        ".bt",
        "size one less",
        lambda b: _header(b, b"size", str(int(re.search(rb"size (\d+)", b).group(1)) - 1).encode()),
        "trailing data|header size",
    ),
    (".bt", "size negative", lambda b: _header(b, b"size", b"-5"), "size: expected the number of nodes"),
    (".ot", "a nan log-odds", lambda b: _flip_value(b, 3, float("nan")), "log-odds nan"),
    (".ot", "a log-odds beyond the clamping", lambda b: _flip_value(b, 5, 40.0), "outside the clamping range"),
    (".ot", "a leaf's sign flipped", _sign_flipped_leaf, "inner node"),
    (".bt", "not an octree", lambda b: b.replace(b"id OcTree", b"id ColorOcTree"), "not an OcTree"),
    (".bt", "no data line", lambda b: b[: _data_at(b) - 6], "header incomplete"),
]


@pytest.mark.parametrize(
    ("suffix", "change", "message"), [(c[0], c[2], c[3]) for c in CASES], ids=[f"{c[0]} {c[1]}" for c in CASES]
)
def test_corrupt_map_file_is_a_clear_map_file_error(
    tmp_path: Path, blobs: dict[str, bytes], suffix: str, change, message: str
) -> None:
    path = tmp_path / f"map{suffix}"
    path.write_bytes(change(blobs[suffix]))
    with pytest.raises(MapFileError, match=message):
        read_octree(path, RES, CLAMPING)


@pytest.mark.parametrize("suffix", [".bt", ".ot"])
def test_the_small_real_map_reads_back(tmp_path: Path, blobs: dict[str, bytes], suffix: str) -> None:
    path = tmp_path / f"map{suffix}"
    path.write_bytes(blobs[suffix])
    assert read_octree(path, RES, CLAMPING).size() == int(re.search(rb"size (\d+)", blobs[suffix]).group(1))


def test_a_device_is_refused_without_reading_it() -> None:
    with pytest.raises(MapFileError, match="not a regular file"):
        read_octree("/dev/zero", RES)


def test_a_huge_file_is_read_only_up_to_its_declared_size(tmp_path: Path, blobs: dict[str, bytes]) -> None:
    path = tmp_path / "huge.bt"
    with path.open("wb") as handle:
        handle.write(blobs[".bt"])
        handle.truncate(len(blobs[".bt"]) + 8 * 1024**3)  # sparse: 8 GiB of zeros after the map
    with pytest.raises(MapFileError, match="trailing data"):
        read_octree(path, RES)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    suffix=st.sampled_from([".bt", ".ot"]),
    flips=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 7)), min_size=1, max_size=6),
    cut=st.none() | st.floats(0, 1),
)
def test_random_byte_mutations_give_a_map_or_a_map_file_error(
    tmp_path: Path, blobs: dict[str, bytes], suffix: str, flips: list[tuple[float, int]], cut: float | None
) -> None:
    blob = bytearray(blobs[suffix])
    for where, bit in flips:
        blob[int(where * len(blob))] ^= 1 << bit
    if cut is not None:
        blob = blob[: int(cut * len(blob))]
    path = tmp_path / f"fuzz{suffix}"
    path.write_bytes(bytes(blob))
    try:
        read_octree(path, RES, CLAMPING)
    except MapFileError as exc:
        assert "\n" not in str(exc)
