"""A deterministic synthetic flight for the mapping benchmark: textured boxes over a textured ground plane.

Independent of the simulator package on purpose (the benchmark times only the mapping core). Sparse VIO
is modelled coarsely: landmarks in view, within range and not hidden by a box are tracked for a while,
about ``tracked`` per frame; each landmark's estimate is its true position plus a fixed random direction
scaled by a depth standard deviation that grows with the square of its distance (inverse-depth noise),
and new tracks are reported as unstable in their first frame.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from monospheres_daemon.geometry import R_BODY_FLU_CAM, CameraModel, FloatArray, RigidTransform
from monospheres_daemon.vio import VioFrame

#: The paper's Bluefox camera (equidistant fisheye).
BENCH_CAMERA = CameraModel("equidistant", 752, 480, 227.4, 227.4, 376.0, 240.0)


@dataclass(frozen=True)
class Scene:
    """Axis-aligned boxes ``(B, 3)`` corners and texture landmarks ``(L, 3)`` (world, m)."""

    box_lo: FloatArray
    box_hi: FloatArray
    landmarks: FloatArray


def _path(t: FloatArray, half: float) -> FloatArray:
    """A Lissajous figure over a ``2 half`` square at 2.5 m height."""
    return np.stack([half * np.sin(t), half * np.sin(2 * t + 0.5), 2.5 + 0.5 * np.sin(5 * t)], axis=1)


def camera_poses(n_frames: int, speed: float = 6.0, rate: float = 10.0, half: float = 140.0) -> list[RigidTransform]:
    """Camera poses along the path at ``speed`` (m/s), ``rate`` frames per second, looking along the path."""
    t = np.linspace(0.0, 2 * np.pi, 20001)
    p = _path(t, half)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
    dist = (np.arange(n_frames) * speed / rate) % s[-1]
    tt = np.interp(dist, s, t)
    pos, ahead = _path(tt, half), _path(tt + 1e-3, half)
    poses = []
    pitch = 0.15
    for a, b in zip(pos, ahead, strict=True):
        yaw = float(np.arctan2(b[1] - a[1], b[0] - a[0]))
        cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
        r = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]]) @ np.array(
            [[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]]
        )
        poses.append(RigidTransform(r @ R_BODY_FLU_CAM, a))
    return poses


def generate_scene(seed: int, half: float = 150.0, n_boxes: int = 585, density: float = 4.0) -> Scene:
    """Boxes kept at least 4 m off the flight path, and landmarks at ``density`` per m^2 (ground: a third).

    The defaults (300 m square, 585 boxes, 4 features/m^2) with the default flight (6 m/s along a
    280 m Lissajous figure, tracks lost with probability 0.3 per frame) give the map more than 20,000
    obstacle points within 2,000 frames: the path keeps entering unseen areas.
    """
    rng = np.random.default_rng(seed)
    path = _path(np.linspace(0, 2 * np.pi, 4000), half - 10.0)
    path_tree = cKDTree(path[:, :2])
    lo, hi = [], []
    while len(lo) < n_boxes:
        size = rng.uniform([1.0, 1.0, 2.0], [8.0, 8.0, 12.0])
        corner = np.r_[rng.uniform(-half, half - size[0]), rng.uniform(-half, half - size[1]), 0.0]
        centre = corner[:2] + size[:2] / 2
        if path_tree.query(centre)[0] < np.linalg.norm(size[:2]) / 2 + 4.0:
            continue
        lo.append(corner)
        hi.append(corner + size)
    box_lo, box_hi = np.array(lo), np.array(hi)
    n_ground = rng.poisson(density / 3 * (2 * half) ** 2)
    pts = [np.c_[rng.uniform(-half, half, size=(n_ground, 2)), np.zeros(n_ground)]]
    for a, b in zip(box_lo, box_hi, strict=True):
        d = b - a
        for axis in range(3):
            for side in (a[axis], b[axis]) if axis < 2 else (b[axis],):
                u, v = [k for k in range(3) if k != axis]
                n = rng.poisson(density * d[u] * d[v])
                face = np.empty((n, 3))
                face[:, axis] = side
                face[:, u] = rng.uniform(a[u], b[u], n)
                face[:, v] = rng.uniform(a[v], b[v], n)
                pts.append(face)
    return Scene(box_lo, box_hi, np.vstack(pts))


def _occluded(origin: FloatArray, points: FloatArray, lo: FloatArray, hi: FloatArray) -> np.ndarray:
    """Whether the segment origin -> point crosses any box (slab test), ignoring the last 5 cm."""
    if len(lo) == 0 or len(points) == 0:
        return np.zeros(len(points), dtype=bool)
    d = points - origin
    length = np.linalg.norm(d, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (lo[None, :, :] - origin) * inv[:, None, :]
        t2 = (hi[None, :, :] - origin) * inv[:, None, :]
    t_near = np.nanmax(np.minimum(t1, t2), axis=2)
    t_far = np.nanmin(np.maximum(t1, t2), axis=2)
    limit = 1.0 - 0.05 / np.maximum(length, 1e-9)
    return ((t_near <= t_far) & (t_far > 0) & (t_near < limit[:, None])).any(axis=1)


def vio_frames(
    scene: Scene,
    poses: list[RigidTransform],
    seed: int,
    tracked: int = 150,
    max_range: float = 25.0,
    rate: float = 10.0,
    camera: CameraModel = BENCH_CAMERA,
    track_loss: float = 0.3,
) -> Iterator[VioFrame]:
    """Frames of tracked landmarks along ``poses``; a track is lost with probability ``track_loss`` per frame."""
    rng = np.random.default_rng(seed + 1)
    tree = cKDTree(scene.landmarks)
    box_centre = (scene.box_lo + scene.box_hi) / 2
    box_tree = cKDTree(box_centre)
    box_reach = np.linalg.norm(scene.box_hi - scene.box_lo, axis=1).max() / 2
    direction = rng.normal(size=scene.landmarks.shape)
    age: dict[int, int] = {}
    for k, pose in enumerate(poses):
        c = pose.translation
        near = np.asarray(tree.query_ball_point(c, max_range), dtype=np.int64)
        cam = pose.inverse().apply(scene.landmarks[near])
        near = near[camera.in_fov(cam, margin_px=5.0)]
        boxes = np.asarray(box_tree.query_ball_point(c, max_range + box_reach), dtype=np.int64)
        near = near[~_occluded(c, scene.landmarks[near], scene.box_lo[boxes], scene.box_hi[boxes])]
        visible = set(near.tolist())
        age = {i: a + 1 for i, a in age.items() if i in visible and rng.random() > track_loss}
        fresh = np.array(sorted(visible - age.keys()), dtype=np.int64)
        if len(age) < tracked and len(fresh):
            for i in rng.choice(fresh, size=min(tracked - len(age), len(fresh)), replace=False).tolist():
                age[i] = 0
        ids = np.array(sorted(age), dtype=np.int64)
        true = scene.landmarks[ids]
        dist = np.linalg.norm(true - c, axis=1)
        sigma = np.minimum(0.003 * dist**2, 3.0)
        ages = np.array([age[i] for i in ids.tolist()])
        quality = np.where(ages < 1, 5.0, sigma)
        positions = true + direction[ids] * sigma[:, None]
        yield VioFrame(stamp=k / rate, T_world_cam=pose, camera=camera, ids=ids, positions=positions, quality=quality)
