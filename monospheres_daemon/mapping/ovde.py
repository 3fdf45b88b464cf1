"""Open-area virtual-depth estimation (OVDE, Section IV-B of the paper).

Virtual points sit at fixed positions in the camera frame: a ``grid_cols`` x ``grid_rows`` grid of pixels
over the central ``image_fraction`` of the image, unprojected through the frame's camera model to
``distance`` metres along each ray. A virtual point x is treated as measured free-space depth when

* it is in the field of view now and from at least ``min_poses_visible`` buffered earlier poses;
* some two of those poses (the current one included) see it with a parallax angle
  ``beta >= max(min_parallax, sqrt(2) * distance * sigma_theta / gamma)``, where
  ``sigma_theta = bearing_noise / fx`` (rad): two rays with bearing noise sigma_theta meeting at angle
  beta locate a point at range d with depth std ``sigma_d ~= sqrt(2) * d * sigma_theta / beta``, and
  the map accepts SLAM points only with ``sigma_d < gamma``;
* no tracked point (of any quality), and no obstacle point of the map nearer than ``distance``, lies
  within ``obstacle_cone_angle`` of its viewing ray. The paper asks that the SLAM front end "has not
  detected any obstacle point approximately in the direction" of the virtual point; the map's points
  are such detections too, from earlier frames. A frame tracks only some of a sparse surface's
  features at a time (in rooftops, a roof with 0.3 features/m² seen from above), and virtual rays
  passed between them and opened free space through the roof;
* its pixel lies outside the Delaunay triangulation of the real points (those give better depth);
* it lies no farther along its ray than the nearest of those known points within
  ``depth_cap_distance`` (m) of the ray: the virtual depth stops at a surface seen beside the ray
  instead of passing through it. In rooftops, virtual rays passed between the tracked features of a
  wall (1 feature/m², 6.5 m away) and made free-space spheres inside the building, up to its roof;
* its ray does not point below ``min_elevation`` (world frame; off by default, as in the paper). The
  paper's assumption "no point detected in that direction, so it is free" fails on textureless
  surfaces, and below the camera those are the ones a vehicle descends onto: in a world with
  textureless roofs, virtual depth opened free space through a roof and the vehicle descended into
  it. ``min_elevation: 0`` takes free space below the horizon from measured points only; it costs
  exploration where the way on leads downwards (in the cave world it stopped exploration at the
  start), so it is a switch for environments with textureless roofs or floors.

Pure rotation adds no free space: all buffered poses share one position, so there is no parallax.
"""

from __future__ import annotations

import numpy as np

from monospheres_daemon.geometry import CameraModel, FloatArray, RigidTransform
from monospheres_daemon.mapping.depth_mesh import DepthMesh
from monospheres_daemon.mapping.options import OvdeOptions


def _rotation_angle(a: FloatArray, b: FloatArray) -> float:
    return float(np.arccos(np.clip((np.trace(a.T @ b) - 1.0) / 2.0, -1.0, 1.0)))


def _nearest_beside(rays: FloatArray, known: FloatArray, cap: float) -> FloatArray:
    """Per unit ray ``(V,)``: the smallest distance along it (m) of a point of ``known`` ``(N, 3)`` ahead of
    the camera and within ``cap`` (m) of the ray; inf where there is none.

    The distance from the ray is computed only for the pairs that ``|k|^2 - along^2`` (slightly widened
    for rounding) puts near it, with the same arithmetic as for all pairs.
    """
    along = rays @ known.T  # (V, N)
    square = np.einsum("ij,ij->i", known, known)[None, :] - along * along
    vi, ni = np.nonzero((along > 0.0) & (square <= (cap + 1e-6) ** 2 + 1e-6))
    beside = np.linalg.norm(known[ni] - along[vi, ni, None] * rays[vi], axis=1)
    vi, ni = vi[beside <= cap], ni[beside <= cap]
    nearest = np.full(len(rays), np.inf)
    np.minimum.at(nearest, vi, along[vi, ni])
    return nearest


