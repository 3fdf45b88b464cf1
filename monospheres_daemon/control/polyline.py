"""A 3D path as a polyline parametrised by arc length (world ENU, metres)."""

from __future__ import annotations

import numpy as np

from monospheres_daemon.geometry import FloatArray

#: Consecutive waypoints closer than this are merged (m).
_MIN_SEGMENT = 1e-6


class Polyline:
    """Waypoints ``(K, 3)`` joined by straight segments; ``s`` is the arc length from the first one (m).

    Raises:
        ValueError: the waypoints are not a non-empty finite ``(K, 3)`` array.
    """

    def __init__(self, waypoints: FloatArray) -> None:
        w = np.asarray(waypoints, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] == 0:
            raise ValueError(f"path must be a non-empty (K, 3) array, got shape {w.shape}")
        if not np.isfinite(w).all():
            raise ValueError(f"path has {int((~np.isfinite(w)).any(axis=1).sum())} non-finite waypoints")
        keep = np.ones(len(w), dtype=bool)
        keep[1:] = np.linalg.norm(np.diff(w, axis=0), axis=1) > _MIN_SEGMENT
        self.points: FloatArray = w[keep]
        seg = np.diff(self.points, axis=0)
        self.segment_lengths: FloatArray = np.linalg.norm(seg, axis=1)
        self.directions: FloatArray = seg / np.maximum(self.segment_lengths, _MIN_SEGMENT)[:, None]
        self.cumulative: FloatArray = np.concatenate([[0.0], np.cumsum(self.segment_lengths)])

    @property
    def length(self) -> float:
        return float(self.cumulative[-1])

    @property
    def goal(self) -> FloatArray:
        return self.points[-1]

    def _segment(self, s: float) -> int:
        return int(np.clip(np.searchsorted(self.cumulative, s, side="right") - 1, 0, max(len(self.points) - 2, 0)))

    def point_at(self, s: float) -> FloatArray:
        """The point at arc length ``s`` (clamped to the path)."""
        if len(self.points) == 1:
            return self.points[0].copy()
        s = float(np.clip(s, 0.0, self.length))
        i = self._segment(s)
        return self.points[i] + self.directions[i] * (s - self.cumulative[i])

    def points_at(self, s: FloatArray) -> FloatArray:
        """Points ``(N, 3)`` at the arc lengths ``s`` ``(N,)`` (clamped to the path), vectorised."""
        q = np.clip(np.asarray(s, dtype=np.float64).reshape(-1), 0.0, self.length)
        return np.stack([np.interp(q, self.cumulative, self.points[:, k]) for k in range(3)], axis=1)

    def tangent_at(self, s: float) -> FloatArray:
        """Unit direction of the segment containing ``s``; zero for a one-point path."""
        if len(self.points) == 1:
            return np.zeros(3)
        return self.directions[self._segment(float(np.clip(s, 0.0, self.length)))].copy()

    def project(self, position: FloatArray, s_min: float = 0.0, s_max: float = np.inf) -> float:
        """Arc length of the point nearest to ``position`` among path points with ``s_min <= s <= s_max``."""
        if len(self.points) == 1:
            return 0.0
        s_min = float(np.clip(s_min, 0.0, self.length))
        s_max = float(np.clip(s_max, s_min, self.length))
        rel = np.asarray(position, dtype=np.float64).reshape(3) - self.points[:-1]
        t = np.einsum("ij,ij->i", rel, self.directions)
        s = np.clip(self.cumulative[:-1] + np.clip(t, 0.0, self.segment_lengths), s_min, s_max)
        i = np.clip(np.searchsorted(self.cumulative, s, side="right") - 1, 0, len(self.points) - 2)
        foot = self.points[i] + self.directions[i] * (s - self.cumulative[i])[:, None]
        return float(s[np.argmin(np.linalg.norm(foot - position, axis=1))])

    def turn_angles(self) -> FloatArray:
        """Turning angle at each interior waypoint ``(K - 2,)`` (rad, 0 = straight on)."""
        if len(self.directions) < 2:
            return np.zeros(0)
        cos = np.einsum("ij,ij->i", self.directions[:-1], self.directions[1:])
        return np.arccos(np.clip(cos, -1.0, 1.0))
