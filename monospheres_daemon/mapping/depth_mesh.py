"""The depth mesh F_d: tracked points connected by the 2D Delaunay triangulation of their pixels."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import Delaunay, QhullError

from monospheres_daemon.geometry import BoolArray, CameraModel, FloatArray

IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class DepthMesh:
    """A triangle mesh over points seen in one image (camera frame, metres; pixels from the frame's camera).

    Attributes:
        points_cam: ``(N, 3)`` vertices in the camera frame.
        uv: ``(N, 2)`` their pixels.
        virtual: ``(N,)`` vertices that are OVDE virtual points rather than tracked SLAM points.
        triangulation: the 2D Delaunay triangulation of ``uv`` (``find_simplex`` maps pixels to triangles).
        triangles: ``(T, 3)`` vertex indices, the triangulation's simplices.
        boundary_edges: ``(B, 2)`` vertex indices of the triangulation's outer edges.
    """

    points_cam: FloatArray
    uv: FloatArray
    virtual: BoolArray
    triangulation: Delaunay
    triangles: IntArray
    boundary_edges: IntArray

    @property
    def virtual_triangles(self) -> BoolArray:
        """``(T,)`` triangles with at least one virtual vertex."""
        return self.virtual[self.triangles].any(axis=1)


def build_depth_mesh(points_cam: FloatArray, camera: CameraModel, virtual: BoolArray | None = None) -> DepthMesh | None:
    """Triangulate camera-frame points through ``camera``; ``None`` if fewer than three points or degenerate.

    Points must be finite and in front of the camera (the caller filters them). Duplicate pixels are
    allowed (Qhull ignores them); collinear pixels give ``None``.
    """
    p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    flags = np.zeros(len(p), dtype=bool) if virtual is None else np.asarray(virtual, dtype=bool).reshape(-1)
    if len(p) < 3:
        return None
    uv, valid = camera.project(p)
    if not valid.all():
        p, uv, flags = p[valid], uv[valid], flags[valid]
        if len(p) < 3:
            return None
    try:
        tri = Delaunay(uv)
    except (QhullError, ValueError):
        return None
    simplices = tri.simplices.astype(np.int64)
    if len(simplices) == 0:
        return None
    s_idx, k_idx = np.nonzero(tri.neighbors == -1)
    opposite = simplices[s_idx]
    keep = np.ones_like(opposite, dtype=bool)
    keep[np.arange(len(s_idx)), k_idx] = False
    boundary = opposite[keep].reshape(-1, 2)
    return DepthMesh(
        points_cam=p, uv=uv, virtual=flags, triangulation=tri, triangles=simplices, boundary_edges=boundary
    )
