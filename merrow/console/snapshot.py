"""What the mission sends to the operator console: one :class:`ConsoleSnapshot` per update.

Everything here is NED (x north, y east, z down) with FRD bodies, in metres and radians;
the snapshot is validated once when built, so the render thread can trust it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from merrow.frames import FloatArray
from merrow.planner.operators import MissionStatus, PresentedSuggestion

if TYPE_CHECKING:
    import trimesh


@dataclass(frozen=True)
class VehicleView:
    """What the console shows of one vehicle (all NED, metres and radians).

    Attributes:
        name: Vehicle name; also the key of its :class:`QueueOperator`.
        estimated_pose: Estimated ``eta = [x, y, z, roll, pitch, yaw]`` (6,).
        true_pose: True ``eta`` (6,) in simulation, else None.
        trail: Past positions (K, 3), decimated by the mission.
        planned_path: Planned waypoints (P, 4) ``[x, y, z, yaw]``, or None.
        trajectory: Sampled reference positions (S, 3), or None.
        status: Mission status (mode, countdown to autonomy, active goal).
        suggestions: The suggestions presented to the operator.
        suggestion_breakdowns: Suggestion id -> utility term name -> value.
        selected_rays: Starts (R, 3) and ends (R, 3) of the simulated sensor rays of the
            suggestion the mission highlights, or None.
        sampling_box: Min and max corners (3,) of the local sampling box, or None.
        current_ned: Estimated water current (3,) in m/s.
        last_rejection: Reason the motion layer gave for the last refused operator goal.
        behaviour_tree: The mission tree's nodes, depth first: (depth, name, status,
            feedback message), as ``merrow.planner.behaviour.status_lines`` gives them.
    """

    name: str
    estimated_pose: FloatArray
    true_pose: FloatArray | None = None
    trail: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    planned_path: FloatArray | None = None
    trajectory: FloatArray | None = None
    status: MissionStatus = field(default_factory=lambda: MissionStatus(0.0, "shared", None, None))
    suggestions: tuple[PresentedSuggestion, ...] = ()
    suggestion_breakdowns: dict[str, dict[str, float]] = field(default_factory=dict)
    selected_rays: tuple[FloatArray, FloatArray] | None = None
    sampling_box: tuple[FloatArray, FloatArray] | None = None
    current_ned: FloatArray = field(default_factory=lambda: np.zeros(3))
    last_rejection: str | None = None
    behaviour_tree: tuple[tuple[int, str, str, str], ...] = ()

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("VehicleView.name must be a non-empty string")
        object.__setattr__(self, "estimated_pose", _array(self.estimated_pose, (6,), "estimated_pose"))
        if self.true_pose is not None:
            object.__setattr__(self, "true_pose", _array(self.true_pose, (6,), "true_pose"))
        object.__setattr__(self, "trail", _array(self.trail, (-1, 3), "trail"))
        if self.planned_path is not None:
            object.__setattr__(self, "planned_path", _array(self.planned_path, (-1, 4), "planned_path"))
        if self.trajectory is not None:
            object.__setattr__(self, "trajectory", _array(self.trajectory, (-1, 3), "trajectory"))
        if self.selected_rays is not None:
            starts = _array(self.selected_rays[0], (-1, 3), "selected_rays starts")
            ends = _array(self.selected_rays[1], starts.shape, "selected_rays ends")
            object.__setattr__(self, "selected_rays", (starts, ends))
        if self.sampling_box is not None:
            low = _array(self.sampling_box[0], (3,), "sampling_box min")
            high = _array(self.sampling_box[1], (3,), "sampling_box max")
            if np.any(high < low):
                raise ValueError(f"sampling_box: max corner {high} below min corner {low}")
            object.__setattr__(self, "sampling_box", (low, high))
        object.__setattr__(self, "current_ned", _array(self.current_ned, (3,), "current_ned"))
        object.__setattr__(self, "suggestions", tuple(self.suggestions))
        object.__setattr__(self, "behaviour_tree", tuple(tuple(node) for node in self.behaviour_tree))


@dataclass(frozen=True)
class ConsoleSnapshot:
    """One console update published by the mission (NED).

    Attributes:
        t: Mission time (s).
        occupied: Occupied voxel centres (N, 3).
        frontier: Frontier voxel centres (M, 3).
        resolution: Voxel size (m).
        vehicles: One view per vehicle.
        structure_mesh: The structure (NED vertices), drawn once: later snapshots may
            pass the same object or None.
        frontier_owner: For a fleet that divides its work, the index in ``vehicles`` of
            the vehicle whose share each frontier voxel is in (M,); None otherwise.
    """

    t: float
    occupied: FloatArray
    frontier: FloatArray
    resolution: float
    vehicles: tuple[VehicleView, ...]
    structure_mesh: trimesh.Trimesh | None = None
    frontier_owner: NDArray[np.intp] | None = None

    def __post_init__(self) -> None:
        if not np.isfinite(self.t):
            raise ValueError(f"ConsoleSnapshot.t: expected a finite mission time in s, got {self.t}")
        if not (np.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"ConsoleSnapshot.resolution: expected a voxel size > 0 m, got {self.resolution}")
        object.__setattr__(self, "occupied", _array(self.occupied, (-1, 3), "occupied"))
        object.__setattr__(self, "frontier", _array(self.frontier, (-1, 3), "frontier"))
        vehicles = tuple(self.vehicles)
        names = [v.name for v in vehicles]
        if len(set(names)) != len(names):
            raise ValueError(f"ConsoleSnapshot.vehicles: vehicle names must be unique, got {names}")
        object.__setattr__(self, "vehicles", vehicles)
        if self.frontier_owner is not None:
            owner = np.asarray(self.frontier_owner)
            indices = np.issubdtype(owner.dtype, np.integer) and (
                len(owner) == 0 or 0 <= owner.min() <= owner.max() < len(vehicles)
            )
            if owner.shape != (len(self.frontier),) or not indices:
                raise ValueError(
                    f"ConsoleSnapshot.frontier_owner: expected one vehicle index in [0, {len(vehicles)}) per frontier "
                    f"voxel ({len(self.frontier)}), got shape {owner.shape}"
                )
            object.__setattr__(self, "frontier_owner", owner.astype(np.intp))


def _array(value: ArrayLike, shape: tuple[int, ...], what: str) -> FloatArray:
    array = np.asarray(value, dtype=float)
    if array.size == 0 and len(shape) == 2:
        array = array.reshape(0, shape[1])
    if array.ndim != len(shape) or any(s not in (-1, a) for s, a in zip(shape, array.shape, strict=True)):
        raise ValueError(f"{what}: expected shape {tuple('N' if s == -1 else s for s in shape)}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what}: expected finite values")
    return array
