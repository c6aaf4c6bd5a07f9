"""Memory estimates of a launch config, checked before anything is allocated.

A camera of 20,000 x 20,000 pixels, 100,000 x 100,000 sensor rays or a 0.1 mm map
resolution validate as numbers but would fail at run time with ``MemoryError`` (or
take the machine down first). The schema estimates what each would allocate and
rejects a config whose estimate exceeds the memory budget, naming the estimate.
The estimates are lower bounds of the largest arrays each part keeps, not a full
account of a run's memory.
"""

from __future__ import annotations

import math
import os

__all__ = [
    "CAMERA_BUFFERS",
    "CAMERA_BYTES_PER_PIXEL",
    "MAP_BYTES_PER_VOXEL",
    "MEMORY_BUDGET_BYTES",
    "MEMORY_BUDGET_ENV",
    "SENSOR_BYTES_PER_RAY",
    "camera_bytes",
    "check_memory",
    "map_voxels",
    "memory_budget",
    "sensor_rays",
]

MEMORY_BUDGET_BYTES = 2 * 1024**3
"""Default memory budget (bytes) of any single estimate: 2 GiB. Override it with the
environment variable :data:`MEMORY_BUDGET_ENV` (in MiB)."""
MEMORY_BUDGET_ENV = "MERROW_MEMORY_BUDGET_MB"
"""Environment variable holding the memory budget in MiB (e.g. ``8192`` for 8 GiB)."""

CAMERA_BYTES_PER_PIXEL = 100
"""Bytes a depth-camera pixel costs per frame: its ray direction in the mount frame
twice (float64 x 3 each), the world direction (float32 x 3), the depth (float64) and
the ray caster's hit (location and index, about 32 bytes)."""
CAMERA_BUFFERS = 2
"""Frames held at once: the one being rendered and the one being fused into the map."""
SENSOR_BYTES_PER_RAY = 128
"""Bytes one ray of the autonomy's simulated sensor costs in a batch: origin and
direction (float64 x 3 each), range and distance, hit index (int64 x 3), linear
index, steps and group (int64) and three flags, rounded up."""
MAP_BYTES_PER_VOXEL = 12
"""Bytes per voxel of the dense views over the bounds (see
:class:`merrow.mapping.dense_view.DenseView`): state (int8), frontier flag (bool),
occupancy log-odds (float32), seen-count stamp (int32), the engine's examined flag
(uint8) and the collision world's occupancy mask (bool)."""


def memory_budget() -> int:
    """The memory budget in bytes: :data:`MEMORY_BUDGET_ENV` (MiB) if set, else :data:`MEMORY_BUDGET_BYTES`.

    Raises:
        ValueError: for a variable that is not a positive finite number.
    """
    text = os.environ.get(MEMORY_BUDGET_ENV)
    if text is None or not text.strip():
        return MEMORY_BUDGET_BYTES
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{MEMORY_BUDGET_ENV}: expected a memory budget in MiB > 0, got {text!r}")
    return int(value * 1024**2)


def human_bytes(n: float) -> str:
    """``n`` bytes in binary units, e.g. ``2 GiB`` or ``9.1 PiB``."""
    if not math.isfinite(n):
        return "unbounded"
    units = ["bytes", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"]
    index = 0
    while n >= 1024 and index < len(units) - 1:
        n /= 1024
        index += 1
    return f"{n:.3g} {units[index]}"


def check_memory(key: str, what: str, estimate: float) -> None:
    """Reject an estimate above the memory budget.

    Args:
        key: The key the estimate is about (the message starts with it).
        what: What needs the memory, e.g. ``0.0001 m over the bounds needs about 3.2e15 voxels``.
        estimate: Bytes.

    Raises:
        ValueError: ``key: what (size), more than the memory budget of ...``.
    """
    budget = memory_budget()
    if not estimate <= budget:
        raise ValueError(
            f"{key}: {what} ({human_bytes(estimate)}), more than the memory budget "
            f"of {human_bytes(budget)} (set {MEMORY_BUDGET_ENV} to change it)"
        )


def camera_bytes(width: int, height: int) -> float:
    """Estimated bytes of the depth camera's frame buffers."""
    return float(width) * float(height) * CAMERA_BYTES_PER_PIXEL * CAMERA_BUFFERS


def sensor_rays(columns: int, rows: int, candidates: int) -> float:
    """Rays cast in one batch by the autonomy's simulated sensor."""
    return float(columns) * float(rows) * float(max(candidates, 1))


def map_voxels(low: tuple[float, float, float], high: tuple[float, float, float], resolution: float) -> float:
    """Voxels of a dense view over the box ``low``..``high`` at ``resolution`` (m), as a float.

    The count may not fit an int64.
    """
    count = 1.0
    for a, b in zip(low, high, strict=True):
        cells = (b - a) / resolution
        count *= (math.ceil(cells) if math.isfinite(cells) else math.inf) + 1.0
    return count