class VirtualDepth:
    """The OVDE pose buffer and virtual-point test."""

    def __init__(self, options: OvdeOptions, gamma: float) -> None:
        self.options = options
        self.gamma = gamma
        #: Earlier camera poses (world <- camera), oldest first.
        self.poses: list[RigidTransform] = []

    def grid_points(self, camera: CameraModel) -> FloatArray:
        """``(V, 3)`` virtual points in the camera frame (m)."""
        o = self.options
        f = o.image_fraction
        u = np.linspace((1 - f) / 2, (1 + f) / 2, o.grid_cols) * (camera.width - 1)
        v = np.linspace((1 - f) / 2, (1 + f) / 2, o.grid_rows) * (camera.height - 1)
        uu, vv = np.meshgrid(u, v)
        rays = camera.unproject(np.stack([uu.ravel(), vv.ravel()], axis=1))
        return rays * o.distance

    def required_parallax(self, camera: CameraModel) -> float:
        """Smallest parallax angle (rad) accepted between two poses."""
        o = self.options
        needed = np.sqrt(2.0) * o.distance * (o.bearing_noise / camera.fx) / max(self.gamma, 1e-9)
        return float(max(o.min_parallax, needed))

    def virtual_points(
        self,
        T_world_cam: RigidTransform,
        camera: CameraModel,
        tracked_cam: FloatArray,
        real_mesh: DepthMesh | None,
        mapped_cam: FloatArray | None = None,
    ) -> FloatArray:
        """Virtual points (camera frame, ``(V', 3)``) that pass the test for the current pose.

        ``tracked_cam`` are all tracked points of the frame in the camera frame, whatever their quality;
        ``mapped_cam`` the map's obstacle points within ``distance`` of the camera, in the camera frame.
        """
        o = self.options
        if not o.enabled or len(self.poses) < o.min_poses_visible:
            return np.zeros((0, 3))
        x_cam = self.grid_points(camera)
        keep = camera.in_fov(x_cam)
        known = tracked_cam if mapped_cam is None else np.vstack([tracked_cam, mapped_cam])
        norms = np.linalg.norm(known, axis=1)
        known, norms = known[norms > 1e-9], norms[norms > 1e-9]
        if len(known):
            rays = x_cam / np.linalg.norm(x_cam, axis=1, keepdims=True)
            keep &= (rays @ (known / norms[:, None]).T).max(axis=1) < np.cos(o.obstacle_cone_angle)
            x_cam = rays * np.minimum(o.distance, _nearest_beside(rays, known, o.depth_cap_distance))[:, None]
        if real_mesh is not None and keep.any():
            uv, _ = camera.project(x_cam)
            keep &= real_mesh.triangulation.find_simplex(uv) < 0
        if not keep.any():
            return np.zeros((0, 3))
        x_cam = x_cam[keep]
        x_world = T_world_cam.apply(x_cam)
        rise = (x_world[:, 2] - T_world_cam.translation[2]) / np.linalg.norm(x_cam, axis=1)
        level = np.arcsin(np.clip(rise, -1.0, 1.0)) >= o.min_elevation
        x_cam, x_world = x_cam[level], x_world[level]
        if len(x_cam) == 0:
            return np.zeros((0, 3))
        rot = np.array([p.rotation for p in self.poses])  # (K, 3, 3) world <- camera
        pos = np.array([p.translation for p in self.poses])
        x_earlier = np.einsum("kji,vkj->vki", rot, x_world[:, None, :] - pos[None, :, :])  # (V, K, 3) cameras
        visible = camera.in_fov(x_earlier.reshape(-1, 3)).reshape(len(x_cam), len(self.poses))
        enough = visible.sum(axis=1) >= o.min_poses_visible
        centres = np.vstack([T_world_cam.translation[None, :], pos])
        seen = np.hstack([np.ones((len(x_cam), 1), dtype=bool), visible])  # (V, K+1), current pose first
        d = centres[None, :, :] - x_world[:, None, :]
        d /= np.linalg.norm(d, axis=2, keepdims=True)
        cos = np.einsum("vai,vbi->vab", d, d)
        both = seen[:, :, None] & seen[:, None, :]
        min_cos = np.where(both, cos, 1.0).min(axis=(1, 2))
        parallax = np.arccos(np.clip(min_cos, -1.0, 1.0))
        return x_cam[enough & (parallax >= self.required_parallax(camera))]

    def observe(self, T_world_cam: RigidTransform) -> None:
        """Buffer the pose if it moved or turned enough since the last buffered one."""
        o = self.options
        if self.poses:
            last = self.poses[-1]
            moved = np.linalg.norm(T_world_cam.translation - last.translation) >= o.new_pose_distance
            turned = _rotation_angle(last.rotation, T_world_cam.rotation) >= o.new_pose_angle
            if not (moved or turned):
                return
        self.poses.append(T_world_cam)
        del self.poses[: -o.pose_buffer]
