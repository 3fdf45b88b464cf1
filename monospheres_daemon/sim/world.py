"""A simulated world: a triangle mesh whose faces carry a texture density, with exact geometry queries.

A world file (``config/worlds/<name>.yaml``) names the world, its exploration bounds, the start pose
and a list of primitives (see :mod:`monospheres_daemon.sim.primitives`)::

    name: small_room
    bounds: {lo: [-9, -9, 0], hi: [9, 9, 5]}
    start: {position: [-6, 0, 1.5], yaw: 0.0}
    primitives:
      - {type: ground, size: [20, 20], texture: 0.5}
      - {type: box, base: [0, 0, 0], size: [2, 2, 4]}

World frame ENU, metres. Ray casting uses Embree through trimesh.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from monospheres_daemon.config import read_yaml
from monospheres_daemon.geometry import BoolArray, Box, FloatArray
from monospheres_daemon.options import ConfigError, defaults_of, parse_options
from monospheres_daemon.sim.primitives import PRIMITIVE_TYPES, Ground, Primitive, SignedDistance, Tunnel, merge_parts

log = logging.getLogger(__name__)

#: Directory of the shipped world files.
WORLDS_DIR = Path(__file__).resolve().parent.parent.parent / "config" / "worlds"


@dataclass(frozen=True)
class World:
    """The ground truth of a simulation.

    Attributes:
        name: world name.
        mesh: all surfaces (trimesh, world frame).
        face_texture: ``(F,)`` feature density of each face (features/m^2; 0 = textureless).
        bounds: the exploration bounding box.
        start_position: ``(3,)`` take-off position (m); start_yaw: initial heading (rad).
        primitives: what the world was built from.
    """

    name: str
    mesh: trimesh.Trimesh
    face_texture: FloatArray
    bounds: Box
    start_position: FloatArray
    start_yaw: float
    primitives: tuple[Primitive, ...] = ()
    _sdf: SignedDistance = field(init=False, repr=False, compare=False)
    _intersector: _EmbreeCaster | _TrimeshCaster = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "face_texture", np.asarray(self.face_texture, dtype=np.float64).reshape(-1))
        object.__setattr__(self, "start_position", np.asarray(self.start_position, dtype=np.float64).reshape(3))
        if len(self.face_texture) != len(self.mesh.faces):
            raise ValueError(f"face_texture has {len(self.face_texture)} entries for {len(self.mesh.faces)} faces")
        object.__setattr__(self, "_sdf", SignedDistance(list(self.primitives)))
        object.__setattr__(self, "_intersector", _make_intersector(self.mesh))

    @property
    def ground_height(self) -> float:
        """Height of the highest ground plane, or the bottom of the bounds without one (m)."""
        heights = [p.height for p in self.primitives if isinstance(p, Ground)]
        return max(heights) if heights else float(self.bounds.lo[2])

    def raycast(
        self, origins: FloatArray, directions: FloatArray, max_range: float = np.inf
    ) -> tuple[FloatArray, np.ndarray]:
        """First hits of rays: ``(distances (N,), face_ids (N,))``; ``inf`` and ``-1`` where nothing is hit
        within ``max_range`` (m). ``directions`` need not be unit length."""
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        o = np.broadcast_to(o, d.shape) if len(o) == 1 else o
        dist = np.full(len(d), np.inf)
        faces = np.full(len(d), -1, dtype=np.int64)
        norm = np.linalg.norm(d, axis=1)
        ok = np.isfinite(o).all(axis=1) & np.isfinite(d).all(axis=1) & (norm > 1e-12)
        if not ok.any() or len(self.mesh.faces) == 0:
            return dist, faces
        idx = np.flatnonzero(ok)
        hit_dist, hit_face = self._intersector.cast(o[idx], d[idx] / norm[idx, None], max_range)
        dist[idx] = hit_dist
        faces[idx] = hit_face
        return dist, faces

    def occluded(self, origins: FloatArray, targets: FloatArray, tolerance: float = 0.0) -> np.ndarray:
        """``(N,)`` whether a surface lies on the segment from each origin to its target, short of the target
        by more than ``tolerance`` (m). One origin ``(3,)`` may serve all targets."""
        t = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
        o = np.broadcast_to(np.asarray(origins, dtype=np.float64).reshape(-1, 3), t.shape)
        ray = t - o
        length = np.linalg.norm(ray, axis=1)
        ok = np.isfinite(length) & (length > 1e-12)
        out = np.zeros(len(t), dtype=bool)
        if ok.any() and len(self.mesh.faces):
            out[ok] = self._intersector.blocked(o[ok], ray[ok] / length[ok, None], length[ok] - tolerance)
        return out

    def signed_distance(self, points: FloatArray) -> FloatArray:
        """``(N,)`` signed distance to the nearest surface (m): positive in free space, negative inside matter."""
        return self._sdf(points)

    def distance_to_surface(self, points: FloatArray) -> FloatArray:
        """``(N,)`` unsigned distance to the nearest surface (m)."""
        return np.abs(self._sdf(points))

    def collides(self, position: FloatArray, radius: float) -> bool:
        """Whether a ball of ``radius`` (m) at ``position`` touches or penetrates any surface."""
        return bool(self._sdf(np.asarray(position, dtype=np.float64).reshape(1, 3))[0] <= radius)

    def nearest_surface_texture(self, position: FloatArray, rays: int = 2000) -> tuple[float, float]:
        """``(distance m, texture features/m^2)`` of the nearest face hit by ``rays`` rays cast evenly over the
        sphere from ``position`` (e.g. what a collision touched: 0 means a textureless surface);
        ``(inf, nan)`` if no ray hits anything."""
        k = np.arange(rays) + 0.5
        polar = np.arccos(1.0 - 2.0 * k / rays)
        azimuth = math.pi * (1.0 + math.sqrt(5.0)) * k
        directions = np.stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)], axis=1)
        dist, faces = self.raycast(np.asarray(position, dtype=np.float64).reshape(1, 3), directions)
        best = int(np.argmin(dist))
        if not math.isfinite(dist[best]):
            return math.inf, math.nan
        return float(dist[best]), float(self.face_texture[faces[best]])

    def free_space_mask(self, points: FloatArray, radius: float = 0.0) -> BoolArray:
        """Ground-truth free space: points outside every solid and farther than ``radius`` from surfaces."""
        with np.errstate(invalid="ignore"):
            return self._sdf(points) > radius


class _EmbreeCaster:
    """First-hit ray casting with Embree (float32, vertices offset to the mesh's corner for precision)."""

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self._origin = mesh.vertices.min(axis=0) if len(mesh.vertices) else np.zeros(3)
        self._scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene=self._scene, vertices=(mesh.vertices - self._origin).astype(np.float32),
                     indices=np.asarray(mesh.faces, dtype=np.int32))

    def cast(self, origins: FloatArray, units: FloatArray, max_range: float) -> tuple[FloatArray, np.ndarray]:
        o, u = (origins - self._origin).astype(np.float32), units.astype(np.float32)
        face = np.asarray(self._scene.run(o, u), dtype=np.int64)
        dist = np.asarray(self._scene.run(o, u, query="DISTANCE"), dtype=np.float64)
        hit = (face >= 0) & (dist <= max_range)
        return np.where(hit, dist, np.inf), np.where(hit, face, -1)

    def blocked(self, origins: FloatArray, units: FloatArray, lengths: FloatArray) -> np.ndarray:
        o, u = (origins - self._origin).astype(np.float32), units.astype(np.float32)
        res = self._scene.run(o, u, query="OCCLUDED", dists=np.maximum(lengths, 0.0).astype(np.float32))
        return np.asarray(res) >= 0


