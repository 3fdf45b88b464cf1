"""Obstacle points X_map with distance-based obstacle filtering (DBOF, Section IV-C of the paper).

Each point keeps d_m, the smallest distance (m) it has been observed from; a small d_m means an
accurate point. Points inside the free-space polyhedron are deleted only if seen from close enough,
and within the resolution xi the more accurate point wins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from monospheres_daemon.geometry import FloatArray
from monospheres_daemon.mapping.point_index import IntArray, PointIndex
from monospheres_daemon.mapping.polyhedron import FreeSpacePolyhedron


@dataclass(frozen=True)
class FreeSpaceResult:
    """Outcome of :meth:`ObstaclePoints.apply_free_space`."""

    deleted: int
    protected: FloatArray  # (P, 3) X_p: map points inside P_f that were kept


@dataclass(frozen=True)
class InsertResult:
    """Outcome of :meth:`ObstaclePoints.insert`."""

    added: int
    replaced: int  # map points deleted because a new point within xi was seen from closer


class ObstaclePoints:
    """The obstacle point set X_map (world frame, m) with per-point d_m (m)."""

    def __init__(self, xi: float, alpha: float, dbof_enabled: bool = True) -> None:
        self.xi = xi
        self.alpha = alpha
        self.dbof_enabled = dbof_enabled
        self.index = PointIndex()
        self._dm = np.zeros(1024)

    def __len__(self) -> int:
        return len(self.index)

    def arrays(self) -> tuple[FloatArray, FloatArray]:
        """Copies of the alive points ``(M, 3)`` and their d_m ``(M,)``."""
        ids = self.index.alive_ids()
        return self.index.positions[ids].copy(), self._dm[ids].copy()

    def in_box(self, lo: FloatArray, hi: FloatArray) -> IntArray:
        """Slots of alive points inside the axis-aligned box ``[lo, hi]``."""
        centre = 0.5 * (lo + hi)
        _, slots = self.index.query_ball(centre[None, :], float(np.linalg.norm(hi - lo)) / 2 + 1e-9)
        p = self.index.positions[slots]
        return slots[((p >= lo) & (p <= hi)).all(axis=1)]

    def apply_free_space(self, real: FreeSpacePolyhedron | None, full: FreeSpacePolyhedron | None) -> FreeSpaceResult:
        """Delete map points that ``real`` (P_f of the SLAM points) shows to be free, protect the rest.

        Points within ``xi`` in front of F_d count as on the surface, not inside. A point in ``real`` is
        deleted iff ``|x - p_cam| < alpha * d_m`` (every point in ``real`` when DBOF is off). ``full``
        (P_f including OVDE virtual points) never deletes; points in either polyhedron that are kept are
        returned as the protected points X_p.
        """
        polys = [p for p in (real, full) if p is not None]
        if not polys:
            return FreeSpaceResult(0, np.zeros((0, 3)))
        lo = np.min([p.lo for p in polys], axis=0)
        hi = np.max([p.hi for p in polys], axis=0)
        slots = self.in_box(lo, hi)
        x = self.index.positions[slots]
        in_real = real.contains(x, self.xi) if real is not None else np.zeros(len(slots), dtype=bool)
        in_full = full.contains(x, self.xi) if full is not None else np.zeros(len(slots), dtype=bool)
        if self.dbof_enabled and real is not None:
            close = np.linalg.norm(x - real.camera_position, axis=1) < self.alpha * self._dm[slots]
            delete = in_real & close
        else:
            delete = in_real
        self.index.remove(slots[delete])
        return FreeSpaceResult(int(delete.sum()), x[(in_real | in_full) & ~delete])

    def insert(self, points: FloatArray, distances: FloatArray) -> InsertResult:
        """Add new points observed from ``distances`` (m), keeping only the most accurate within ``xi``.

        A new point is dropped if a map point within ``xi`` has a smaller or equal d_m (ties keep the
        older point) or if a kept new point within ``xi`` was seen from closer (new points are taken
        greedily from the closest); a map point is deleted if a new point within ``xi`` has a smaller d_m.
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(distances, dtype=np.float64).reshape(-1)
        if len(p) == 0:
            return InsertResult(0, 0)
        q, s = self.index.query_ball(p, self.xi)
        dm = self._dm[s]
        keep = np.ones(len(p), dtype=bool)
        keep[q[dm <= d[q]]] = False
        if keep.sum() > 1:  # among new points, greedily from the closest one
            pairs = cKDTree(p).query_pairs(self.xi, output_type="ndarray")
            if len(pairs):
                both = np.vstack([pairs, pairs[:, ::-1]])
                both = both[np.argsort(both[:, 0], kind="stable")]
                bounds = np.searchsorted(both[:, 0], np.arange(len(p) + 1))
                for i in np.argsort(d, kind="stable").tolist():
                    if keep[i]:
                        keep[both[bounds[i] : bounds[i + 1], 1]] = False
        replaced = np.unique(s[dm > d[q]])
        self.index.remove(replaced)
        self._append(p[keep], d[keep])
        return InsertResult(int(keep.sum()), len(replaced))

    def _append(self, points: FloatArray, distances: FloatArray) -> None:
        ids = self.index.add(points)
        if len(ids) and ids[-1] >= len(self._dm):
            self._dm = np.resize(self._dm, max(ids[-1] + 1, 2 * len(self._dm)))
        self._dm[ids] = distances

    def restore(self, points: FloatArray, distances: FloatArray) -> None:
        """Load points and d_m as they are (no filtering), e.g. from a saved map."""
        self._append(np.asarray(points, dtype=np.float64).reshape(-1, 3), np.asarray(distances, dtype=np.float64))
