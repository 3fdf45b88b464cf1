"""World building blocks: each primitive gives a triangle mesh with a texture density per face and an
exact signed distance (negative inside solid matter).

World frame ENU, metres. Texture densities are visual features per square metre; 0 marks a
textureless surface (a bus roof, smooth metal rods) on which a monocular VIO tracks nothing.
A ``tunnel`` is the opposite of a solid: an inward-facing capsule of free space; in a world with
tunnels everything outside every tunnel is rock.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from monospheres_daemon.geometry import FloatArray
from monospheres_daemon.options import option

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class MeshPart:
    """Triangles of one primitive: ``vertices (V, 3)``, ``faces (F, 3)`` and ``texture (F,)`` features/m^2."""

    vertices: FloatArray
    faces: np.ndarray
    texture: FloatArray


def _part(mesh: trimesh.Trimesh, texture: FloatArray | float) -> MeshPart:
    tex = np.broadcast_to(np.asarray(texture, dtype=np.float64), (len(mesh.faces),)).copy()
    return MeshPart(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64), tex)


def _rotation(yaw: float, pitch: float, roll: float) -> FloatArray:
    return Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()


@dataclass(frozen=True)
class Ground:
    """A flat textured ground square at ``height``; everything below the plane is solid."""

    REQUIRED: ClassVar[tuple[str, ...]] = ("size",)
    center: Vec2 = option((0.0, 0.0), unit="m", doc="centre of the square (x, y)")
    size: Vec2 = option((1.0, 1.0), lo=0.01, unit="m", doc="extent (x, y)")
    height: float = option(0.0, unit="m", doc="ground plane height")
    texture: float = option(0.5, lo=0.0, unit="1/m^2", doc="feature density")

    def mesh(self) -> MeshPart:
        cx, cy = self.center
        hx, hy = self.size[0] / 2, self.size[1] / 2
        z = self.height
        v = np.array([[cx - hx, cy - hy, z], [cx + hx, cy - hy, z], [cx + hx, cy + hy, z], [cx - hx, cy + hy, z]])
        return MeshPart(v, np.array([[0, 1, 2], [0, 2, 3]]), np.full(2, self.texture))


@dataclass(frozen=True)
class Box:
    """A box (building, wall, slab, rubble) standing on ``base`` (centre of its bottom face before tilting)."""

    REQUIRED: ClassVar[tuple[str, ...]] = ("base", "size")
    base: Vec3 = option((0.0, 0.0, 0.0), unit="m", doc="centre of the bottom face")
    size: Vec3 = option((1.0, 1.0, 1.0), lo=0.01, unit="m", doc="extent (x, y, z) in the box frame")
    yaw: float = option(0.0, unit="rad", doc="rotation about z")
    pitch: float = option(0.0, lo=-1.6, hi=1.6, unit="rad", doc="tilt about the box's y axis (collapsed houses)")
    roll: float = option(0.0, lo=-1.6, hi=1.6, unit="rad", doc="tilt about the box's x axis")
    texture: float = option(1.0, lo=0.0, unit="1/m^2", doc="feature density of the sides")
    roof_texture: float | None = option(None, lo=0.0, unit="1/m^2", doc="density of the top (default: texture)")

    def frame(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(centre, R_world_box, half extents)``."""
        r = _rotation(self.yaw, self.pitch, self.roll)
        half = np.asarray(self.size) / 2
        return np.asarray(self.base) + r @ np.array([0.0, 0.0, half[2]]), r, half

    def mesh(self) -> MeshPart:
        c, r, half = self.frame()
        m = trimesh.creation.box(extents=2 * half)
        top = m.face_normals[:, 2] > 0.9
        roof = self.texture if self.roof_texture is None else self.roof_texture
        tex = np.where(top, roof, self.texture)
        m.apply_transform(_pose(r, c))
        return _part(m, tex)


@dataclass(frozen=True)
class Bus(Box):
    """A vehicle: a box with a textureless roof (the bus the paper's method collided with)."""

    size: Vec3 = option((12.0, 2.5, 3.2), lo=0.01, unit="m", doc="length, width, height")
    roof_texture: float | None = option(0.0, lo=0.0, unit="1/m^2", doc="density of the roof")
    REQUIRED: ClassVar[tuple[str, ...]] = ("base",)


@dataclass(frozen=True)
class Cylinder:
    """A solid cylinder from ``start`` to ``end`` (pillar, pipe, trunk)."""

    REQUIRED: ClassVar[tuple[str, ...]] = ("start", "end", "radius")
    start: Vec3 = option((0.0, 0.0, 0.0), unit="m", doc="centre of one cap")
    end: Vec3 = option((0.0, 0.0, 1.0), unit="m", doc="centre of the other cap")
    radius: float = option(0.5, lo=0.005, unit="m", doc="radius")
    texture: float = option(1.0, lo=0.0, unit="1/m^2", doc="feature density")

    def segments(self) -> list[tuple[FloatArray, FloatArray, float]]:
        return [(np.asarray(self.start, dtype=np.float64), np.asarray(self.end, dtype=np.float64), self.radius)]

    def mesh(self) -> MeshPart:
        sections = 8 if self.radius < 0.2 else 16
        m = trimesh.creation.cylinder(radius=self.radius, segment=[self.start, self.end], sections=sections)
        return _part(m, self.texture)