class _TrimeshCaster:
    """Slow fallback when Embree is unavailable (trimesh's numpy ray caster; needs ``rtree``)."""

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        from trimesh.ray.ray_triangle import RayMeshIntersector

        self._rays = RayMeshIntersector(mesh)

    def cast(self, origins: FloatArray, units: FloatArray, max_range: float) -> tuple[FloatArray, np.ndarray]:
        dist = np.full(len(units), np.inf)
        face = np.full(len(units), -1, dtype=np.int64)
        tri, ray, loc = self._rays.intersects_id(origins, units, multiple_hits=False, return_locations=True)
        d = np.linalg.norm(loc - origins[ray], axis=1)
        keep = d <= max_range
        dist[ray[keep]], face[ray[keep]] = d[keep], tri[keep]
        return dist, face

    def blocked(self, origins: FloatArray, units: FloatArray, lengths: FloatArray) -> np.ndarray:
        return self.cast(origins, units, np.inf)[0] < lengths


def _make_intersector(mesh: trimesh.Trimesh) -> _EmbreeCaster | _TrimeshCaster:
    try:
        return _EmbreeCaster(mesh)
    except ImportError as e:  # pragma: no cover - embreex is a dependency
        log.error("embreex unavailable (%s): ray casting falls back to trimesh's numpy caster, ~100x slower", e)
        return _TrimeshCaster(mesh)


# --- building and loading ----------------------------------------------------------------------------


def build_world(
    name: str, primitives: list[Primitive], bounds: Box, start_position: FloatArray, start_yaw: float
) -> World:
    """Assemble the mesh of ``primitives``; tunnel walls inside other tunnels are cut away at junctions."""
    parts = [p.mesh() for p in primitives]
    part = merge_parts(parts)
    mesh = trimesh.Trimesh(part.vertices, part.faces, process=False)
    texture = part.texture
    tunnels = [p for p in primitives if isinstance(p, Tunnel)]
    if len(tunnels) > 1:
        owner = np.concatenate([np.full(len(pt.faces), i) for i, pt in enumerate(parts)])
        tunnel_index = {id(t): i for i, t in enumerate(tunnels)}
        owner_tunnel = np.array([tunnel_index.get(id(p), -1) for p in primitives])[owner]
        free = SignedDistance(tunnels).tunnel_free(mesh.triangles_center)
        free[owner_tunnel >= 0, owner_tunnel[owner_tunnel >= 0]] = np.inf
        inside_other = (free < -0.05).any(axis=1) & (owner_tunnel >= 0)
        mesh.update_faces(~inside_other)
        mesh.remove_unreferenced_vertices()
        texture = texture[~inside_other]
    return World(name, mesh, texture, bounds, np.asarray(start_position, dtype=np.float64), float(start_yaw),
                 tuple(primitives))


