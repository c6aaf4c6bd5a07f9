"""Ray casting against the scene's meshes: first hits, what was hit, and inside-which-solid.

Rays are cast with Embree (embreex) directly, which is what the depth camera and the
coverage ground truth use; when embreex is not installed, trimesh's numpy ray tracer
is used instead (much slower, and it needs the rtree package).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from merrow.frames import FloatArray

try:  # embreex has wheels for the common platforms only
    from embreex import rtcore_scene as _embree_scene
    from embreex.mesh_construction import TriangleMesh as _EmbreeTriangleMesh
except ImportError:  # pragma: no cover - exercised only where embreex is missing
    _embree_scene = None
    _EmbreeTriangleMesh = None

LOG = logging.getLogger(__name__)

# Three skewed directions for the inside test (see RayCaster.inside).
_INSIDE_DIRECTIONS = [
    v / np.linalg.norm(v)
    for v in np.array([[0.5773, 0.6234, -0.5271], [-0.3127, 0.8711, 0.3786], [0.7919, -0.2417, 0.5607]])
]


class RayCaster:
    """Casts rays against a fixed list of triangle meshes (NED, m).

    Attributes:
        mesh: Every mesh combined, in list order.
        uses_embree: True when rays are cast with Embree.
    """

    def __init__(self, meshes: Sequence[trimesh.Trimesh], use_embree: bool = True) -> None:
        """Build the ray-casting structures of ``meshes``.

        Args:
            meshes: The meshes; a hit reports the index of its mesh in this list.
            use_embree: Cast rays with Embree when embreex is installed; False forces
                trimesh's slow ray tracer (for cross-checks).
        """
        self._meshes: list[trimesh.Trimesh] = list(meshes)
        self._watertight = np.array([m.is_watertight for m in self._meshes])
        self.mesh = cast(trimesh.Trimesh, trimesh.util.concatenate(self._meshes))  # a Trimesh for Trimesh parts
        # Embree works in float32: shift coordinates to the scene's centre first.
        self._origin: FloatArray = 0.5 * (self.mesh.bounds[0] + self.mesh.bounds[1])
        self.uses_embree = use_embree and _embree_scene is not None
        self._face_owner = np.concatenate([np.full(len(m.faces), i) for i, m in enumerate(self._meshes)])
        self._embree: Any = None
        self._embree_meshes: list[Any] = []
        self._fallback: Any = None
        self._solids: Any = None
        self._solid_ids = np.flatnonzero(self._watertight)  # solids' geomID -> index into the meshes
        if self.uses_embree:
            self._embree = _embree_scene.EmbreeScene()
            # A second scene of the closed meshes only answers "inside which solid";
            # the open seabed, often coplanar with a foundation's underside, would
            # otherwise hide the underside from those rays.
            self._solids = _embree_scene.EmbreeScene()
            for index, m in enumerate(self._meshes):  # geomID = index into the meshes
                self._embree_meshes.append(self._embree_mesh(self._embree, m))
                if self._watertight[index]:
                    self._embree_meshes.append(self._embree_mesh(self._solids, m))
        else:
            try:  # trimesh's ray tracer needs rtree for its triangle tree
                import rtree  # noqa: F401
            except ImportError:
                raise ImportError(
                    "ray casting without embreex uses trimesh's ray tracer, "
                    "which needs rtree: pip install embreex (or rtree)"
                ) from None
            if use_embree:
                LOG.warning("embreex is not installed: ray casting falls back to trimesh's slow ray tracer")

    def _embree_mesh(self, scene: Any, mesh: trimesh.Trimesh) -> Any:
        vertices = (np.asarray(mesh.vertices) - self._origin).astype(np.float32)
        return _EmbreeTriangleMesh(scene=scene, vertices=vertices, indices=np.asarray(mesh.faces).astype(np.int32))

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

    def raycast_ids(
        self, origins: ArrayLike, directions: ArrayLike, max_range: float | ArrayLike, with_ids: bool = True
    ) -> tuple[FloatArray, NDArray[np.int64]]:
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
            raise ValueError(
                f"expected an origin of shape (3,) and directions of shape (N, 3), got {o.shape} and {d.shape}"
            )
        n = len(d)
        limit = np.broadcast_to(np.asarray(max_range, dtype=float), (n,))
        if n == 0:
            return np.zeros(0)
        if not limit.min() > 0:
            raise ValueError(f"max_range: expected values > 0, got min {limit.min()}")
        if self._embree is None:
            distance, _ = self._fallback_cast(
                np.broadcast_to(o, d.shape), d.astype(float), limit, np.full(n, -1, dtype=np.int64)
            )
            return distance
        o32 = np.broadcast_to((o - self._origin).astype(np.float32), (n, 3))
        d32 = d if d.dtype == np.float32 else d.astype(np.float32)
        far = limit.astype(np.float32)
        hit_distance = self._embree.run(o32, d32, dists=far.copy(), query="DISTANCE")  # fills and returns the copy
        distance = hit_distance.astype(float)
        distance[hit_distance >= far] = np.nan  # a miss returns the initial far value unchanged
        return distance

    def _fallback_cast(
        self, o: FloatArray, d: FloatArray, limit: FloatArray, ids: NDArray[np.int64]
    ) -> tuple[FloatArray, NDArray[np.int64]]:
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
    def _check_rays(
        origins: ArrayLike, directions: ArrayLike, max_range: float | ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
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
            (N,) index into the meshes of the watertight mesh containing the point,
            -1 when outside every one.
        """
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        out = np.full(len(p), -1, dtype=np.int64)
        if len(p) == 0 or not self._watertight.any():
            return out
        # Three skewed directions and a majority vote: a single ray can graze an edge
        # or run along a face and report the wrong side.
        votes = np.zeros((len(p), len(self._meshes)), dtype=np.int64)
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
