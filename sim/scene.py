"""The simulated scene: structures and seabed as triangle meshes, ray casting and contact.

A :class:`Scene` holds one mesh per structure (NED, metres) plus an optional flat
seabed. Its rays are cast by a :class:`merrow.sim.raycast.RayCaster` (Embree, which
the depth camera and the coverage ground truth use), and vehicle contact and
clearance are answered by a :class:`merrow.sim.contact.ContactChecker` (coal behind
a broad phase); the scene's methods of the same names are the public face of both.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from merrow.frames import FloatArray, Pose
from merrow.sim.contact import ContactChecker
from merrow.sim.raycast import RayCaster
from merrow.sim.structures import seabed_mesh, structure_mesh
from merrow.types import Bounds, CollisionEvent

if TYPE_CHECKING:
    from merrow.sim.coverage import SurfaceSamples
    from merrow.sim.world import World

SEABED = "seabed"
# Offset (m) along a sample's normal for the "is it buried inside another solid" test,
# and the tolerance (m) for "lies on the seabed".
_BURIED_PROBE = 0.01
_SEABED_TOL = 1e-3


class Scene:
    """Structures and seabed of a scenario, in NED.

    Attributes:
        names: Structure names in scenario order (made unique with ``_2``, ``_3``
            suffixes), followed by ``"seabed"`` when the scene has a seabed.
        mesh: Every mesh of the scene combined (NED, m).
        seabed_depth: Depth of the flat seabed (m), or None without a seabed.
        uses_embree: True when rays are cast with Embree.
    """

    def __init__(
        self,
        structures: Mapping[str, trimesh.Trimesh],
        seabed_depth: float | None = None,
        seabed: trimesh.Trimesh | None = None,
        use_embree: bool = True,
    ) -> None:
        """Build a scene from meshes.

        Args:
            structures: Structure name -> mesh (NED, m, outward normals). Must not
                contain the reserved name ``"seabed"``.
            seabed_depth: Depth of the flat seabed (m); None for no seabed.
            seabed: The seabed mesh; required exactly when ``seabed_depth`` is given.
            use_embree: Cast rays with Embree when embreex is installed; False forces
                trimesh's slow ray tracer (for cross-checks).
        """
        if not structures:
            raise ValueError("a scene needs at least one structure, got none")
        if SEABED in structures:
            raise ValueError(f"structure name {SEABED!r} is reserved for the seabed")
        if (seabed is None) != (seabed_depth is None):
            raise ValueError("seabed and seabed_depth must be given together")
        self._structures: dict[str, trimesh.Trimesh] = {name: mesh.copy() for name, mesh in structures.items()}
        self._meshes: list[trimesh.Trimesh] = list(self._structures.values())
        self.names: list[str] = list(self._structures)
        self.seabed_depth: float | None = None if seabed_depth is None else float(seabed_depth)
        if seabed is not None:
            self._meshes.append(seabed)
            self.names.append(SEABED)
        self._rays = RayCaster(self._meshes, use_embree)
        self.mesh: trimesh.Trimesh = self._rays.mesh
        self.uses_embree = self._rays.uses_embree
        self._contact = ContactChecker(self.names, self._meshes, self.seabed_depth, self._rays.inside)

    @classmethod
    def from_scenario(cls, scenario: World) -> Scene:
        """Build the scene of a world (a scenario): every structure, plus the seabed when ``water.seabed``.

        The seabed covers the scenario bounds plus a 50 m margin.
        """
        structures: dict[str, trimesh.Trimesh] = {}
        for config in scenario.structures:
            name = config.name
            k = 2
            while name in structures or name == SEABED:
                name = f"{config.name}_{k}"
                k += 1
            structures[name] = structure_mesh(config)
        if scenario.water.seabed:
            return cls(structures, scenario.water.depth, seabed_mesh(scenario.water.depth, scenario.bounds))
        return cls(structures)

    def structure_meshes(self) -> dict[str, trimesh.Trimesh]:
        """Structure name -> mesh (NED, m), without the seabed; copies, free to modify."""
        return {name: mesh.copy() for name, mesh in self._structures.items()}

    def raycast(self, origins: ArrayLike, directions: ArrayLike, max_range: float | ArrayLike) -> FloatArray:
        """Distance to the first surface along each ray; see :meth:`merrow.sim.raycast.RayCaster.raycast`."""
        return self._rays.raycast(origins, directions, max_range)

    def raycast_ids(
        self, origins: ArrayLike, directions: ArrayLike, max_range: float | ArrayLike, with_ids: bool = True
    ) -> tuple[FloatArray, NDArray[np.int64]]:
        """Like :meth:`raycast`, also telling what was hit (an index into :attr:`names`, -1 for no hit)."""
        return self._rays.raycast_ids(origins, directions, max_range, with_ids)

    def raycast_from(self, origin: ArrayLike, directions: ArrayLike, max_range: float | ArrayLike) -> FloatArray:
        """Like :meth:`raycast` for rays that share one origin.

        See :meth:`merrow.sim.raycast.RayCaster.raycast_from`.
        """
        return self._rays.raycast_from(origin, directions, max_range)

    def inside(self, points: ArrayLike) -> NDArray[np.int64]:
        """Index into :attr:`names` of the closed structure each (N, 3) point lies inside, -1 for none."""
        return self._rays.inside(points)

    def vehicle_contact(self, t: float, pose: Pose, size: ArrayLike) -> CollisionEvent | None:
        """Contact of the vehicle's bounding box with the scene.

        See :meth:`merrow.sim.contact.ContactChecker.vehicle_contact`.
        """
        return self._contact.vehicle_contact(t, pose, size)

    def vehicle_clearance(self, pose: Pose, size: ArrayLike, limit: float = math.inf) -> float:
        """Distance from the vehicle's bounding box to the nearest structure (m), the seabed excluded.

        See :meth:`merrow.sim.contact.ContactChecker.vehicle_clearance`.
        """
        return self._contact.vehicle_clearance(pose, size, limit)

    def forget_clearances(self) -> None:
        """Drop the remembered clearances of the contact broad phase (answers stay the same)."""
        self._contact.forget()

    def surface_samples(
        self, spacing: float, bounds: Bounds | None = None, seed: int = 0, include_seabed: bool = False
    ) -> SurfaceSamples:
        """Random points spread over the surfaces, about one per ``spacing^2`` m^2.

        Each face receives ``floor(area / spacing^2 + U)`` uniform points (``U`` uniform
        in [0, 1)), so every sample stands for ``spacing^2`` m^2 in expectation. Points
        that cannot be seen from the water are dropped: above the water surface
        (z < 0), below the seabed or on it facing down (a foundation's underside), and
        buried inside another closed solid; so are points outside ``bounds``.

        Args:
            spacing: Mean distance between samples (m), > 0.
            bounds: Keep only points inside this NED box; None keeps all.
            seed: Seed of the sampling.
            include_seabed: Also sample the seabed.

        Returns:
            The samples, with the index of their surface in :attr:`names`.
        """
        from merrow.sim.coverage import SurfaceSamples

        if not spacing > 0:
            raise ValueError(f"spacing: expected a value > 0 (m), got {spacing}")
        rng = np.random.default_rng(seed)
        cell = spacing * spacing
        points, normals, owners = [], [], []
        for index, (name, mesh) in enumerate(zip(self.names, self._meshes, strict=True)):
            if name == SEABED and not include_seabed:
                continue
            p, n = _sample_mesh(mesh, cell, rng, bounds)
            points.append(p)
            normals.append(n)
            owners.append(np.full(len(p), index, dtype=np.int64))
        p, n, owner = np.vstack(points), np.vstack(normals), np.concatenate(owners)
        keep = p[:, 2] >= 0.0
        if bounds is not None:
            keep &= np.all((p >= np.asarray(bounds.min)) & (p <= np.asarray(bounds.max)), axis=1)
        if self.seabed_depth is not None:
            not_seabed = owner != len(self.names) - 1
            keep &= ~(not_seabed & (p[:, 2] > self.seabed_depth + _SEABED_TOL))
            keep &= ~(not_seabed & (p[:, 2] > self.seabed_depth - _SEABED_TOL) & (n[:, 2] > 0.5))
        p, n, owner = p[keep], n[keep], owner[keep]
        buried = self.inside(p + _BURIED_PROBE * n) >= 0
        p, n, owner = p[~buried], n[~buried], owner[~buried]
        return SurfaceSamples(points=p, normals=n, area=np.full(len(p), cell), structure=owner)


def _sample_mesh(
    mesh: trimesh.Trimesh, cell: float, rng: np.random.Generator, bounds: Bounds | None
) -> tuple[FloatArray, FloatArray]:
    """Stratified area-weighted samples of one mesh: (points, face normals)."""
    triangles = np.asarray(mesh.triangles)
    areas = np.asarray(mesh.area_faces)
    normals = np.asarray(mesh.face_normals)
    if bounds is not None:  # skip faces entirely outside the bounds (the seabed is large)
        lo, hi = triangles.min(axis=1), triangles.max(axis=1)
        touching = np.all((hi >= np.asarray(bounds.min)) & (lo <= np.asarray(bounds.max)), axis=1)
    else:
        touching = np.ones(len(areas), dtype=bool)
    expected = np.where(touching, areas / cell, 0.0)
    counts = np.floor(expected + rng.random(len(expected))).astype(np.int64)
    counts[~touching] = 0
    face = np.repeat(np.arange(len(areas)), counts)
    r1, r2 = rng.random(len(face)), rng.random(len(face))
    flip = r1 + r2 > 1.0  # fold the unit square onto the triangle
    r1[flip], r2[flip] = 1.0 - r1[flip], 1.0 - r2[flip]
    tri = triangles[face]
    points = tri[:, 0] + r1[:, None] * (tri[:, 1] - tri[:, 0]) + r2[:, None] * (tri[:, 2] - tri[:, 0])
    return points, normals[face]