def world_from_spec(spec: Mapping[str, Any], source: str) -> World:
    """Build a world from a parsed world file; errors name ``source`` and the offending key."""
    if not isinstance(spec, Mapping):
        raise ConfigError(source, "<root>", "must be a mapping")
    known = {"name", "bounds", "start", "primitives"}
    for key in spec:
        if key not in known:
            raise ConfigError(source, str(key), f"unknown key (known keys: {', '.join(sorted(known))})")
    for key in sorted(known):
        if key not in spec:
            raise ConfigError(source, key, "missing key")
    name = spec["name"]
    if not isinstance(name, str) or not name:
        raise ConfigError(source, "name", "must be a non-empty string")
    lo = _vector(spec["bounds"], "lo", source, "bounds")
    hi = _vector(spec["bounds"], "hi", source, "bounds")
    _only_keys(spec["bounds"], {"lo", "hi"}, source, "bounds")
    if not (hi > lo).all():
        raise ConfigError(source, "bounds", f"need lo < hi on every axis, got lo={lo.tolist()} hi={hi.tolist()}")
    bounds = Box(lo, hi)
    start = spec["start"]
    position = _vector(start, "position", source, "start")
    _only_keys(start, {"position", "yaw"}, source, "start")
    yaw = start.get("yaw", 0.0)
    if isinstance(yaw, bool) or not isinstance(yaw, (int, float)) or not np.isfinite(yaw):
        raise ConfigError(source, "start.yaw", f"must be a finite number, got {yaw!r}")
    if not bounds.contains(position)[0]:
        raise ConfigError(source, "start.position", f"{position.tolist()} is outside the bounds")
    items = spec["primitives"]
    if not isinstance(items, list) or not items:
        raise ConfigError(source, "primitives", "must be a non-empty list")
    primitives = [_primitive(item, source, f"primitives[{i}]") for i, item in enumerate(items)]
    world = build_world(name, primitives, bounds, position, float(yaw))
    if world.signed_distance(position.reshape(1, 3))[0] <= 0.0:
        raise ConfigError(source, "start.position", f"{position.tolist()} is inside solid matter")
    return world


def load_world(name_or_path: str | Path) -> World:
    """Load ``config/worlds/<name>.yaml`` or a world file at a path.

    Raises:
        ConfigError: unreadable file or a wrong key, naming the file and the key.
    """
    text = str(name_or_path)
    path = Path(text) if ("/" in text or text.endswith((".yaml", ".yml"))) else WORLDS_DIR / f"{text}.yaml"
    if not path.is_file():
        shipped = ", ".join(shipped_worlds())
        raise ConfigError(str(path), "<file>", f"no such world file (shipped worlds: {shipped})")
    return world_from_spec(read_yaml(path), str(path))


def shipped_worlds() -> list[str]:
    """Names of the world files in ``config/worlds``."""
    return sorted(p.stem for p in WORLDS_DIR.glob("*.yaml"))


def _only_keys(data: Mapping[str, Any], allowed: set[str], source: str, prefix: str) -> None:
    for key in data:
        if key not in allowed:
            raise ConfigError(source, f"{prefix}.{key}", f"unknown key (known keys: {', '.join(sorted(allowed))})")


def _vector(data: Any, key: str, source: str, prefix: str) -> FloatArray:
    if not isinstance(data, Mapping):
        raise ConfigError(source, prefix, "must be a mapping")
    if key not in data:
        raise ConfigError(source, f"{prefix}.{key}", "missing key")
    value = data[key]
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 3
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        or not np.isfinite(np.asarray(value, dtype=np.float64)).all()
    ):
        raise ConfigError(source, f"{prefix}.{key}", f"must be a list of 3 finite numbers, got {value!r}")
    return np.asarray(value, dtype=np.float64)


def _primitive(item: Any, source: str, prefix: str) -> Primitive:
    if not isinstance(item, Mapping):
        raise ConfigError(source, prefix, "must be a mapping")
    kind = item.get("type")
    if kind not in PRIMITIVE_TYPES:
        raise ConfigError(source, f"{prefix}.type", f"unknown primitive {kind!r} (known: {', '.join(PRIMITIVE_TYPES)})")
    cls = PRIMITIVE_TYPES[kind]
    data = {k: v for k, v in item.items() if k != "type"}
    for key in cls.REQUIRED:
        if key not in data:
            raise ConfigError(source, f"{prefix}.{key}", "missing key")
    merged = {**defaults_of(cls), **data}
    return parse_options(cls, merged, source=source, prefix=prefix)
