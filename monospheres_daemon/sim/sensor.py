"""Sparse monocular VIO model: which landmarks a KLT-style tracker follows and how well it knows their depth.

Landmarks are sampled once on textured faces (area x density, Poisson). In each frame the tracked set
is the landmarks inside the field of view, unoccluded (Embree ray cast) and within range, at most
``max_tracked`` of them, taken round-robin over a ``feature_grid`` x ``feature_grid`` image grid with the
longest-tracked first in each cell (OpenVINS extracts new features in image cells that have few, so a
surface coming into view gets tracks even while old tracks fill the rest of the image). A tracked
landmark gets a depth only after the ray from the camera position where its track started and the
current ray differ by ``min_parallax``.
Its depth error is Gaussian in inverse depth, ``sigma_rho = pixel_noise / (f * b)`` with ``b`` the
largest baseline across the ray so far, so the depth std ``d^2 sigma_rho`` grows with distance squared
and shrinks as parallax accumulates; each track keeps its own noise sample, so an estimate refines
rather than jitters. Textureless surfaces and the sky produce nothing, and pure rotation gives no depth.

By default a frame reports every tracked landmark that has a depth. With ``msckf_period`` > 0 it reports
them as OpenVINS publishes its clouds instead: the ``slam_points`` longest-tracked ones (``points_slam``)
in every frame, each other one (``points_msckf``, a feature used in an update) once per period, at a
random phase per track. Most landmarks are then missing from most frames, as in a real OpenVINS stream,
and a map point that a frame does not report can lie inside that frame's free-space polyhedron (what
distance-based obstacle filtering guards against). ``point_hold`` then does what the OpenVINS adapter
does with such a stream (:class:`~monospheres_daemon.recent_points.RecentPoints`): a reported landmark
stays in the frames for that long, at its reported position.

World frame ENU (m), camera frame OpenCV optical, stamps in seconds passed in by the caller.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from monospheres_daemon.geometry import R_BODY_FLU_CAM, CameraModel, FloatArray, RigidTransform
from monospheres_daemon.recent_points import RecentPoints
from monospheres_daemon.sim.dynamics import MulticopterState
from monospheres_daemon.sim.options import SensorOptions
from monospheres_daemon.sim.world import World
from monospheres_daemon.vio import Odometry, VioFrame

#: The first ray cast of a frame covers this many times ``max_tracked`` candidates.
_CAST_FACTOR = 2
#: Landmarks within ``max_range`` plus this (m) of a centre are kept between frames while the camera
#: stays within this distance of that centre, so most frames need no KD-tree query.
_NEAR_MARGIN = 3.0


def camera_mount(pitch_down: float = 0.0) -> RigidTransform:
    """``T_body_cam`` of the forward camera (FLU body -> OpenCV camera), pitched down by ``pitch_down`` rad."""
    c, s = math.cos(pitch_down), math.sin(pitch_down)
    r_pitch = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return RigidTransform(r_pitch @ R_BODY_FLU_CAM, np.zeros(3))


def sample_landmarks(world: World, density_scale: float, rng: np.random.Generator) -> FloatArray:
    """``(L, 3)`` landmarks on the world's textured faces, Poisson with mean area x density."""
    weight = world.mesh.area_faces * world.face_texture * density_scale
    total = float(weight.sum())
    if total <= 0.0:
        return np.zeros((0, 3))
    count = int(rng.poisson(total))
    if count == 0:
        return np.zeros((0, 3))
    points, _ = trimesh.sample.sample_surface(world.mesh, count, face_weight=weight, seed=rng)
    return np.asarray(points, dtype=np.float64)


