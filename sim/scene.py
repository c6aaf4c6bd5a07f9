"""The simulated scene: structures and seabed as triangle meshes, ray casting and contact.

A :class:`Scene` holds one mesh per structure (NED, metres) plus an optional flat
seabed. Rays are cast with Embree (embreex) directly, which is what the depth camera
and the coverage ground truth use; when embreex is not installed, trimesh's numpy
ray tracer is used instead (much slower, and it needs the rtree package). Vehicle
contact is a box-versus-mesh collision query with coal on each structure's
bounding-volume hierarchy, behind a broad phase that proves most checks clear without
coal: bounding boxes, and the distance at which the box was last found clear of a mesh
(it stays clear while no point of it has moved that far). The same distances give
:meth:`Scene.vehicle_clearance`, the vehicle's distance to the nearest structure.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, NamedTuple

import coal
import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from merrow.config import Bounds, ScenarioConfig
from merrow.frames import FloatArray, Pose
from merrow.sim.structures import seabed_mesh, structure_mesh
from merrow.types import CollisionEvent

try:  # embreex has wheels for the common platforms only
    from embreex import rtcore_scene as _embree_scene
    from embreex.mesh_construction import TriangleMesh as _EmbreeTriangleMesh
except ImportError:  # pragma: no cover - exercised only where embreex is missing
    _embree_scene = None
    _EmbreeTriangleMesh = None

if TYPE_CHECKING:
    from merrow.sim.coverage import SurfaceSamples

LOG = logging.getLogger(__name__)

SEABED = "seabed"
# Offset (m) along a sample's normal for the "is it buried inside another solid" test,
# and the tolerance (m) for "lies on the seabed".
_BURIED_PROBE = 0.01
_SEABED_TOL = 1e-3
# Contact normals within acos(0.7) = 46 deg of a face normal count as along it.
_ALIGNED = 0.7
_BOX_CORNERS = np.array([[sx, sy, sz] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0) for sz in (-1.0, 1.0)])
# Slack (m) added to every "how far did the box move" bound, and coal's relative
# distance tolerance: a remembered clearance is shrunk by it before it is trusted.
_MOVED_SLACK = 1e-6
_DISTANCE_TOL = 1e-6
_INSIDE_DIRECTIONS = [v / np.linalg.norm(v) for v in np.array([[0.5773, 0.6234, -0.5271], [-0.3127, 0.8711, 0.3786], [0.7919, -0.2417, 0.5607]])]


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
        self._watertight = np.array([m.is_watertight for m in self._meshes])
        self.mesh: trimesh.Trimesh = trimesh.util.concatenate(self._meshes)
        # Embree works in float32: shift coordinates to the scene's centre first.
        self._origin: FloatArray = 0.5 * (self.mesh.bounds[0] + self.mesh.bounds[1])
        self.uses_embree = use_embree and _embree_scene is not None
        self._face_owner = np.concatenate([np.full(len(m.faces), i) for i, m in enumerate(self._meshes)])
        self._embree: Any = None
        self._embree_meshes: list[Any] = []
        self._fallback: Any = None
        self._solids: Any = None
        self._solid_ids = np.flatnonzero(self._watertight)  # solids' geomID -> index into names
        if self.uses_embree:
            self._embree = _embree_scene.EmbreeScene()
            # A second scene of the closed meshes only answers "inside which solid";
            # the open seabed, often coplanar with a foundation's underside, would
            # otherwise hide the underside from those rays.
            self._solids = _embree_scene.EmbreeScene()
            for index, m in enumerate(self._meshes):  # geomID = index into self.names
                self._embree_meshes.append(self._embree_mesh(self._embree, m))
                if self._watertight[index]:
                    self._embree_meshes.append(self._embree_mesh(self._solids, m))
        else:
            try:  # trimesh's ray tracer needs rtree for its triangle tree
                import rtree  # noqa: F401
            except ImportError:
                raise ImportError("ray casting without embreex uses trimesh's ray tracer, which needs rtree: pip install embreex (or rtree)") from None
            if use_embree:
                LOG.warning("embreex is not installed: ray casting falls back to trimesh's slow ray tracer")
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

    @classmethod
    def from_scenario(cls, scenario: ScenarioConfig) -> Scene:
        """Build the scene of a scenario: every structure, plus the seabed when ``water.seabed``.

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

    def _embree_mesh(self, scene: Any, mesh: trimesh.Trimesh) -> Any:
        vertices = (np.asarray(mesh.vertices) - self._origin).astype(np.float32)
        return _EmbreeTriangleMesh(scene=scene, vertices=vertices, indices=np.asarray(mesh.faces).astype(np.int32))

    @staticmethod
    def _bvh(mesh: trimesh.Trimesh) -> coal.BVHModelOBBRSS:
        model = coal.BVHModelOBBRSS()
        model.beginModel(len(mesh.faces), len(mesh.vertices))
        model.addVertices(np.asarray(mesh.vertices, dtype=float))
        model.addTriangles(np.asarray(mesh.faces, dtype=np.int64))
        model.endModel()
        return model

    def structure_meshes(self) -> dict[str, trimesh.Trimesh]:
        """Structure name -> mesh (NED, m), without the seabed; copies, free to modify."""
        return {name: mesh.copy() for name, mesh in self._structures.items()}

    # ------------------------------------------------------------------ rays

    def raycast(self, origins: ArrayLike, directions: ArrayLike, max_range: float | ArrayLike) -> FloatArray:
        """Distance to the first surface along each ray.

        Args:
            origins: (N, 3) ray origins, NED (m).
            directions: (N, 3) unit ray directions, NED (not normalised here).
            max_range: Longest distance that counts (m), one value or one per ray.

        Returns:
            (N,) hit distance (m); ``nan`` where nothing is hit within ``max_range``.
        """
        distance, _ = self.raycast_ids(origins, directions, max_range, with_ids=False)
        return distance

    def raycast_ids(self, origins: ArrayLike, directions: ArrayLike, max_range: float | ArrayLike, with_ids: bool = True) -> tuple[FloatArray, NDArray[np.int64]]:
        """Like :meth:`raycast`, also telling what was hit.

        Args:
            origins: (N, 3) ray origins, NED (m).
            directions: (N, 3) unit ray directions, NED.
            max_range: Longest distance that counts (m), one value or one per ray.
            with_ids: When False the ids are not computed (all -1), which is faster.

        Returns:
            ``(distance, index)``: (N,) distances (``nan`` for no hit) and (N,) indices
            into :attr:`names` of the surface hit (-1 for no hit).
        """
        o, d, limit = self._check_rays(origins, directions, max_range)
        n = len(o)
        ids = np.full(n, -1, dtype=np.int64)
        if n == 0:
            return np.zeros(0), ids
        if self._embree is not None:
            o32 = (o - self._origin).astype(np.float32)
            d32 = d.astype(np.float32)
            far = limit.astype(np.float32)
            if with_ids:
                out = self._embree.run(o32, d32, dists=far.copy(), output=1)
                distance = out["tfar"].astype(float)
                hit = out["geomID"] >= 0
                ids[hit] = out["geomID"][hit]
            else:
                distance = self._embree.run(o32, d32, dists=far.copy(), query="DISTANCE").astype(float)
                hit = distance < far  # a miss returns the initial far value unchanged
            distance[~hit] = np.nan
            return distance, ids
        return self._fallback_cast(o, d, limit, ids)

    def raycast_from(self, origin: ArrayLike, directions: ArrayLike, max_range: float | ArrayLike) -> FloatArray:
        """Like :meth:`raycast` for rays that share one origin (a camera centre).

        Gives the same distances as :meth:`raycast` with the origin repeated, without
        building the (N, 3) origin array; Embree reads the directions as float32, so
        float32 directions (of any memory layout) are used as they are.

        Args:
            origin: (3,) common ray origin, NED (m).
            directions: (N, 3) unit ray directions, NED.
            max_range: Longest distance that counts (m), one value or one per ray.

        Returns:
            (N,) hit distance (m); ``nan`` where nothing is hit within ``max_range``.
        """
        o = np.asarray(origin, dtype=float)
        d = np.asarray(directions)
        if o.shape != (3,) or d.ndim != 2 or d.shape[1] != 3:
            raise ValueError(f"expected an origin of shape (3,) and directions of shape (N, 3), got {o.shape} and {d.shape}")
        n = len(d)
        limit = np.broadcast_to(np.asarray(max_range, dtype=float), (n,))
        if n == 0:
            return np.zeros(0)
        if not limit.min() > 0:
            raise ValueError(f"max_range: expected values > 0, got min {limit.min()}")
        if self._embree is None:
            distance, _ = self._fallback_cast(np.broadcast_to(o, d.shape), d.astype(float), limit, np.full(n, -1, dtype=np.int64))
            return distance
        o32 = np.broadcast_to((o - self._origin).astype(np.float32), (n, 3))
        d32 = d if d.dtype == np.float32 else d.astype(np.float32)
        far = limit.astype(np.float32)
        hit_distance = self._embree.run(o32, d32, dists=far.copy(), query="DISTANCE")  # fills and returns the copy
        distance = hit_distance.astype(float)
        distance[hit_distance >= far] = np.nan  # a miss returns the initial far value unchanged
        return distance

    def _fallback_cast(self, o: FloatArray, d: FloatArray, limit: FloatArray, ids: NDArray[np.int64]) -> tuple[FloatArray, NDArray[np.int64]]:
        if self._fallback is None:
            self._fallback = trimesh.ray.ray_triangle.RayMeshIntersector(self.mesh)
        distance = np.full(len(o), np.nan)
        locations, index_ray, index_tri = self._fallback.intersects_location(o, d, multiple_hits=True)
        if len(index_ray):
            t = np.einsum("ij,ij->i", locations - o[index_ray], d[index_ray])
            keep = (t >= 0) & (t < limit[index_ray])
            t, rays, tris = t[keep], index_ray[keep], index_tri[keep]
            order = np.lexsort((t, rays))
            t, rays, tris = t[order], rays[order], tris[order]
            first = np.ones(len(rays), dtype=bool)
            first[1:] = rays[1:] != rays[:-1]
            distance[rays[first]] = t[first]
            ids[rays[first]] = self._face_owner[tris[first]]
        return distance, ids

    @staticmethod
    def _check_rays(origins: ArrayLike, directions: ArrayLike, max_range: float | ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        o = np.asarray(origins, dtype=float)
        d = np.asarray(directions, dtype=float)
        if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
            raise ValueError(f"expected origins and directions of shape (N, 3), got {o.shape} and {d.shape}")
        limit = np.broadcast_to(np.asarray(max_range, dtype=float), (len(o),))
        if np.any(~(limit > 0)):
            raise ValueError(f"max_range: expected values > 0, got min {limit.min() if len(limit) else max_range}")
        return o, d, limit

    def inside(self, points: ArrayLike) -> NDArray[np.int64]:
        """Which closed structure (if any) each point lies inside.

        A ray is cast from each point; when the first surface it meets faces away
        from the point (its normal along the ray), the point is inside that closed mesh.

        Args:
            points: (N, 3) points, NED (m).

        Returns:
            (N,) index into :attr:`names` of the watertight mesh containing the point,
            -1 when outside every one.
        """
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        out = np.full(len(p), -1, dtype=np.int64)
        if len(p) == 0 or not self._watertight.any():
            return out
        # Three skewed directions and a majority vote: a single ray can graze an edge
        # or run along a face and report the wrong side.
        votes = np.zeros((len(p), len(self.names)), dtype=np.int64)
        rows = np.arange(len(p))
        for direction in _INSIDE_DIRECTIONS:
            geom, facing_away = self._first_hit_side(p, direction)
            hit = (geom >= 0) & facing_away
            np.add.at(votes, (rows[hit], geom[hit]), 1)
        best = votes.argmax(axis=1)
        inside = (votes[rows, best] >= 2) & self._watertight[best]
        out[inside] = best[inside]
        return out

    def _first_hit_side(self, p: FloatArray, direction: FloatArray) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """Index of the first mesh hit along ``direction`` (-1 none) and whether it faces away."""
        d = np.broadcast_to(direction, p.shape)
        if self._embree is not None:
            res = self._solids.run((p - self._origin).astype(np.float32), d.astype(np.float32), output=1)
            solid = res["geomID"].astype(np.int64)
            geom = np.where(solid >= 0, self._solid_ids[np.maximum(solid, 0)], -1)
            return geom, (res["Ng"].astype(float) @ direction) > 0
        if self._fallback is None:
            self._fallback = trimesh.ray.ray_triangle.RayMeshIntersector(self.mesh)
        geom = np.full(len(p), -1, dtype=np.int64)
        facing_away = np.zeros(len(p), dtype=bool)
        locations, index_ray, index_tri = self._fallback.intersects_location(p, d, multiple_hits=True)
        if len(index_ray):
            t = np.einsum("ij,ij->i", locations - p[index_ray], d[index_ray])
            order = np.lexsort((t, index_ray))
            rays, tris = index_ray[order], index_tri[order]
            first = np.ones(len(rays), dtype=bool)
            first[1:] = rays[1:] != rays[:-1]
            geom[rays[first]] = self._face_owner[tris[first]]
            facing_away[rays[first]] = self.mesh.face_normals[tris[first]] @ direction > 0
        return geom, facing_away

    # --------------------------------------------------------------- contact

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
            if mesh_lo[0] <= hi[0] and mesh_lo[1] <= hi[1] and mesh_lo[2] <= hi[2] and mesh_hi[0] >= lo[0] and mesh_hi[1] >= lo[1] and mesh_hi[2] >= lo[2]
            and not _still_clear(clear_of[index], p, r, radius)
        ]
        if not unproven and not (self.seabed_depth is not None and p[2] - e[2] > self.seabed_depth):
            return None  # every mesh is out of reach or proven clear, and the box is above the seabed
        transform = coal.Transform3s(rotation, position)
        best: tuple[float, int] | None = None
        for index in unproven:
            result = coal.CollisionResult()
            if coal.collide(self._coal_models[index], self._coal_identity, box, transform, self._collision_request, result):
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
        return CollisionEvent(t=float(t), position=pose.position.copy(), penetration=max(float(depth), 1e-9), what=self.names[index])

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
        gap = np.maximum(np.maximum(self._aabbs[:, 0] - (position + reach), (position - reach) - self._aabbs[:, 1]), 0.0)
        lower = np.sqrt((gap * gap).sum(axis=1))  # box-AABB to mesh-AABB: a lower bound
        clear_of = self._clear_of(extents)
        radius = math.sqrt(extents[0] ** 2 + extents[1] ** 2 + extents[2] ** 2) / 2.0
        p, r = position.tolist(), rotation.ravel().tolist()
        transform: coal.Transform3s | None = None
        best = math.inf
        for index in range(len(self._structures)):  # the seabed, when present, comes last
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
            distance = float(coal.distance(self._coal_models[index], self._coal_identity, box, transform, self._distance_request, coal.DistanceResult()))
            if distance <= 0.0:
                return 0.0
            if not outside and self._watertight[index] and np.all((self._aabbs[index, 0] <= position) & (position <= self._aabbs[index, 1])):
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
        return extents, known[0], known[1]  # type: ignore[return-value]

    def _clear_of(self, extents: tuple[float, float, float]) -> list[_Clear | None]:
        """Per mesh, the last pose at which a box of this size was proven clear of it."""
        records = self._clearances.get(extents)
        if records is None:
            records = self._clearances[extents] = [None] * len(self.names)
        return records

    def _remember_clearance(self, records: list[_Clear | None], index: int, box: coal.Box, transform: coal.Transform3s, position: list[float], rotation: list[float]) -> None:
        distance = float(coal.distance(self._coal_models[index], self._coal_identity, box, transform, self._distance_request, coal.DistanceResult()))
        _remember(records, index, position, rotation, distance)

    def _contact_depth(self, contact: coal.Contact, index: int, pose: Pose, rotation: FloatArray, half: FloatArray) -> float:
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
            bary = trimesh.triangles.points_to_barycentric(np.repeat(triangle[None], len(corners), axis=0), corners + below[:, None] * face_normal)
            over = np.all(bary >= -1e-9, axis=1) & (below > 0)
            if over.any():
                depth = max(depth, float(below[over].max()))
        return depth

    def _buried_box(self, pose: Pose, box: coal.Box, transform: coal.Transform3s, half: FloatArray, reach: FloatArray, proven: NDArray[np.bool_]) -> tuple[float, int] | None:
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
        result = coal.DistanceResult()
        distance = coal.distance(self._coal_models[index], self._coal_identity, box, transform, self._distance_request, result)
        return float(max(distance, 0.0) + half.min()), index

    # --------------------------------------------------------------- samples

    def surface_samples(self, spacing: float, bounds: Bounds | None = None, seed: int = 0, include_seabed: bool = False) -> SurfaceSamples:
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
        for index, (name, mesh) in enumerate(zip(self.names, self._meshes)):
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
    trace = sum(a * b for a, b in zip(record.rotation, rotation))
    return math.sqrt(dx * dx + dy * dy + dz * dz) + math.sqrt(max(3.0 - trace, 0.0)) * radius + _MOVED_SLACK


def _still_clear(record: _Clear | None, position: list[float], rotation: list[float], radius: float) -> bool:
    """Whether the box is still provably clear of the mesh the record is about."""
    return record is not None and _moved(record, position, rotation, radius) < record.distance


def _remember(records: list[_Clear | None], index: int, position: list[float], rotation: list[float], distance: float) -> None:
    # Shrunk by coal's tolerance, so a record never claims more room than there is.
    margin = distance - _DISTANCE_TOL * (1.0 + distance)
    records[index] = _Clear(list(position), list(rotation), margin) if margin > 0 else None


def _sample_mesh(mesh: trimesh.Trimesh, cell: float, rng: np.random.Generator, bounds: Bounds | None) -> tuple[FloatArray, FloatArray]:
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
