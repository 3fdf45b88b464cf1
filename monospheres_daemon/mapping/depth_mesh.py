"""The depth mesh F_d: tracked points connected by the 2D Delaunay triangulation of their pixels."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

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

    @cached_property
    def _planes(self) -> tuple[FloatArray, FloatArray]:
        """Per triangle, the (unnormalised) normal ``n`` and offset ``n . a`` of its plane."""
        tri = self.points_cam[self.triangles]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        return normals, np.einsum("ij,ij->i", normals, tri[:, 0])

    def ray_hits(self, points_cam: FloatArray, camera: CameraModel) -> tuple[FloatArray, FloatArray]:
        """Per camera-frame point ``(N, 3)``: its distance (m) from the camera, and the distance at which
        its ray meets the mesh; the hit is ``-inf`` where the pixel is outside the triangulation or the
        point is not in front of the camera. ``camera`` must be the one the mesh was built with.
        """
        rng = np.linalg.norm(points_cam, axis=1)
        hit = np.full(len(points_cam), -np.inf)
        uv, valid = camera.project(points_cam)
        idx = np.nonzero(valid)[0]
        if len(idx) == 0:
            return rng, hit
        simplex = self.triangulation.find_simplex(uv[idx])
        ok = simplex >= 0
        idx, simplex = idx[ok], simplex[ok]
        d = points_cam[idx] / rng[idx, None]
        normals, offsets = self._planes
        with np.errstate(divide="ignore", invalid="ignore"):
            t = offsets[simplex] / np.einsum("ij,ij->i", normals[simplex], d)
        hit[idx] = np.where(np.isfinite(t) & (t > 0), t, -np.inf)
        return rng, hit

    def depth_along_rays(self, rays_cam: FloatArray, camera: CameraModel) -> FloatArray:
        """Distance (m) from the camera to the mesh along unit camera-frame rays; ``-inf`` where a ray misses."""
        return self.ray_hits(np.asarray(rays_cam, dtype=np.float64).reshape(-1, 3), camera)[1]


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
