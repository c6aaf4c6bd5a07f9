"""The ``trajectory.png`` of a run: top view and depth profile with the structure outline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from merrow.frames import FloatArray
from merrow.sim.sim_log import SimulationLog
from merrow.types import Trajectory

__all__ = ["plot_trajectory"]


def _radial_outline(mesh: trimesh.Trimesh, centre: FloatArray, n: int = 120) -> tuple[FloatArray, FloatArray]:
    """Largest horizontal distance from ``centre`` of the mesh's cross-sections, per depth."""
    lo, hi = float(mesh.bounds[0, 2]), float(mesh.bounds[1, 2])
    span = max(hi - lo, 1e-6)
    heights = np.linspace(lo + 1e-4 * span, hi - 1e-4 * span, n)
    lines, _, _ = trimesh.intersections.mesh_multiplane(
        mesh, np.array([0.0, 0.0, lo]), np.array([0.0, 0.0, 1.0]), heights - lo
    )
    radius = np.array([np.linalg.norm(seg.reshape(-1, 2) - centre, axis=1).max() if len(seg) else 0.0 for seg in lines])
    return radius, heights


def plot_trajectory(
    path: str | Path,
    log: SimulationLog,
    meshes: dict[str, trimesh.Trimesh],
    reference: Trajectory | None = None,
    title: str = "",
    seabed_depth: float | None = None,
) -> None:
    """Save a PNG with a top view (east vs north) and a depth profile.

    The depth profile shows the horizontal distance from the structures' centroid
    against depth, with each structure's outline (its largest radius per depth band).

    Args:
        path: PNG file.
        log: The run.
        meshes: Structure meshes (NED); a ``"seabed"`` entry is ignored.
        reference: The reference followed, drawn dashed when given.
        title: Figure title.
        seabed_depth: Depth of the seabed (m), drawn in the profile when given.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from scipy.spatial import ConvexHull, QhullError

    eta = log.states["eta"]
    t = log.states["t"]
    structures = {n: m for n, m in meshes.items() if n != "seabed"}
    all_vertices = np.vstack([np.asarray(m.vertices) for m in structures.values()]) if structures else np.zeros((1, 3))
    centre = 0.5 * (all_vertices[:, :2].min(axis=0) + all_vertices[:, :2].max(axis=0))
    fig = Figure(figsize=(11, 5), dpi=100)
    top, side = fig.subplots(1, 2)
    for name, mesh in structures.items():
        xy = np.asarray(mesh.vertices)[:, :2]
        try:
            hull = ConvexHull(xy)
            ring = xy[np.append(hull.vertices, hull.vertices[0])]
            top.fill(ring[:, 1], ring[:, 0], color="0.8", edgecolor="0.4", label=name)
        except QhullError:
            top.plot(xy[:, 1], xy[:, 0], ".", color="0.5", markersize=1)
        radius, depth = _radial_outline(mesh, centre)
        side.fill_betweenx(depth, 0.0, radius, color="0.8", edgecolor="0.4")
    if len(eta):
        top.plot(eta[:, 1], eta[:, 0], color="tab:blue", lw=1.2, label="vehicle")
        top.plot(eta[0, 1], eta[0, 0], "o", color="tab:green", label="start")
        radial = np.linalg.norm(eta[:, :2] - centre, axis=1)
        side.plot(radial, eta[:, 2], color="tab:blue", lw=1.2, label="vehicle")
        side.plot(radial[0], eta[0, 2], "o", color="tab:green")
        side.plot(radial[-1], eta[-1, 2], "s", color="tab:blue", markersize=4)
    if reference is not None and len(t):
        ts = np.linspace(t[0], t[-1], 400)
        ref = np.array([reference.sample(float(x)).position for x in ts])
        top.plot(ref[:, 1], ref[:, 0], "--", color="tab:orange", lw=0.8, label="reference")
        side.plot(np.linalg.norm(ref[:, :2] - centre, axis=1), ref[:, 2], "--", color="tab:orange", lw=0.8)
    if seabed_depth is not None:
        side.axhline(seabed_depth, color="saddlebrown", lw=1.0, label="seabed")
        side.legend(loc="lower right", fontsize=7)
    top.set_xlabel("east (m)")
    top.set_ylabel("north (m)")
    top.set_aspect("equal", adjustable="datalim")
    top.set_title("top view")
    top.legend(loc="upper right", fontsize=7)
    side.invert_yaxis()
    side.set_xlabel("horizontal distance from structure centre (m)")
    side.set_ylabel("depth (m)")
    side.set_title("depth profile")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
