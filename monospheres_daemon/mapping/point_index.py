"""A growing set of 3D points with deletions and KD-tree queries whose cost stays bounded as it grows.

Points get stable slot indices. Queries search a large KD-tree built over the points alive at its last
rebuild plus a small KD-tree over the points added since, and drop deleted slots. The large tree is
rebuilt only when the recent part or the deleted part grows past a fraction of it, so the rebuild cost
is amortised over many updates.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from monospheres_daemon.geometry import BoolArray, FloatArray

IntArray = NDArray[np.int64]

_EMPTY = np.zeros(0, dtype=np.int64)


class PointIndex:
    """Points in slots ``0..size-1``; deleted slots stay deleted (slots are never reused)."""

    def __init__(self, min_recent: int = 512, rebuild_fraction: float = 0.25) -> None:
        self._pos = np.zeros((1024, 3))
        self._alive = np.zeros(1024, dtype=bool)
        self._n = 0
        self._min_recent = min_recent
        self._fraction = rebuild_fraction
        self._main: cKDTree | None = None
        self._main_ids = _EMPTY
        self._main_dead = 0
        self._n_main_end = 0
        self._recent: cKDTree | None = None
        self._recent_ids = _EMPTY
        self._recent_dirty = False
        self._count = 0

    def __len__(self) -> int:
        return self._count

    @property
    def size(self) -> int:
        """Number of slots (alive or deleted)."""
        return self._n

    @property
    def positions(self) -> FloatArray:
        """``(size, 3)`` view of every slot's position."""
        return self._pos[: self._n]

    @property
    def alive(self) -> BoolArray:
        """``(size,)`` view of which slots hold a point."""
        return self._alive[: self._n]

    def alive_ids(self) -> IntArray:
        return np.nonzero(self._alive[: self._n])[0]

    def add(self, points: FloatArray) -> IntArray:
        """Append points; returns their slots."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        need = self._n + len(p)
        if need > len(self._pos):
            cap = max(need, 2 * len(self._pos))
            pos = np.zeros((cap, 3))
            pos[: self._n] = self._pos[: self._n]
            alive = np.zeros(cap, dtype=bool)
            alive[: self._n] = self._alive[: self._n]
            self._pos, self._alive = pos, alive
        ids = np.arange(self._n, need, dtype=np.int64)
        self._pos[ids] = p
        self._alive[ids] = True
        self._n = need
        self._count += len(ids)
        if len(ids):
            self._recent_dirty = True
        return ids

    def remove(self, ids: IntArray) -> None:
        ids = np.unique(np.asarray(ids, dtype=np.int64))
        ids = ids[self._alive[ids]]
        self._alive[ids] = False
        self._count -= len(ids)
        self._main_dead += int((ids < self._n_main_end).sum())

    def _refresh(self) -> None:
        n_recent = self._n - self._n_main_end
        n_main = len(self._main_ids)
        if n_recent > max(self._min_recent, self._fraction * n_main) or self._main_dead > self._fraction * max(
            n_main, self._min_recent
        ):
            self._main_ids = self.alive_ids()
            self._main = cKDTree(self._pos[self._main_ids]) if len(self._main_ids) else None
            self._n_main_end = self._n
            self._main_dead = 0
            self._recent, self._recent_ids, self._recent_dirty = None, _EMPTY, False
        elif self._recent_dirty:
            ids = np.arange(self._n_main_end, self._n, dtype=np.int64)
            self._recent_ids = ids[self._alive[ids]]
            self._recent = cKDTree(self._pos[self._recent_ids]) if len(self._recent_ids) else None
            self._recent_dirty = False

    def _trees(self) -> list[tuple[cKDTree, IntArray]]:
        self._refresh()
        return [(t, i) for t, i in ((self._main, self._main_ids), (self._recent, self._recent_ids)) if t is not None]

    def query_ball(self, points: FloatArray, radius: float | FloatArray) -> tuple[IntArray, IntArray]:
        """All (query index, slot) pairs of alive points within ``radius`` (scalar or per query) of ``points``."""
        q, s, _ = self.query_ball_distances(points, radius)
        return q, s

    def query_ball_distances(
        self, points: FloatArray, radius: float | FloatArray
    ) -> tuple[IntArray, IntArray, FloatArray]:
        """:meth:`query_ball` with the distance (m) of each pair."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(p),))
        if len(p) == 0:
            return _EMPTY, _EMPTY, np.zeros(0)
        queries = cKDTree(p)
        qs, ss, ds = [], [], []
        for tree, ids in self._trees():
            m = queries.sparse_distance_matrix(tree, float(r.max()), output_type="ndarray")
            i, v = m["i"].astype(np.int64), m["v"]
            s = ids[m["j"]]
            keep = (v <= r[i]) & self._alive[s]
            qs.append(i[keep])
            ss.append(s[keep])
            ds.append(v[keep])
        if not qs:
            return _EMPTY, _EMPTY, np.zeros(0)
        return np.concatenate(qs), np.concatenate(ss), np.concatenate(ds)

    def nearest(self, points: FloatArray, upper: float = np.inf, k: int = 8) -> tuple[FloatArray, IntArray]:
        """Distance to and slot of the nearest alive point per query (``inf`` and -1 if none within ``upper``).

        Each tree is asked for the ``k`` nearest points; queries whose ``k`` nearest are all deleted ask
        again for eight times as many, until an alive point or fewer than asked for is found.
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        best = np.full(len(p), np.inf)
        slot = np.full(len(p), -1, dtype=np.int64)
        if len(p) == 0:
            return best, slot
        for tree, ids in self._trees():
            rows = np.arange(len(p))
            kk = min(max(k, 1), tree.n)
            while len(rows):
                d, j = tree.query(p[rows], k=kk, distance_upper_bound=upper)
                d, j = d.reshape(len(rows), kk), j.reshape(len(rows), kk)
                found = j < tree.n
                s = np.where(found, ids[np.minimum(j, tree.n - 1)], -1)
                ok = found & self._alive[np.maximum(s, 0)]
                d = np.where(ok, d, np.inf)
                col = d.argmin(axis=1)
                r = np.arange(len(rows))
                dmin = d[r, col]
                better = dmin < best[rows]
                best[rows[better]] = dmin[better]
                slot[rows[better]] = s[r, col][better]
                if kk >= tree.n:
                    break
                rows = rows[found.all(axis=1) & ~ok.any(axis=1)]
                kk = min(8 * kk, tree.n)
        return best, slot