@dataclass(frozen=True)
class Pole(Cylinder):
    """A thin smooth rod (metal bar, rebar): textureless by default, hard to see for a monocular VIO."""

    radius: float = option(0.05, lo=0.005, unit="m", doc="radius")
    texture: float = option(0.0, lo=0.0, unit="1/m^2", doc="feature density")
    REQUIRED: ClassVar[tuple[str, ...]] = ("start", "end")


@dataclass(frozen=True)
class Tree:
    """A trunk standing at ``position`` with a spherical crown on top."""

    REQUIRED: ClassVar[tuple[str, ...]] = ("position",)
    position: Vec3 = option((0.0, 0.0, 0.0), unit="m", doc="foot of the trunk")
    trunk_radius: float = option(0.25, lo=0.01, unit="m", doc="trunk radius")
    trunk_height: float = option(3.0, lo=0.1, unit="m", doc="trunk height")
    crown_radius: float = option(2.0, lo=0.1, unit="m", doc="crown radius")
    texture: float = option(3.0, lo=0.0, unit="1/m^2", doc="feature density of the trunk")
    crown_texture: float = option(2.0, lo=0.0, unit="1/m^2", doc="feature density of the crown")

    def trunk(self) -> Cylinder:
        p = np.asarray(self.position, dtype=np.float64)
        top = p + np.array([0.0, 0.0, self.trunk_height])
        return Cylinder(start=tuple(p), end=tuple(top), radius=self.trunk_radius, texture=self.texture)

    def crown(self) -> Sphere:
        c = np.asarray(self.position) + np.array([0.0, 0.0, self.trunk_height + 0.7 * self.crown_radius])
        return Sphere(center=tuple(float(x) for x in c), radius=self.crown_radius, texture=self.crown_texture)

    def mesh(self) -> MeshPart:
        return merge_parts([self.trunk().mesh(), self.crown().mesh()])


@dataclass(frozen=True)
class Sphere:
    """A solid ball (tree crown, boulder)."""

    REQUIRED: ClassVar[tuple[str, ...]] = ("center", "radius")
    center: Vec3 = option((0.0, 0.0, 0.0), unit="m", doc="centre")
    radius: float = option(1.0, lo=0.01, unit="m", doc="radius")
    texture: float = option(2.0, lo=0.0, unit="1/m^2", doc="feature density")

    def mesh(self) -> MeshPart:
        m = trimesh.creation.icosphere(subdivisions=2, radius=self.radius)
        m.apply_translation(self.center)
        return _part(m, self.texture)


@dataclass(frozen=True)
class Tunnel:
    """Free space inside a capsule from ``start`` to ``end``; its inward-facing wall is rock."""

    REQUIRED: ClassVar[tuple[str, ...]] = ("start", "end", "radius")
    start: Vec3 = option((0.0, 0.0, 0.0), unit="m", doc="axis start")
    end: Vec3 = option((10.0, 0.0, 0.0), unit="m", doc="axis end")
    radius: float = option(3.0, lo=0.3, unit="m", doc="radius")
    texture: float = option(0.8, lo=0.0, unit="1/m^2", doc="feature density of the wall")

    def mesh(self) -> MeshPart:
        a, b = np.asarray(self.start, dtype=np.float64), np.asarray(self.end, dtype=np.float64)
        length = float(np.linalg.norm(b - a))
        m = trimesh.creation.capsule(height=max(length, 1e-3), radius=self.radius, count=[16, 16])
        axis = (b - a) / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
        m.apply_transform(_pose(_align_z(axis), (a + b) / 2))
        v, f = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, max_edge=1.5, max_iter=12)
        return MeshPart(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)[:, ::-1].copy(),
                        np.full(len(f), self.texture))


Primitive = Ground | Box | Bus | Cylinder | Pole | Tree | Sphere | Tunnel

#: YAML ``type:`` of each primitive.
PRIMITIVE_TYPES: dict[str, type] = {
    "ground": Ground,
    "box": Box,
    "bus": Bus,
    "cylinder": Cylinder,
    "pole": Pole,
    "tree": Tree,
    "sphere": Sphere,
    "tunnel": Tunnel,
}


def merge_parts(parts: list[MeshPart]) -> MeshPart:
    """Concatenate mesh parts into one."""
    if not parts:
        return MeshPart(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0))
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    return MeshPart(
        np.concatenate([p.vertices for p in parts]),
        np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=True)]),
        np.concatenate([p.texture for p in parts]),
    )


def _pose(r: FloatArray, t: FloatArray) -> FloatArray:
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m