class SparseVioSensor:
    """Sparse SLAM points and odometry from the ground truth, deterministic for a seed.

    Call :meth:`observe` with increasing stamps at the frame rate and :meth:`odometry` as often as
    the odometry rate; both apply the same (optional) pose drift.
    """

    def __init__(self, world: World, camera: CameraModel, options: SensorOptions, seed: int = 0) -> None:
        self.world = world
        self.camera = camera
        self.options = options
        self.T_body_cam = camera_mount(options.camera_pitch)
        landmark_seed, track_seed, drift_seed, report_seed = np.random.SeedSequence(seed).spawn(4)
        self._rng = np.random.default_rng(track_seed)
        self._report_rng = np.random.default_rng(report_seed)
        self._drift_rng = np.random.default_rng(drift_seed)
        self.landmarks = sample_landmarks(world, options.landmark_density_scale, np.random.default_rng(landmark_seed))
        n = len(self.landmarks)
        self._tree = cKDTree(self.landmarks) if n else None
        self._near_centre = np.full(3, np.inf)
        self._near_ids = np.zeros(0, dtype=np.int64)
        self._near_points = np.zeros((0, 3))
        self._priority = self._rng.permutation(n)  # stable order in which untracked landmarks get picked
        self._track_id = np.full(n, -1, dtype=np.int64)
        self._track_start = np.full(n, np.nan)
        self._first_cam = np.zeros((n, 3))
        self._baseline = np.zeros(n)
        self._has_depth = np.zeros(n, dtype=bool)
        self._depth_z = np.zeros(n)
        self._lateral_z = np.zeros((n, 3))
        self._next_report = np.zeros(n)  # stamp (s) from which an MSCKF-style landmark is reported again
        self._recent = RecentPoints(options.point_hold)
        self._next_id = 0
        self._last_frame_stamp: float | None = None
        self._loss_until = -np.inf
        self._drift_stamp: float | None = None
        self._drift_t = np.zeros(3)
        self._drift_yaw = 0.0
        self.frames_lost = 0

    # --- points --------------------------------------------------------------------------------------

    def observe_state(self, state: MulticopterState) -> VioFrame:
        """:meth:`observe` from the camera on the vehicle in ``state``."""
        return self.observe(state.T_world_body() @ self.T_body_cam, state.stamp)

    def observe(self, T_world_cam: RigidTransform, stamp: float) -> VioFrame:
        """The tracked landmarks seen from the true camera pose ``T_world_cam`` at ``stamp`` (s)."""
        self._advance_drift(stamp)
        drift = self.drift()
        est_pose = drift @ T_world_cam
        if not (T_world_cam.is_finite() and math.isfinite(stamp)) or self._lost(stamp):
            self._reset_tracks()
            self._recent.reset()
            return self._frame(stamp, est_pose, np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros(0))
        visible = self._visible(T_world_cam)
        self._update_tracks(visible, T_world_cam.translation, stamp)
        ready = self._reported(visible[self._has_depth[visible]], stamp)
        positions, sigma = self._estimates(ready, T_world_cam.translation)
        return self._recent.apply(self._frame(stamp, est_pose, self._track_id[ready], drift.apply(positions), sigma))

    def _frame(
        self, stamp: float, pose: RigidTransform, ids: np.ndarray, positions: FloatArray, quality: FloatArray
    ) -> VioFrame:
        return VioFrame(stamp=stamp, T_world_cam=pose, camera=self.camera, ids=ids, positions=positions,
                        quality=quality)

    def _lost(self, stamp: float) -> bool:
        o = self.options
        dt = 0.0 if self._last_frame_stamp is None else max(stamp - self._last_frame_stamp, 0.0)
        self._last_frame_stamp = stamp
        if stamp < self._loss_until:
            return True
        if o.tracking_loss_rate > 0.0 and self._rng.random() < 1.0 - math.exp(-o.tracking_loss_rate * dt):
            self._loss_until = stamp + o.tracking_loss_duration
            self.frames_lost += 1
            return True
        return False

    def _reset_tracks(self) -> None:
        self._track_id[:] = -1
        self._track_start[:] = np.nan
        self._has_depth[:] = False
        self._baseline[:] = 0.0

    def _visible(self, T_world_cam: RigidTransform) -> np.ndarray:
        """Indices of the landmarks tracked in this frame, longest-tracked first, at most ``max_tracked``."""
        o = self.options
        if self._tree is None:
            return np.zeros(0, dtype=np.int64)
        cam = T_world_cam.translation
        self._refresh_near(cam)
        pts_cam = (self._near_points - cam) @ T_world_cam.rotation  # camera frame
        dist2 = np.einsum("ij,ij->i", pts_cam, pts_cam)
        dist = np.sqrt(dist2)
        ahead = np.flatnonzero(
            (dist2 <= o.max_range**2)
            & (dist >= o.min_range)
            & (pts_cam[:, 2] > dist * math.cos(self.camera.max_incidence))
        )
        in_image = ahead[self.camera.in_fov(pts_cam[ahead], o.image_margin)]
        cand = self._near_ids[in_image]
        # Longest-tracked first (by start stamp, then priority), then the stable random order of new features,
        # taken round-robin over the image grid cells (as OpenVINS extracts features per grid cell); the
        # turns are dealt before the occlusion test, which then skips hidden landmarks.
        start = np.where(np.isnan(self._track_start[cand]), np.inf, self._track_start[cand])
        order = np.lexsort((self._priority[cand], start))
        cells = self._grid_cells(pts_cam[in_image[order]])
        cand = cand[order][np.lexsort((np.arange(len(order)), _rank_within(cells)))]
        # Ray casts in order until max_tracked are visible: the first for the most likely candidates, each
        # further one sized from the share of candidates visible so far.
        chosen: list[np.ndarray] = []
        found = done = 0
        size = _CAST_FACTOR * o.max_tracked
        while done < len(cand) and found < o.max_tracked:
            part = self._unoccluded(cam, cand[done : done + size])
            chosen.append(part)
            found += len(part)
            done += size
            share = max(found / done, 0.05)
            size = max(int(math.ceil(1.25 * (o.max_tracked - found) / share)), o.max_tracked)
        return np.concatenate(chosen)[: o.max_tracked] if chosen else cand

    def _grid_cells(self, pts_cam: FloatArray) -> np.ndarray:
        """The ``feature_grid`` x ``feature_grid`` image cell of each camera-frame point (in the image)."""
        g = self.options.feature_grid
        uv, _ = self.camera.project(pts_cam)
        col = np.clip((uv[:, 0] * g / self.camera.width).astype(np.int64), 0, g - 1)
        row = np.clip((uv[:, 1] * g / self.camera.height).astype(np.int64), 0, g - 1)
        return row * g + col

    def _refresh_near(self, cam: FloatArray) -> None:
        """Keep the landmarks within ``max_range + _NEAR_MARGIN`` of a centre that ``cam`` (m) is near."""
        if not np.linalg.norm(cam - self._near_centre) <= _NEAR_MARGIN:
            self._near_centre = cam.copy()
            ids = self._tree.query_ball_point(cam, self.options.max_range + _NEAR_MARGIN, return_sorted=False)
            self._near_ids = np.asarray(ids, dtype=np.int64)
            self._near_points = self.landmarks[self._near_ids]

    def _unoccluded(self, cam: FloatArray, idx: np.ndarray) -> np.ndarray:
        """The landmarks ``idx`` that no surface hides from ``cam``."""
        if len(idx) == 0:
            return idx
        return idx[~self.world.occluded(cam, self.landmarks[idx], self.options.occlusion_tolerance)]

    def _update_tracks(self, visible: np.ndarray, cam: FloatArray, stamp: float) -> None:
        o = self.options
        lost = np.ones(len(self.landmarks), dtype=bool)
        lost[visible] = False
        lost &= self._track_id >= 0
        self._track_id[lost] = -1
        self._track_start[lost] = np.nan
        self._has_depth[lost] = False
        self._baseline[lost] = 0.0
        new = visible[self._track_id[visible] < 0]
        if len(new):
            self._track_id[new] = self._next_id + np.arange(len(new))
            self._next_id += len(new)
            self._track_start[new] = stamp
            self._first_cam[new] = cam
            self._depth_z[new] = np.clip(self._rng.standard_normal(len(new)), -o.max_depth_sigmas, o.max_depth_sigmas)
            self._lateral_z[new] = np.clip(self._rng.standard_normal((len(new), 3)), -o.max_depth_sigmas,
                                           o.max_depth_sigmas)
        if len(visible) == 0:
            return
        lm = self.landmarks[visible]
        ray_now = lm - cam
        ray_first = lm - self._first_cam[visible]
        n_now = np.linalg.norm(ray_now, axis=1)
        n_first = np.linalg.norm(ray_first, axis=1)
        cos = (ray_now * ray_first).sum(axis=1) / np.maximum(n_now * n_first, 1e-12)
        parallax = np.arccos(np.clip(cos, -1.0, 1.0))
        baseline = np.linalg.norm(np.cross(self._first_cam[visible] - cam, ray_now / n_now[:, None]), axis=1)
        self._baseline[visible] = np.maximum(self._baseline[visible], baseline)
        had_depth = self._has_depth[visible]
        self._has_depth[visible] |= (parallax >= o.min_parallax) & (self._baseline[visible] > 0.0)
        if o.msckf_period > 0.0:
            fresh = visible[self._has_depth[visible] & ~had_depth]
            self._next_report[fresh] = stamp + self._report_rng.uniform(0.0, o.msckf_period, len(fresh))

    def _reported(self, ready: np.ndarray, stamp: float) -> np.ndarray:
        """The landmarks among ``ready`` (tracked, with a depth) that this frame at ``stamp`` (s) reports."""
        o = self.options
        if o.msckf_period <= 0.0 or len(ready) == 0:
            return ready
        slam = np.zeros(len(ready), dtype=bool)
        slam[np.lexsort((self._priority[ready], self._track_start[ready]))[: o.slam_points]] = True
        due = ~slam & (self._next_report[ready] <= stamp)
        self._next_report[ready[due]] = stamp + o.msckf_period
        return ready[slam | due]

    def _estimates(self, idx: np.ndarray, cam: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Noisy positions ``(K, 3)`` and depth standard deviations ``(K,)`` of landmarks ``idx``."""
        o = self.options
        truth = self.landmarks[idx]
        ray = truth - cam
        depth = np.linalg.norm(ray, axis=1)
        unit = ray / np.maximum(depth, 1e-12)[:, None]
        f = self.camera.fx
        sigma_rho = o.pixel_noise / (f * np.maximum(self._baseline[idx], 1e-9))
        rho = 1.0 / depth + self._depth_z[idx] * sigma_rho
        est_depth = 1.0 / np.maximum(rho, 1.0 / (10.0 * o.max_range))
        sigma_depth = depth * depth * sigma_rho
        lateral = self._lateral_z[idx] - (self._lateral_z[idx] * unit).sum(axis=1, keepdims=True) * unit
        positions = cam + unit * est_depth[:, None] + lateral * (o.lateral_noise / f * depth)[:, None]
        return positions, sigma_depth

    # --- odometry and drift ----------------------------------------------------------------------------

    def odometry(self, state: MulticopterState) -> Odometry:
        """The VIO's odometry for the true ``state`` (same drift as the point frames)."""
        self._advance_drift(state.stamp)
        drift = self.drift()
        body_rates = state.attitude.T @ np.array([0.0, 0.0, state.yaw_rate])
        t = max(state.stamp, 0.0)
        cov = np.zeros((6, 6))
        cov[:3, :3] = np.eye(3) * (1e-4 + self.options.drift_position**2 * t)
        cov[3:, 3:] = np.eye(3) * (1e-6 + self.options.drift_yaw**2 * t)
        return Odometry(
            stamp=state.stamp,
            T_world_body=drift @ state.T_world_body(),
            velocity=drift.rotation @ state.velocity,
            angular_velocity=body_rates,
            pose_covariance=cov,
        )

    def drift(self) -> RigidTransform:
        """``T_vio_world``: the estimator's world frame against the true one (identity without drift)."""
        return RigidTransform.from_yaw(self._drift_yaw, self._drift_t)

    def _advance_drift(self, stamp: float) -> None:
        o = self.options
        if not math.isfinite(stamp):
            return
        if self._drift_stamp is None:
            self._drift_stamp = stamp
            return
        dt = stamp - self._drift_stamp
        if dt <= 0.0:
            return
        self._drift_stamp = stamp
        if o.drift_position > 0.0:
            self._drift_t = self._drift_t + o.drift_position * math.sqrt(dt) * self._drift_rng.standard_normal(3)
        if o.drift_yaw > 0.0:
            self._drift_yaw += o.drift_yaw * math.sqrt(dt) * float(self._drift_rng.standard_normal())


def _rank_within(groups: np.ndarray) -> np.ndarray:
    """For each element, how many earlier elements share its group (0 for the first of each group)."""
    order = np.argsort(groups, kind="stable")
    sorted_groups = groups[order]
    first = np.r_[0, np.flatnonzero(np.diff(sorted_groups)) + 1]
    counts = np.diff(np.r_[first, len(groups)])
    rank = np.empty(len(groups), dtype=np.int64)
    rank[order] = np.arange(len(groups)) - np.repeat(first, counts)
    return rank
