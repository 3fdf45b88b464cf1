"""Synthetic VIO frames for the mapping tests: cameras, poses and textured surfaces."""

from __future__ import annotations

import numpy as np

from monospheres_daemon.geometry import R_BODY_FLU_CAM, CameraModel, RigidTransform
from monospheres_daemon.vio import VioFrame

PINHOLE = CameraModel("pinhole", 640, 480, 320.0, 320.0, 320.0, 240.0)
FISHEYE = CameraModel("equidistant", 752, 480, 227.4, 227.4, 376.0, 240.0)


def camera_pose(
    position: tuple[float, float, float] | np.ndarray, yaw: float = 0.0, pitch: float = 0.0
) -> RigidTransform:
    """A forward camera at ``position`` with heading ``yaw`` (rad, CCW about z) and ``pitch`` (rad, nose down > 0)."""
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    r_yaw = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    r_pitch = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return RigidTransform(r_yaw @ r_pitch @ R_BODY_FLU_CAM, np.asarray(position, dtype=float))


def visible(points: np.ndarray, pose: RigidTransform, camera: CameraModel = PINHOLE) -> np.ndarray:
    return camera.in_fov(pose.inverse().apply(points), margin_px=1.0)


def frame(
    points: np.ndarray,
    pose: RigidTransform,
    camera: CameraModel = PINHOLE,
    stamp: float = 0.0,
    quality: float | np.ndarray = 0.1,
    ids: np.ndarray | None = None,
    cull: bool = True,
) -> VioFrame:
    """A frame of the given world points (only those in view when ``cull``)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    q = np.broadcast_to(np.asarray(quality, dtype=float), (len(pts),)).copy()
    idx = np.arange(len(pts)) if ids is None else np.asarray(ids)
    if cull and len(pts):
        keep = visible(pts, pose, camera)
        pts, q, idx = pts[keep], q[keep], idx[keep]
    return VioFrame(stamp=stamp, T_world_cam=pose, camera=camera, ids=idx, positions=pts, quality=q)


def wall(
    x: float, y_half: float = 15.0, z_lo: float = -5.0, z_hi: float = 10.0, spacing: float = 0.5, seed: int = 0
) -> np.ndarray:
    """Texture points on the plane ``X = x`` (jittered grid)."""
    rng = np.random.default_rng(seed)
    y, z = np.meshgrid(np.arange(-y_half, y_half, spacing), np.arange(z_lo, z_hi, spacing))
    pts = np.stack([np.full(y.size, x), y.ravel(), z.ravel()], axis=1)
    pts[:, 1:] += rng.uniform(-0.2, 0.2, size=(len(pts), 2)) * spacing
    return pts


def ground(x_lo: float, x_hi: float, y_half: float, spacing: float = 0.7, seed: int = 1) -> np.ndarray:
    """Texture points on the plane ``z = 0``."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(x_lo, x_hi, spacing), np.arange(-y_half, y_half, spacing))
    pts = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    pts[:, :2] += rng.uniform(-0.3, 0.3, size=(len(pts), 2)) * spacing
    return pts
