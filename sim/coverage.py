"""Coverage ground truth: which part of the structure surface a camera has seen.

The surface is represented by area-weighted samples (:class:`SurfaceSamples`, made by
:meth:`merrow.sim.scene.Scene.surface_samples`). A sample counts as seen once a camera
pose had it inside the image, within range, facing the camera at less than the
maximum incidence angle and not hidden behind other geometry (one batched ray cast
from the camera to the candidate samples). The covered fraction is area-weighted.
This is the metric exploration is judged by ("complete visual coverage").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from merrow.frames import OPTICAL_TO_MOUNT, FloatArray, Pose
from merrow.sim.sensor_settings import DepthCameraSettings
from merrow.types import CameraIntrinsics

if TYPE_CHECKING:
    from merrow.sim.scene import Scene

# A sample is unoccluded when the first hit on the ray towards it lies no more than
# this much (m) in front of it: float32 ray casting and faceted neighbours need slack,
# thin occluders (0.3 m walls) must still block.
OCCLUSION_TOLERANCE = 0.03


@dataclass(frozen=True)
class SurfaceSamples:
    """Points spread over surfaces, each standing for a patch of area.

    Attributes:
        points: (N, 3) positions, NED (m).
        normals: (N, 3) outward unit normals, NED.
        area: (N,) area each sample stands for (m^2).
        structure: (N,) index of the surface each sample lies on (into
            ``Scene.names``), or None when unknown.
    """

    points: FloatArray
    normals: FloatArray
    area: FloatArray
    structure: NDArray[np.int64] | None = None

    def __post_init__(self) -> None:
        points = np.asarray(self.points, dtype=float).reshape(-1, 3)
        normals = np.asarray(self.normals, dtype=float).reshape(-1, 3)
        area = np.asarray(self.area, dtype=float).reshape(-1)
        if not len(points) == len(normals) == len(area):
            raise ValueError(
                f"expected as many points, normals and areas, got {len(points)}, {len(normals)} and {len(area)}"
            )
        if np.any(area < 0):
            raise ValueError("area: expected values >= 0")
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "normals", normals)
        object.__setattr__(self, "area", area)
        if self.structure is not None:
            structure = np.asarray(self.structure, dtype=np.int64).reshape(-1)
            if len(structure) != len(points):
                raise ValueError(f"structure: expected {len(points)} indices, got {len(structure)}")
            object.__setattr__(self, "structure", structure)

    def __len__(self) -> int:
        return len(self.points)

    @property
    def total_area(self) -> float:
        """Sum of the sample areas (m^2)."""
        return float(self.area.sum())

    def subset(self, mask: NDArray[np.bool_]) -> SurfaceSamples:
        """The samples where ``mask`` is True."""
        mask = np.asarray(mask, dtype=bool)
        structure = None if self.structure is None else self.structure[mask]
        return SurfaceSamples(self.points[mask], self.normals[mask], self.area[mask], structure)


@dataclass
class CoverageTracker:
    """Accumulates which samples a camera has seen over a run.

    Attributes:
        samples: The surface samples to cover (NED).
        scene: Scene used for occlusion ray casts.
        intrinsics: Pinhole model of the camera image.
        max_range: Largest depth along the optical axis that counts (m).
        max_incidence_deg: Largest angle between a sample's normal and the direction
            to the camera that counts (degrees).
        min_range: Smallest depth along the optical axis that counts (m).
        seen: (N,) True for samples seen so far.
        history: ``(t, fraction)`` after every :meth:`observe`.
    """

    samples: SurfaceSamples
    scene: Scene
    intrinsics: CameraIntrinsics
    max_range: float
    max_incidence_deg: float = 70.0
    min_range: float = 0.0
    seen: NDArray[np.bool_] = field(init=False)
    history: list[tuple[float, float]] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        if not self.max_range > self.min_range >= 0:
            raise ValueError(
                f"expected 0 <= min_range < max_range, got min_range={self.min_range} max_range={self.max_range}"
            )
        if not 0 < self.max_incidence_deg <= 90:
            raise ValueError(f"max_incidence_deg: expected a value in (0, 90], got {self.max_incidence_deg}")
        if len(self.samples) == 0:
            raise ValueError(
                "samples: expected at least one surface sample, got none (are the bounds around the structure?)"
            )
        self.seen = np.zeros(len(self.samples), dtype=bool)
        self._cos_incidence = math.cos(math.radians(self.max_incidence_deg))
        self._total_area = self.samples.total_area
        self._seen_area = 0.0

    @classmethod
    def for_camera(
        cls, samples: SurfaceSamples, scene: Scene, camera: DepthCameraSettings, max_incidence_deg: float = 70.0
    ) -> CoverageTracker:
        """A tracker with the image size, field of view and depth range of a depth camera.

        Args:
            samples: The surface samples to cover (NED).
            scene: Scene used for occlusion ray casts.
            camera: The depth camera whose views count.
            max_incidence_deg: Largest incidence angle that counts (degrees).
        """
        intrinsics = CameraIntrinsics.from_fov(camera.width, camera.height, math.radians(camera.horizontal_fov_deg))
        return cls(samples, scene, intrinsics, camera.max_range, max_incidence_deg, camera.min_range)

    @property
    def fraction(self) -> float:
        """Area-weighted fraction of the samples seen so far, in [0, 1]."""
        return self._seen_area / self._total_area if self._total_area > 0 else 0.0

    def visible(self, camera_pose: Pose, candidates: NDArray[np.int64] | None = None) -> NDArray[np.int64]:
        """Indices of the samples visible from one camera pose.

        Args:
            camera_pose: Camera mount pose in NED; its x axis is the viewing direction
                (see :data:`merrow.frames.OPTICAL_TO_MOUNT`).
            candidates: Sample indices to test; None tests all.

        Returns:
            The indices (a subset of ``candidates``) seen from this pose.
        """
        index = np.arange(len(self.samples)) if candidates is None else np.asarray(candidates, dtype=np.int64)
        if len(index) == 0:
            return index
        k = self.intrinsics
        centre = camera_pose.position
        world_to_optical = (camera_pose.rotation @ OPTICAL_TO_MOUNT).T
        p = self.samples.points[index]
        offset = p - centre
        optical = offset @ world_to_optical.T
        z = optical[:, 2]
        ok = (z > max(self.min_range, 1e-9)) & (z <= self.max_range)
        u = k.fx * optical[:, 0] / np.where(ok, z, 1.0) + k.cx
        v = k.fy * optical[:, 1] / np.where(ok, z, 1.0) + k.cy
        ok &= (u >= -0.5) & (u <= k.width - 0.5) & (v >= -0.5) & (v <= k.height - 0.5)
        distance = np.linalg.norm(offset, axis=1)
        facing = -np.einsum("ij,ij->i", self.samples.normals[index], offset) / np.maximum(distance, 1e-12)
        ok &= facing >= self._cos_incidence
        index, offset, distance = index[ok], offset[ok], distance[ok]
        if len(index) == 0:
            return index
        directions = offset / distance[:, None]
        limit = np.maximum(distance - OCCLUSION_TOLERANCE, 1e-6)
        hit = self.scene.raycast(np.broadcast_to(centre, offset.shape), directions, limit)
        return index[np.isnan(hit)]

    def observe(self, t: float, camera_pose: Pose) -> int:
        """Mark the samples seen from ``camera_pose`` at time ``t``.

        Args:
            t: Time (s), recorded in :attr:`history`.
            camera_pose: Camera mount pose in NED (x axis = viewing direction).

        Returns:
            How many samples were seen for the first time.
        """
        new = self.visible(camera_pose, np.flatnonzero(~self.seen))
        self.seen[new] = True
        self._seen_area += float(self.samples.area[new].sum())
        self.history.append((float(t), self.fraction))
        return int(len(new))