def _align_z(axis: FloatArray) -> FloatArray:
    """A rotation taking the z axis to the unit vector ``axis``."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, axis)
    s, c = float(np.linalg.norm(v)), float(np.dot(z, axis))
    if s < 1e-9:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    return Rotation.from_rotvec(v / s * np.arctan2(s, c)).as_matrix()


# --- exact signed distances, batched per primitive kind --------------------------------------------


class SignedDistance:
    """Signed distance (m) to the union of solids of a primitive list: positive in free space.

    Boxes, cylinders (poles, trunks) and spheres (crowns) are solids; the ground makes the half-space
    below it solid; with tunnels, the complement of their union is solid as well. Exact outside solids
    (up to the mesh tessellation), a bound inside.
    """

    _CHUNK = 2048

    def __init__(self, primitives: list[Primitive]) -> None:
        boxes = [p for p in primitives if isinstance(p, Box)]
        cylinders = [p for p in primitives if isinstance(p, Cylinder)] + [
            t.trunk() for t in primitives if isinstance(t, Tree)
        ]
        spheres = [p for p in primitives if isinstance(p, Sphere)] + [
            t.crown() for t in primitives if isinstance(t, Tree)
        ]
        tunnels = [p for p in primitives if isinstance(p, Tunnel)]
        grounds = [p.height for p in primitives if isinstance(p, Ground)]
        frames = [b.frame() for b in boxes]
        self._box_c = np.array([f[0] for f in frames]).reshape(-1, 3)
        self._box_r = np.array([f[1] for f in frames]).reshape(-1, 3, 3)
        self._box_h = np.array([f[2] for f in frames]).reshape(-1, 3)
        self._cyl_a = np.array([c.start for c in cylinders], dtype=np.float64).reshape(-1, 3)
        self._cyl_b = np.array([c.end for c in cylinders], dtype=np.float64).reshape(-1, 3)
        self._cyl_r = np.array([c.radius for c in cylinders], dtype=np.float64)
        self._sph_c = np.array([s.center for s in spheres], dtype=np.float64).reshape(-1, 3)
        self._sph_r = np.array([s.radius for s in spheres], dtype=np.float64)
        self._tun_a = np.array([t.start for t in tunnels], dtype=np.float64).reshape(-1, 3)
        self._tun_b = np.array([t.end for t in tunnels], dtype=np.float64).reshape(-1, 3)
        self._tun_r = np.array([t.radius for t in tunnels], dtype=np.float64)
        self._ground = max(grounds) if grounds else None

    def __call__(self, points: FloatArray) -> FloatArray:
        """``(N,)`` signed distances for ``(N, 3)`` world points (NaN for non-finite points)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.empty(len(p))
        for i in range(0, len(p), self._CHUNK):
            out[i : i + self._CHUNK] = self._chunk(p[i : i + self._CHUNK])
        out[~np.isfinite(p).all(axis=1)] = np.nan
        return out

    def tunnel_free(self, points: FloatArray) -> FloatArray:
        """``(N, T)`` signed distance to each tunnel's free capsule (negative inside the tunnel)."""
        return segment_distance(points, self._tun_a, self._tun_b) - self._tun_r

    def _chunk(self, p: FloatArray) -> FloatArray:
        d = np.full(len(p), np.inf)
        if self._ground is not None:
            d = p[:, 2] - self._ground
        if len(self._box_c):
            local = np.einsum("bji,nbj->nbi", self._box_r, p[:, None, :] - self._box_c[None])
            q = np.abs(local) - self._box_h[None]
            outside = np.linalg.norm(np.maximum(q, 0.0), axis=2)
            inside = np.minimum(q.max(axis=2), 0.0)
            d = np.minimum(d, (outside + inside).min(axis=1))
        if len(self._cyl_r):
            d = np.minimum(d, _capped_cylinder(p, self._cyl_a, self._cyl_b, self._cyl_r).min(axis=1))
        if len(self._sph_r):
            dist = np.linalg.norm(p[:, None, :] - self._sph_c[None], axis=2) - self._sph_r[None]
            d = np.minimum(d, dist.min(axis=1))
        if len(self._tun_r):
            d = np.minimum(d, -self.tunnel_free(p).min(axis=1))
        return d


def segment_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """``(N, S)`` distances from points to segments ``a -> b``."""
    ba = b - a
    pa = p[:, None, :] - a[None]
    denom = np.maximum((ba * ba).sum(axis=1), 1e-12)
    h = np.clip((pa * ba[None]).sum(axis=2) / denom[None], 0.0, 1.0)
    return np.linalg.norm(pa - h[..., None] * ba[None], axis=2)


def _capped_cylinder(p: FloatArray, a: FloatArray, b: FloatArray, r: FloatArray) -> FloatArray:
    """``(N, C)`` exact signed distances to capped cylinders (Inigo Quilez's formula)."""
    ba = b - a
    baba = np.maximum((ba * ba).sum(axis=1), 1e-12)[None]
    pa = p[:, None, :] - a[None]
    paba = (pa * ba[None]).sum(axis=2)
    x = np.linalg.norm(pa * baba[..., None] - paba[..., None] * ba[None], axis=2) - r[None] * baba
    y = np.abs(paba - baba * 0.5) - baba * 0.5
    x2, y2 = x * x, y * y * baba
    d = np.where(np.maximum(x, y) < 0.0, -np.minimum(x2, y2), np.where(x > 0, x2, 0.0) + np.where(y > 0, y2, 0.0))
    return np.sign(d) * np.sqrt(np.abs(d)) / baba
