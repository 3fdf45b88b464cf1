"""Stable landmark ids and observation distances for point clouds that carry no ids.

OpenVINS publishes its SLAM and MSCKF points as plain xyz clouds. A point of the new cloud inherits the id of
the nearest point of the previous cloud within ``radius`` (one-to-one, nearest pairs first); the others get
fresh ids. Each id remembers the smallest camera distance it was observed from, which becomes the point's
quality (m) when the cloud has no variance field.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from monospheres_daemon.geometry import FloatArray


class LandmarkTracker:
    """Nearest-neighbour id association between consecutive clouds of one source.

    ``id_base`` offsets the ids so several sources (SLAM and MSCKF clouds) never share an id.
    """

    def __init__(self, radius: float, id_base: int = 0) -> None:
        self.radius = radius
        self._next_id = id_base
        self._positions = np.zeros((0, 3))
        self._ids = np.zeros(0, dtype=np.int64)
        self._distances = np.zeros(0)

    def reset(self) -> None:
        self._positions = np.zeros((0, 3))
        self._ids = np.zeros(0, dtype=np.int64)
        self._distances = np.zeros(0)

    def associate(self, positions: FloatArray, camera_position: FloatArray) -> tuple[np.ndarray, FloatArray]:
        """Ids ``(N,)`` and smallest observation distances ``(N,)`` (m) for world ``positions (N, 3)``."""
        n = len(positions)
        distance_now = np.linalg.norm(positions - camera_position, axis=1)
        ids = np.full(n, -1, dtype=np.int64)
        best = distance_now.copy()
        if n and len(self._positions) and self.radius > 0:
            d, j = cKDTree(self._positions).query(positions, distance_upper_bound=self.radius)
            hit = np.flatnonzero(np.isfinite(d))
            order = hit[np.argsort(d[hit], kind="stable")]
            _, first = np.unique(j[order], return_index=True)  # each old point goes to its nearest new point
            winners = order[first]
            ids[winners] = self._ids[j[winners]]
            best[winners] = np.minimum(best[winners], self._distances[j[winners]])
        fresh = ids < 0
        ids[fresh] = self._next_id + np.arange(int(fresh.sum()))
        self._next_id += int(fresh.sum())
        self._positions, self._ids, self._distances = positions.copy(), ids.copy(), best.copy()
        return ids, best

    def remember(self, positions: FloatArray, ids: np.ndarray, camera_position: FloatArray) -> FloatArray:
        """For clouds with their own ids: the smallest observation distance per point (m), tracked by id."""
        distance_now = np.linalg.norm(positions - camera_position, axis=1)
        best = distance_now.copy()
        if len(self._ids):
            order = np.argsort(self._ids)
            k = np.searchsorted(self._ids, ids, sorter=order)
            k = np.clip(k, 0, len(order) - 1)
            seen = self._ids[order[k]] == ids
            best[seen] = np.minimum(best[seen], self._distances[order[k[seen]]])
        self._positions, self._ids, self._distances = positions.copy(), ids.copy(), best.copy()
        return best
