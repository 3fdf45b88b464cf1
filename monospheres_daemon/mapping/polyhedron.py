"""The visible free-space polyhedron P_f: the volume between the camera centre and the depth mesh F_d.

P_f is the union of the cones from the camera centre through every mesh triangle, closed by side faces
that join the mesh's outer edges to the camera centre. It is star-shaped from the camera centre, so a
point is inside iff its pixel lies inside the 2D triangulation and its distance from the camera is less
than the distance at which its viewing ray meets the mesh triangle under that pixel. With a distorted
lens the triangle edges are straight in the image rather than in 3D; the difference is a sliver along
each edge of the size of the lens distortion over one triangle.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist

from monospheres_daemon.geometry import BoolArray, CameraModel, FloatArray, RigidTransform
from monospheres_daemon.mapping.depth_mesh import DepthMesh

#: Point-triangle pairs evaluated per vectorised chunk in :meth:`FreeSpacePolyhedron.unsigned_distance`.
_PAIR_CHUNK = 65536
#: Triangles with the smallest lower bounds evaluated first per point, for a tight upper bound.
_FIRST_TRIANGLES = 4
#: Slack (m) taken off the lower bounds so that rounding never prunes the nearest triangle.
_BOUND_SLACK = 1e-9


def point_triangle_distance(p: FloatArray, a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
    """Euclidean distance from points ``p`` to triangles ``(a, b, c)``, all ``(K, 3)``, pairwise by row.

    Closest-point regions as in Ericson, *Real-Time Collision Detection*, 5.1.5, vectorised.
    """

    def dot(x: FloatArray, y: FloatArray) -> FloatArray:
        return np.einsum("ij,ij->i", x, y)

    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = dot(ab, ap), dot(ac, ap)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = vb / denom
        w = vc / denom
        closest = a + ab * v[:, None] + ac * w[:, None]
        # Regions in reverse order of Ericson's early returns, so that earlier tests win.
        m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        closest = np.where(m[:, None], b + (c - b) * t[:, None], closest)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        t = d2 / (d2 - d6)
        closest = np.where(m[:, None], a + ac * t[:, None], closest)
        closest = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, closest)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        t = d1 / (d1 - d3)
        closest = np.where(m[:, None], a + ab * t[:, None], closest)
        closest = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, closest)
        closest = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, closest)
        dist = np.linalg.norm(p - closest, axis=1)
    bad = ~np.isfinite(dist)
    if bad.any():  # degenerate (zero-area) triangles: distance to the nearest vertex
        dist[bad] = np.min(
            np.stack(
                [np.linalg.norm(ap[bad], axis=1), np.linalg.norm(bp[bad], axis=1), np.linalg.norm(cp[bad], axis=1)]
            ),
            axis=0,
        )
    return dist


class FreeSpacePolyhedron:
    """P_f for one frame. Queries take world points ``(N, 3)`` (m); the mesh is in the camera frame."""

    def __init__(self, mesh: DepthMesh, T_world_cam: RigidTransform, camera: CameraModel) -> None:
        self.mesh = mesh
        self.camera = camera
        self.T_world_cam = T_world_cam
        self._T_cam_world = T_world_cam.inverse()
        v = mesh.points_cam
        tri = v[mesh.triangles]
        side = np.stack(
            [np.zeros((len(mesh.boundary_edges), 3)), v[mesh.boundary_edges[:, 0]], v[mesh.boundary_edges[:, 1]]],
            axis=1,
        )
        surface_cam = np.concatenate([tri, side], axis=0)
        #: ``(K, 3, 3)`` closed-surface triangles in the world frame: the mesh triangles, then the side faces.
        self.surface = T_world_cam.apply(surface_cam.reshape(-1, 3)).reshape(-1, 3, 3)
        #: ``(K,)`` surface triangles that are mesh triangles (not side faces).
        self.is_mesh_face = np.arange(len(surface_cam)) < len(tri)
        self._centres = self.surface.mean(axis=1)
        self._radii = np.linalg.norm(self.surface - self._centres[:, None, :], axis=2).max(axis=1)
        normals = np.cross(self.surface[:, 1] - self.surface[:, 0], self.surface[:, 2] - self.surface[:, 0])
        length = np.linalg.norm(normals, axis=1)
        flat = length > 0
        #: Unit normals of the surface triangles' planes (zero for degenerate triangles: no plane bound).
        self._plane_normals = np.zeros_like(normals)
        self._plane_normals[flat] = normals[flat] / length[flat, None]
        self._plane_offsets = np.einsum("ij,ij->i", self._plane_normals, self.surface[:, 0])
        corners = T_world_cam.apply(np.vstack([v, np.zeros((1, 3))]))
        self.lo: FloatArray = corners.min(axis=0)
        self.hi: FloatArray = corners.max(axis=0)

    @property
    def camera_position(self) -> FloatArray:
        return self.T_world_cam.translation

    def contains(self, points: FloatArray, depth_margin: float = 0.0) -> BoolArray:
        """Whether world points lie inside P_f, at least ``depth_margin`` (m) in front of F_d along their ray."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(p) == 0:
            return np.zeros(0, dtype=bool)
        rng, hit = self.mesh.ray_hits(self._T_cam_world.apply(p), self.camera)
        return rng < hit - depth_margin

    def depth_along_rays(self, rays_cam: FloatArray) -> FloatArray:
        """Distance (m) from the camera to F_d along unit camera-frame rays; ``-inf`` where a ray misses."""
        return self.mesh.depth_along_rays(rays_cam, self.camera)

    def unsigned_distance(
        self, points: FloatArray, cap: float | FloatArray = np.inf, floor: float | FloatArray = -np.inf
    ) -> FloatArray:
        """Distance (m) from world points to the closed surface of P_f, clipped at ``cap`` (scalar or per point).

        Where the distance is at most ``floor`` (scalar or per point) the result is only guaranteed to be
        at most ``floor``: callers that take ``max(floor, d)`` need no more. Bounded work: per point, the
        triangles with the smallest lower bounds (bounding sphere, supporting plane) are evaluated first,
        and then only the triangles whose lower bound is below the best distance so far and ``cap``.
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        n = len(p)
        out = np.array(np.broadcast_to(np.asarray(cap, dtype=np.float64), (n,)))
        if n == 0 or len(self.surface) == 0:
            return out
        lower = cdist(p, self._centres)
        lower -= self._radii[None, :]
        plane = np.abs(p @ self._plane_normals.T - self._plane_offsets[None, :])
        np.maximum(lower, plane, out=lower)
        lower -= _BOUND_SLACK
        upper = out.copy()
        k = min(_FIRST_TRIANGLES, len(self.surface))
        first = np.argpartition(lower, k - 1, axis=1)[:, :k]
        rows = np.repeat(np.arange(n), k)
        self._pair_distances(p, rows, first.ravel(), upper)
        lower[rows, first.ravel()] = np.inf
        lower[upper <= np.broadcast_to(np.asarray(floor, dtype=np.float64), (n,))] = np.inf
        qi, ti = np.nonzero(lower < upper[:, None])
        self._pair_distances(p, qi, ti, upper)
        np.minimum(out, upper, out=out)
        return out

    def _pair_distances(self, p: FloatArray, qi: np.ndarray, ti: np.ndarray, best: FloatArray) -> None:
        """``best[q] = min(best[q], distance(p[q], triangle t))`` over the pairs ``(qi, ti)``."""
        for s in range(0, len(qi), _PAIR_CHUNK):
            q, t = qi[s : s + _PAIR_CHUNK], ti[s : s + _PAIR_CHUNK]
            tri = self.surface[t]
            np.minimum.at(best, q, point_triangle_distance(p[q], tri[:, 0], tri[:, 1], tri[:, 2]))

    def signed_distance(self, points: FloatArray, cap: float = np.inf) -> FloatArray:
        """Signed distance (m) to the surface of P_f, positive inside, clipped to ``[-cap, cap]``."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        d = self.unsigned_distance(p, cap)
        return np.where(self.contains(p), d, -d)

    def sample_interior(self, rng: np.random.Generator, n: int, max_distance: float) -> FloatArray:
        """Up to ``n`` world points inside P_f: uniform pixels over the mesh footprint, then a uniform
        distance between the camera and F_d (at most ``max_distance``) along each pixel's ray."""
        if n <= 0:
            return np.zeros((0, 3))
        lo, hi = self.mesh.uv.min(axis=0), self.mesh.uv.max(axis=0)
        uv = rng.uniform(lo, hi, size=(3 * n, 2))
        uv = uv[self.mesh.triangulation.find_simplex(uv) >= 0][:n]
        rays = self.camera.unproject(uv)
        depth = np.minimum(self.depth_along_rays(rays), max_distance)
        ok = depth > 0
        rays, depth = rays[ok], depth[ok]
        dist = rng.uniform(0.0, 1.0, size=len(depth)) * depth
        return self.T_world_cam.apply(rays * dist[:, None])

    def sample_surface(self, rng: np.random.Generator, n: int) -> FloatArray:
        """``n`` world points uniformly distributed over the closed surface (area-weighted)."""
        if n <= 0 or len(self.surface) == 0:
            return np.zeros((0, 3))
        s = self.surface
        area = 0.5 * np.linalg.norm(np.cross(s[:, 1] - s[:, 0], s[:, 2] - s[:, 0]), axis=1)
        total = area.sum()
        if not total > 0:
            return np.zeros((0, 3))
        pick = rng.choice(len(s), size=n, p=area / total)
        u, v = rng.uniform(size=(2, n))
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        t = s[pick]
        return t[:, 0] + (t[:, 1] - t[:, 0]) * u[:, None] + (t[:, 2] - t[:, 0]) * v[:, None]
