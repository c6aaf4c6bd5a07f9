"""Vehicle contact and clearance: a box against the scene's meshes, with coal.

Contact is a box-versus-mesh collision query with coal on each mesh's bounding-volume
hierarchy, behind a broad phase that proves most checks clear without coal: bounding
boxes, and the distance at which the box was last found clear of a mesh (it stays
clear while no point of it has moved that far). The same distances give
:meth:`ContactChecker.vehicle_clearance`, the vehicle's distance to the nearest structure.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import coal
import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from merrow.frames import FloatArray, Pose
from merrow.types import CollisionEvent

# Contact normals within acos(0.7) = 46 deg of a face normal count as along it.
_ALIGNED = 0.7
_BOX_CORNERS = np.array([[sx, sy, sz] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0) for sz in (-1.0, 1.0)])
# Slack (m) added to every "how far did the box move" bound, and coal's relative
# distance tolerance: a remembered clearance is shrunk by it before it is trusted.
_MOVED_SLACK = 1e-6
_DISTANCE_TOL = 1e-6


class ContactChecker:
    """Contact and clearance of a box (the vehicle) against a fixed list of meshes.

    The broad phase proves most checks clear without coal: bounding boxes, and the
    distance at which the box was last found clear of a mesh (it stays clear while no
    point of it has moved that far).
    """

    def __init__(
        self,
        names: Sequence[str],
        meshes: Sequence[trimesh.Trimesh],
        seabed_depth: float | None,
        inside: Callable[[ArrayLike], NDArray[np.int64]],
    ) -> None:
        """Build the collision models of ``meshes``.

        Args:
            names: One name per mesh, reported as what was hit; when ``seabed_depth``
                is given the last mesh is the seabed.
            meshes: The meshes (NED, m, outward normals).
            seabed_depth: Depth of the flat seabed (m), or None without a seabed.
            inside: Index of the closed mesh each of (N, 3) points lies inside (-1 for
                none), e.g. :meth:`merrow.sim.raycast.RayCaster.inside`.
        """
        self.names: list[str] = list(names)
        self._meshes: list[trimesh.Trimesh] = list(meshes)
        self.seabed_depth = seabed_depth
        self.inside = inside
        self._n_structures = len(self._meshes) - (0 if seabed_depth is None else 1)
        self._watertight = np.array([m.is_watertight for m in self._meshes])
        # coal objects must stay referenced while coal uses them: keep them all here.
        self._coal_models: list[coal.BVHModelOBBRSS] = [self._bvh(m) for m in self._meshes]
        self._coal_identity = coal.Transform3s()
        self._coal_boxes: dict[tuple[float, ...], tuple[coal.Box, FloatArray]] = {}
        self._collision_request = coal.CollisionRequest()
        self._collision_request.enable_contact = True
        self._collision_request.num_max_contacts = 16
        self._distance_request = coal.DistanceRequest()
        # Box size -> per mesh, the last (position, rotation, distance) at which the box was
        # proven clear of it: a proof for later poses that moved less (see vehicle_contact).
        self._clearances: dict[tuple[float, float, float], list[_Clear | None]] = {}
        self._aabbs = np.array([m.bounds for m in self._meshes])  # (M, 2, 3)
        self._aabb_lists: list[list[list[float]]] = self._aabbs.tolist()

    def forget(self) -> None:
        """Drop the remembered clearances (answers stay the same, only slower)."""
        self._clearances.clear()

    @staticmethod
    def _bvh(mesh: trimesh.Trimesh) -> coal.BVHModelOBBRSS:
        model = coal.BVHModelOBBRSS()
        model.beginModel(len(mesh.faces), len(mesh.vertices))
        model.addVertices(np.asarray(mesh.vertices, dtype=float))
        model.addTriangles(np.asarray(mesh.faces, dtype=np.int64))
        model.endModel()
        return model

    def vehicle_contact(self, t: float, pose: Pose, size: ArrayLike) -> CollisionEvent | None:
        """Contact of the vehicle's bounding box with the scene.

        Args:
            t: Time (s), copied into the event.
            pose: Vehicle pose (body FRD in NED); the box is centred on the body origin.
            size: Box ``[length, width, height]`` along the body axes (m).

        Returns:
            None when clear; otherwise the deepest contact: the name of what was hit
            and the penetration depth (m, > 0) of the box into that surface. The depth
            is measured per contacted triangle (coal's contact depth, see
            :meth:`_contact_depth` for the corrections that turn it into the depth
            into the solid behind the face). A box
            entirely inside a closed structure (or below the seabed) is reported too,
            with its distance to the surface plus its smallest half-size as penetration
            (a lower bound of how far it must move to get out).

        Broad phase: a mesh whose bounding box the box's world bounding box does not
        reach is skipped, and so is one the box was last found clear of, at distance
        ``d``, when no point of the box has moved ``d`` since (see
        :func:`_moved`). Both are proofs, so the answer is the exact check's.
        """
        extents, box, half = self._box(size)
        position = pose.position
        rotation = pose.rotation
        reach = np.abs(rotation) @ half  # half-extent of the box's world AABB
        # Plain floats from here on: a handful of meshes is faster in Python than in numpy.
        p, r, e = position.tolist(), rotation.ravel().tolist(), reach.tolist()
        lo = [p[0] - e[0], p[1] - e[1], p[2] - e[2]]
        hi = [p[0] + e[0], p[1] + e[1], p[2] + e[2]]
        clear_of = self._clear_of(extents)
        radius = math.sqrt(extents[0] ** 2 + extents[1] ** 2 + extents[2] ** 2) / 2.0
        unproven = [
            index
            for index, (mesh_lo, mesh_hi) in enumerate(self._aabb_lists)
            if mesh_lo[0] <= hi[0]
            and mesh_lo[1] <= hi[1]
            and mesh_lo[2] <= hi[2]
            and mesh_hi[0] >= lo[0]
            and mesh_hi[1] >= lo[1]
            and mesh_hi[2] >= lo[2]
            and not _still_clear(clear_of[index], p, r, radius)
        ]
        if not unproven and not (self.seabed_depth is not None and p[2] - e[2] > self.seabed_depth):
            return None  # every mesh is out of reach or proven clear, and the box is above the seabed
        transform = coal.Transform3s(rotation, position)
        best: tuple[float, int] | None = None
        for index in unproven:
            result = coal.CollisionResult()
            if coal.collide(
                self._coal_models[index], self._coal_identity, box, transform, self._collision_request, result
            ):
                depth = max(self._contact_depth(c, index, pose, rotation, half) for c in result.getContacts())
                if best is None or depth > best[0]:
                    best = (depth, index)
        if best is None:
            proven = np.ones(len(self.names), dtype=bool)
            proven[unproven] = False
            best = self._buried_box(pose, box, transform, half, reach, proven)
        if best is None:
            for index in unproven:  # clear of these now: remember how far
                self._remember_clearance(clear_of, index, box, transform, p, r)
            return None
        depth, index = best
        # Touching contacts can report a zero depth; the event promises > 0.
        return CollisionEvent(
            t=float(t), position=pose.position.copy(), penetration=max(float(depth), 1e-9), what=self.names[index]
        )

    def vehicle_clearance(self, pose: Pose, size: ArrayLike, limit: float = math.inf) -> float:
        """Distance from the vehicle's bounding box to the nearest structure (m).

        The seabed is not a structure here. The distance is coal's box-to-mesh
        distance; it is 0 when the box touches a structure or lies inside a closed one.

        Args:
            pose: Vehicle pose (body FRD in NED); the box is centred on the body origin.
            size: Box ``[length, width, height]`` along the body axes (m).
            limit: Structures provably at least this far away (from bounding boxes or
                an earlier distance, see :meth:`vehicle_contact`) are not measured, so
                a result ``>= limit`` only says "at least ``limit``". A running minimum
                passes itself here and pays for distance queries only near its record.

        Returns:
            The exact distance when it is below ``limit``, otherwise a value ``>= limit``
            (``inf`` for a scene without structures in reach of that test).
        """
        extents, box, half = self._box(size)
        position = pose.position
        rotation = pose.rotation
        reach = np.abs(rotation) @ half
        gap = np.maximum(
            np.maximum(self._aabbs[:, 0] - (position + reach), (position - reach) - self._aabbs[:, 1]), 0.0
        )
        lower = np.sqrt((gap * gap).sum(axis=1))  # box-AABB to mesh-AABB: a lower bound
        clear_of = self._clear_of(extents)
        radius = math.sqrt(extents[0] ** 2 + extents[1] ** 2 + extents[2] ** 2) / 2.0
        p, r = position.tolist(), rotation.ravel().tolist()
        transform: coal.Transform3s | None = None
        best = math.inf
        for index in range(self._n_structures):  # the seabed, when present, comes last
            bound = float(lower[index])
            record = clear_of[index]
            outside = False
            if record is not None:
                moved = _moved(record, p, r, radius)
                outside = moved < record.distance
                if outside:
                    bound = max(bound, record.distance - moved)
            if bound >= min(limit, best):
                best = min(best, bound)
                continue
            if transform is None:
                transform = coal.Transform3s(rotation, position)
            distance = self._distance(index, box, transform)
            if distance <= 0.0:
                return 0.0
            if (
                not outside
                and self._watertight[index]
                and np.all((self._aabbs[index, 0] <= position) & (position <= self._aabbs[index, 1]))
            ):
                if int(self.inside(position[None, :])[0]) == index:
                    return 0.0
            _remember(clear_of, index, p, r, distance)
            best = min(best, distance)
        return best

    def _box(self, size: ArrayLike) -> tuple[tuple[float, float, float], coal.Box, FloatArray]:
        """``(extents, coal box, half extents)`` of a box size, checked; one coal box per size."""
        extents = tuple(np.asarray(size, dtype=float).reshape(-1).tolist())
        known = self._coal_boxes.get(extents)
        if known is None:
            if len(extents) != 3 or not min(extents) > 0:
                raise ValueError(f"size: expected [length, width, height] > 0 (m), got {list(extents)}")
            known = self._coal_boxes[extents] = (coal.Box(*extents), 0.5 * np.asarray(extents))
        return extents, known[0], known[1]

    def _clear_of(self, extents: tuple[float, float, float]) -> list[_Clear | None]:
        """Per mesh, the last pose at which a box of this size was proven clear of it."""
        records = self._clearances.get(extents)
        if records is None:
            records = self._clearances[extents] = [None] * len(self.names)
        return records

    def _remember_clearance(
        self,
        records: list[_Clear | None],
        index: int,
        box: coal.Box,
        transform: coal.Transform3s,
        position: list[float],
        rotation: list[float],
    ) -> None:
        _remember(records, index, position, rotation, self._distance(index, box, transform))

    def _distance(self, index: int, box: coal.Box, transform: coal.Transform3s) -> float:
        """Distance (m) from mesh ``index`` to ``box`` at ``transform``; 0 when they touch."""
        return float(
            coal.distance(
                self._coal_models[index],
                self._coal_identity,
                box,
                transform,
                self._distance_request,
                coal.DistanceResult(),
            )
        )

    def _contact_depth(
        self, contact: coal.Contact, index: int, pose: Pose, rotation: FloatArray, half: FloatArray
    ) -> float:
        """Penetration (m) of the box into the surface behind one contact.

        coal treats a triangle as a zero-thickness sheet and reports the shortest way
        out of that sheet. Two cases then differ from the depth into the solid: once the
        box is more than halfway through, the way out is onward, through the sheet
        (the normal points into the solid: flip the depth to the side the box came
        from); and a sheet narrower than the box (a facet of a pile) is left sideways
        (the normal is tangential: use the depth of the deepest box corner that lies
        over the facet, below its plane).
        """
        depth = -float(contact.penetration_depth)
        normal = np.asarray(contact.normal, dtype=float)
        face_normal = self._meshes[index].face_normals[contact.b1]
        alignment = float(normal @ face_normal)
        if alignment < -_ALIGNED:
            depth = 2.0 * float(np.abs(rotation.T @ normal) @ half) - depth
        elif alignment < _ALIGNED:
            corners = pose.position + (_BOX_CORNERS * half) @ rotation.T
            triangle = self._meshes[index].triangles[contact.b1]
            below = (triangle[0] - corners) @ face_normal
            # Only corners over the triangle itself: beyond it the surface turns away.
            bary = trimesh.triangles.points_to_barycentric(
                np.repeat(triangle[None], len(corners), axis=0), corners + below[:, None] * face_normal
            )
            over = np.all(bary >= -1e-9, axis=1) & (below > 0)
            if over.any():
                depth = max(depth, float(below[over].max()))
        return depth

    def _buried_box(
        self,
        pose: Pose,
        box: coal.Box,
        transform: coal.Transform3s,
        half: FloatArray,
        reach: FloatArray,
        proven: NDArray[np.bool_],
    ) -> tuple[float, int] | None:
        """A box that touches no surface may still sit inside a solid or under the seabed.

        ``proven`` marks the meshes the box is already known to be outside of.
        """
        if self.seabed_depth is not None and pose.position[2] - reach[2] > self.seabed_depth:
            return float(pose.position[2] + reach[2] - self.seabed_depth), len(self.names) - 1
        containing = np.all((self._aabbs[:, 0] <= pose.position) & (self._aabbs[:, 1] >= pose.position), axis=1)
        if not np.any(containing & self._watertight & ~proven):
            return None
        index = int(self.inside(pose.position[None, :])[0])
        if index < 0:
            return None
        return max(self._distance(index, box, transform), 0.0) + float(half.min()), index


class _Clear(NamedTuple):
    """A box pose proven clear of one mesh: position (3), row-major rotation (9), distance (m)."""

    position: list[float]
    rotation: list[float]
    distance: float


def _moved(record: _Clear, position: list[float], rotation: list[float], radius: float) -> float:
    """Upper bound of how far any point of the box moved since ``record`` (m).

    A box point ``p + R b`` (``|b| <= radius``) moves at most ``|dp| + ||R - R0|| radius``,
    and the spectral norm ``||R - R0|| = 2 sin(theta / 2) = sqrt(3 - trace(R0^T R))``.
    """
    p0 = record.position
    dx, dy, dz = position[0] - p0[0], position[1] - p0[1], position[2] - p0[2]
    trace = sum(a * b for a, b in zip(record.rotation, rotation, strict=True))
    return math.sqrt(dx * dx + dy * dy + dz * dz) + math.sqrt(max(3.0 - trace, 0.0)) * radius + _MOVED_SLACK


def _still_clear(record: _Clear | None, position: list[float], rotation: list[float], radius: float) -> bool:
    """Whether the box is still provably clear of the mesh the record is about."""
    return record is not None and _moved(record, position, rotation, radius) < record.distance


def _remember(
    records: list[_Clear | None], index: int, position: list[float], rotation: list[float], distance: float
) -> None:
    # Shrunk by coal's tolerance, so a record never claims more room than there is.
    margin = distance - _DISTANCE_TOL * (1.0 + distance)
    records[index] = _Clear(list(position), list(rotation), margin) if margin > 0 else None
