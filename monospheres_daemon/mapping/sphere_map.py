"""SphereMap: one synchronous map update per VIO frame (Section IV of the paper), plus save and load.

Pipeline per frame: filter the points -> depth mesh F_d -> OVDE virtual points -> free-space polyhedra
(SLAM points only, and with virtual points; both end ``depth_shrink`` of their depth short of the mesh
points) -> DBOF on the obstacle points -> sphere radii update and new spheres -> graph edges and
redundancy -> frontiers. All work is bounded by the visible region.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from monospheres_daemon.geometry import BoolArray, FloatArray, RigidTransform
from monospheres_daemon.mapping.depth_mesh import DepthMesh, build_depth_mesh
from monospheres_daemon.mapping.frontiers import Frontiers
from monospheres_daemon.mapping.obstacle_points import ObstaclePoints
from monospheres_daemon.mapping.options import MappingOptions
from monospheres_daemon.mapping.ovde import VirtualDepth
from monospheres_daemon.mapping.polyhedron import FreeSpacePolyhedron
from monospheres_daemon.mapping.report import UpdateCounts, UpdateReport
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.mapping.sphere_graph import SphereGraph
from monospheres_daemon.mapping.sphere_passage import WAIST_MARGIN
from monospheres_daemon.vio import VioFrame

log = logging.getLogger(__name__)

#: Log the first bad frame of each kind, then every this many.
_LOG_EVERY = 100


class _StageTimer:
    """Accumulates wall time per stage (ms) from an injected clock."""

    def __init__(self, clock: Callable[[], float], out: dict[str, float]) -> None:
        self._clock = clock
        self._out = out
        self._last = clock()

    def lap(self, stage: str) -> None:
        now = self._clock()
        self._out[stage] = self._out.get(stage, 0.0) + (now - self._last) * 1e3
        self._last = now


def _pose_is_valid(T: RigidTransform) -> bool:
    if not T.is_finite():
        return False
    r = T.rotation
    return bool(np.allclose(r.T @ r, np.eye(3), atol=1e-4) and np.linalg.det(r) > 0)


class SphereMap:
    """The MonoSpheres map: free-space spheres + graph, obstacle points with d_m, frontiers (world frame, m).

    ``seed`` drives the sphere and frontier sampling; ``clock`` (seconds) is read only to time the
    update stages reported in :class:`UpdateReport`.
    """

    def __init__(self, options: MappingOptions, seed: int = 0, clock: Callable[[], float] = time.perf_counter) -> None:
        self.options = options
        self._clock = clock
        self._rng = np.random.default_rng(seed)
        self._obstacles = ObstaclePoints(options.xi, options.alpha, options.dbof_enabled)
        self._spheres = SphereGraph(options.vehicle_radius, WAIST_MARGIN)
        self._frontiers = Frontiers(options)
        self._ovde = VirtualDepth(options.ovde, options.gamma)
        self._version = 0
        self._stamp = 0.0
        self._bad_counts: dict[str, int] = {}

    @property
    def version(self) -> int:
        return self._version

    def _log_bad(self, kind: str, message: str) -> None:
        n = self._bad_counts.get(kind, 0)
        self._bad_counts[kind] = n + 1
        if n % _LOG_EVERY == 0:
            log.warning("%s (%d so far)", message, n + 1)

    # --- the update ------------------------------------------------------------------------------

    def update(self, frame: VioFrame) -> UpdateReport:
        """Integrate one frame. Bad points are dropped and counted; a frame with a bad pose is skipped."""
        report = UpdateReport(stamp=float(frame.stamp))
        timer = _StageTimer(self._clock, report.timings_ms)
        c = report.counts
        c.input_points = len(frame)
        if not (np.isfinite(frame.stamp) and _pose_is_valid(frame.T_world_cam)):
            report.skipped, report.reason = True, "non-finite or invalid camera pose"
            self._log_bad("pose", f"mapping: skipped frame at {frame.stamp}: {report.reason}")
            self._fill_sizes(report)
            return report
        T = frame.T_world_cam
        stable_cam, stable_held, tracked_cam = self._filter_points(frame, c)
        timer.lap("filter")

        shrink = 1.0 - self.options.depth_shrink
        mesh_cam = self._mesh_points(stable_cam, stable_held, frame, c) * shrink
        real_mesh = build_depth_mesh(mesh_cam, frame.camera)
        if real_mesh is None and len(mesh_cam) >= 3:
            c.degenerate_triangulation += 1
            self._log_bad("degenerate", "mapping: degenerate triangulation (collinear or duplicate pixels)")
        c.mesh_points = 0 if real_mesh is None else len(real_mesh.points_cam)
        timer.lap("mesh")

        virtual_cam = self._ovde.virtual_points(T, frame.camera, tracked_cam, real_mesh, self._mapped_near(T))
        full_mesh: DepthMesh | None = real_mesh
        if len(virtual_cam):
            base = real_mesh.points_cam if real_mesh is not None else np.zeros((0, 3))
            flags = np.r_[np.zeros(len(base), dtype=bool), np.ones(len(virtual_cam), dtype=bool)]
            full_mesh = build_depth_mesh(np.vstack([base, virtual_cam * shrink]), frame.camera, flags)
            if full_mesh is None:
                full_mesh = real_mesh
            else:
                c.virtual_points_used = int(full_mesh.virtual.sum())
        self._ovde.observe(T)
        timer.lap("ovde")

        real = FreeSpacePolyhedron(real_mesh, T, frame.camera) if real_mesh is not None else None
        full = real if full_mesh is real_mesh else FreeSpacePolyhedron(full_mesh, T, frame.camera)
        timer.lap("polyhedron")

        free = self._obstacles.apply_free_space(real, full)
        stable_world = T.apply(stable_cam)
        inserted = self._obstacles.insert(stable_world, np.linalg.norm(stable_cam, axis=1))
        c.obstacle_points_deleted = free.deleted + inserted.replaced
        c.obstacle_points_protected = len(free.protected)
        c.obstacle_points_added = inserted.added
        timer.lap("dbof")

        constraints = np.vstack([stable_world, free.protected])
        touched = self._update_spheres(full, constraints, c)
        timer.lap("spheres")

        self._spheres.update_edges(touched)
        c.spheres_redundant = self._spheres.prune_redundant(touched, self.options.redundancy_factor)
        timer.lap("graph")

        if full is not None:
            fu = self._frontiers.update(full, self._spheres, self._obstacles, self._rng)
            c.frontiers_added, c.frontiers_deleted = fu.added, fu.deleted
        timer.lap("frontiers")

        self._version += 1
        self._stamp = float(frame.stamp)
        self._fill_sizes(report)
        return report

    def _filter_points(self, frame: VioFrame, c: UpdateCounts) -> tuple[FloatArray, BoolArray, FloatArray]:
        """Camera-frame stable points, which of them are held (see :meth:`_mesh_points`), and all tracked
        points in front (for the OVDE veto)."""
        o = self.options
        pos, q, held = frame.positions, frame.quality, frame.held
        finite = np.isfinite(pos).all(axis=1) & ~np.isnan(q)
        c.dropped_nonfinite = int((~finite).sum())
        if c.dropped_nonfinite:
            self._log_bad("nonfinite", f"mapping: dropped {c.dropped_nonfinite} non-finite points")
        pos, q, held = pos[finite], q[finite], held[finite]
        if len(pos) > o.max_points_per_frame:
            best = np.sort(np.argsort(q, kind="stable")[: o.max_points_per_frame])
            c.truncated = len(pos) - len(best)
            self._log_bad("truncated", f"mapping: frame cut from {len(pos)} to {len(best)} points")
            pos, q, held = pos[best], q[best], held[best]
        p_cam = frame.T_world_cam.inverse().apply(pos)
        uv, valid = frame.camera.project(p_cam)
        c.dropped_behind_camera = int((~valid).sum())
        in_image = valid & frame.camera.in_image(uv)
        c.dropped_outside_image = int((valid & ~in_image).sum())
        tracked = p_cam[in_image]
        q, held = q[in_image], held[in_image]
        stable = q < o.gamma
        c.dropped_unstable = int((~stable).sum())
        near = np.linalg.norm(tracked, axis=1) <= o.max_new_point_distance
        c.dropped_too_far = int((stable & ~near).sum())
        keep = stable & near
        c.held_points = int((keep & held).sum())
        return tracked[keep], held[keep], tracked

    def _mesh_points(self, stable_cam: FloatArray, held: BoolArray, frame: VioFrame, c: UpdateCounts) -> FloatArray:
        """The stable points that span the depth mesh: the measured ones, and the held ones not hidden.

        A held point is hidden if it lies behind the depth mesh of the measured points by more than
        ``held_hidden_margin`` (or 10 % of the mesh depth): a nearer surface has come between it and the
        camera, and as a vertex it would open free space through that surface. Held points are kept
        otherwise (most are still in sight, and without them the mesh misses near surfaces), and all of
        them when the measured points span no mesh.
        """
        if not held.any():
            return stable_cam
        measured = build_depth_mesh(stable_cam[~held], frame.camera)
        if measured is None:
            return stable_cam
        held_cam = stable_cam[held]
        distance = np.linalg.norm(held_cam, axis=1)
        depth = measured.depth_along_rays(held_cam / distance[:, None], frame.camera)  # -inf off the mesh
        hidden = np.isfinite(depth) & (distance > depth + np.maximum(self.options.held_hidden_margin, 0.1 * depth))
        c.held_hidden = int(hidden.sum())
        keep = ~held
        keep[held] = ~hidden
        return stable_cam[keep]

    def _mapped_near(self, T_world_cam: RigidTransform) -> FloatArray:
        """The map's obstacle points within OVDE's virtual distance of the camera, in the camera frame."""
        if not self.options.ovde.enabled or len(self._obstacles) == 0:
            return np.zeros((0, 3))
        _, slots = self._obstacles.index.query_ball(T_world_cam.translation[None, :], self.options.ovde.distance)
        return T_world_cam.inverse().apply(self._obstacles.index.positions[slots])

    def _update_spheres(self, poly: FreeSpacePolyhedron | None, constraints: FloatArray, c: UpdateCounts) -> np.ndarray:
        """Eq. (3) for nearby spheres, deletion below r_min, and new spheres sampled in ``poly``.

        ``constraints`` are X_in and X_p; returns the slots of spheres whose radius changed or that were added.
        """
        o = self.options
        sph = self._spheres
        if poly is None and len(constraints) == 0:
            return np.zeros(0, dtype=np.int64)
        tree = cKDTree(constraints) if len(constraints) else None

        def point_clearance(x: FloatArray) -> FloatArray:
            if tree is None or len(x) == 0:
                return np.full(len(x), np.inf)
            return tree.query(x, k=1, distance_upper_bound=o.r_max)[0]

        if poly is not None:
            lo, hi = poly.lo, poly.hi
        else:
            lo, hi = constraints.min(axis=0), constraints.max(axis=0)
        grow = sph.max_radius()
        slots = sph.in_box(lo - grow, hi + grow)
        r_old = sph.radii(slots)
        centres = sph.centres(slots)
        clearance = point_clearance(centres)
        r_new = np.minimum(r_old, clearance)
        if poly is not None:
            # Only spheres inside P_f with r_new >= r_old can grow; outside, d(c, P_f) <= 0 changes nothing.
            may_grow = np.nonzero(r_new >= r_old)[0]
            may_grow = may_grow[poly.contains(centres[may_grow])]
            if len(may_grow):
                cap = np.minimum(clearance[may_grow], o.r_max)
                d_poly = poly.unsigned_distance(centres[may_grow], cap=cap, floor=r_old[may_grow])
                r_new[may_grow] = np.minimum(np.maximum(r_old[may_grow], d_poly), clearance[may_grow])
        r_new = np.minimum(r_new, o.r_max)
        changed = r_new != r_old
        dead = r_new < o.r_min
        sph.set_radii(slots[changed & ~dead], r_new[changed & ~dead])
        sph.remove(slots[dead])
        c.spheres_deleted = int(dead.sum())
        touched = [slots[changed & ~dead]]

        if poly is not None and o.new_spheres_per_update > 0:
            cand = poly.sample_interior(self._rng, o.new_spheres_per_update, o.max_sample_distance)
            d_pts = point_clearance(cand)
            keep = (d_pts > o.r_min) & poly.contains(cand)  # outside P_f the radius would be negative
            cand, d_pts = cand[keep], d_pts[keep]
            if len(cand):
                r = poly.unsigned_distance(cand, cap=np.minimum(d_pts, o.r_max), floor=o.r_min)
                big = np.nonzero(r > o.r_min)[0]
                clear, _ = self._obstacles.index.nearest(cand[big], upper=o.vehicle_radius)
                ok = big[~np.isfinite(clear)]
                ok = ok[~sph.redundant_next_to_existing(cand[ok], r[ok], o.redundancy_factor)]
                added = sph.add(cand[ok], r[ok])
                c.spheres_added = len(added)
                touched.append(added)
        return np.concatenate(touched)

    def _fill_sizes(self, report: UpdateReport) -> None:
        report.spheres = len(self._spheres)
        report.edges = self._spheres.n_edges
        report.obstacle_points = len(self._obstacles)
        report.frontiers = len(self._frontiers)

    # --- views and persistence -------------------------------------------------------------------

    def snapshot(self) -> MapSnapshot:
        """Copies of the current map arrays."""
        centres, radii, edges = self._spheres.arrays()
        points, dm = self._obstacles.arrays()
        return MapSnapshot(
            stamp=self._stamp,
            version=self._version,
            sphere_centers=centres,
            sphere_radii=radii,
            edges=edges,
            obstacle_points=points,
            obstacle_distances=dm,
            frontiers=self._frontiers.points.copy(),
        )

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the map to ``path`` (npz) atomically: a temporary file in the same directory, then rename."""
        s = self.snapshot()
        target = Path(path)
        poses = np.array([p.matrix() for p in self._ovde.poses]).reshape(-1, 4, 4)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(
                    f,
                    stamp=s.stamp,
                    version=s.version,
                    sphere_centers=s.sphere_centers,
                    sphere_radii=s.sphere_radii,
                    edges=s.edges,
                    obstacle_points=s.obstacle_points,
                    obstacle_distances=s.obstacle_distances,
                    frontiers=s.frontiers,
                    ovde_poses=poses,
                    rng_state=json.dumps(self._rng.bit_generator.state),
                )
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def load(
        cls, path: str | os.PathLike[str], options: MappingOptions, clock: Callable[[], float] = time.perf_counter
    ) -> SphereMap:
        """Read a map written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as z:
            m = cls(options, clock=clock)
            m._stamp = float(z["stamp"])
            m._version = int(z["version"])
            m._spheres.restore(z["sphere_centers"], z["sphere_radii"], z["edges"])
            m._obstacles.restore(z["obstacle_points"], z["obstacle_distances"])
            m._frontiers.points = np.asarray(z["frontiers"], dtype=np.float64).reshape(-1, 3)
            m._ovde.poses = [RigidTransform.from_matrix(p) for p in z["ovde_poses"]]
            m._rng.bit_generator.state = json.loads(str(z["rng_state"]))
        return m
