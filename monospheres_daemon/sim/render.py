"""Pictures of a world: top-down and oblique views, textured and textureless surfaces in different colours."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

from monospheres_daemon.sim.world import World

TEXTURED = np.array([0.72, 0.60, 0.45])
TEXTURELESS = np.array([0.35, 0.65, 0.95])
GROUND = np.array([0.80, 0.80, 0.72])

#: The oblique view draws at most this many faces (the largest) to stay fast.
_MAX_OBLIQUE_FACES = 30_000


def _face_colours(world: World) -> np.ndarray:
    tri = world.mesh.triangles
    flat_low = (np.ptp(tri[:, :, 2], axis=1) < 1e-6) & (tri[:, :, 2].max(axis=1) <= world.ground_height + 1e-6)
    base = np.where((world.face_texture > 0)[:, None], TEXTURED, TEXTURELESS)
    base = np.where((flat_low & (world.face_texture > 0))[:, None], GROUND, base)
    shade = 0.55 + 0.45 * np.abs(world.mesh.face_normals[:, 2])
    return np.clip(base * shade[:, None], 0.0, 1.0)


def render_world(world: World) -> Figure:
    """A figure with a top-down view (left) and an oblique view (right) of ``world``."""
    fig = plt.figure(figsize=(14, 6.5))
    tri = world.mesh.triangles
    colours = _face_colours(world)
    lo, hi = world.bounds.lo, world.bounds.hi
    start, yaw = world.start_position, world.start_yaw
    arrow = 0.06 * float(np.max(hi[:2] - lo[:2]))

    top = fig.add_subplot(1, 2, 1)
    order = np.argsort(tri[:, :, 2].max(axis=1))
    top.add_collection(PolyCollection(tri[order][:, :, :2], facecolors=colours[order], edgecolors="none"))
    top.plot([lo[0], hi[0], hi[0], lo[0], lo[0]], [lo[1], lo[1], hi[1], hi[1], lo[1]], "k--", lw=1, label="bounds")
    top.plot(start[0], start[1], "ro", label="start")
    top.arrow(start[0], start[1], arrow * np.cos(yaw), arrow * np.sin(yaw), color="r", width=arrow * 0.08)
    span = world.mesh.bounds if len(tri) else np.stack([lo, hi])
    top.set_xlim(min(span[0, 0], lo[0]) - 1, max(span[1, 0], hi[0]) + 1)
    top.set_ylim(min(span[0, 1], lo[1]) - 1, max(span[1, 1], hi[1]) + 1)
    top.set_aspect("equal")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_title(f"{world.name}: top-down (blue = textureless)")
    top.legend(loc="upper right", fontsize=8)

    ax = fig.add_subplot(1, 2, 2, projection="3d")
    keep = np.argsort(-world.mesh.area_faces)[:_MAX_OBLIQUE_FACES]
    ax.add_collection3d(Poly3DCollection(tri[keep], facecolors=colours[keep], edgecolors="none"))
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if np.count_nonzero(corners[a] != corners[b]) == 1]
    ax.add_collection3d(Line3DCollection([corners[[a, b]] for a, b in edges], colors="k", linestyles="dashed", lw=0.8))
    ax.scatter(*start, color="r", s=30)
    ax.quiver(*start, arrow * np.cos(yaw), arrow * np.sin(yaw), 0.0, color="r")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-3)))
    ax.view_init(elev=35, azim=-60)
    ax.set_title("oblique")
    fig.tight_layout()
    return fig
