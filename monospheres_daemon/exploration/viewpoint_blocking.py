"""Explored viewpoint blocking (VPB, Section V-C): no new viewpoints next to visited ones.

With motion-based depth, textureless surfaces never yield points and keep spawning frontiers that no
viewpoint can uncover. Once a viewpoint has been visited, candidates closer than ``distance`` (m)
whose heading differs from it by less than ``heading`` (rad) are refused, so the vehicle stops
returning there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from monospheres_daemon.geometry import BoolArray, FloatArray, wrap_angle


@dataclass(frozen=True)
class Viewpoint:
    """An exploration goal pose: ``position`` ``(3,)`` world (m) and ``heading`` (world yaw, rad)."""

    position: FloatArray
    heading: float


class ViewpointBlocking:
    """The set of visited viewpoints and the test whether a candidate lies in their blocked region."""

    def __init__(self, distance: float, heading: float) -> None:
        self.distance = distance
        self.heading = heading
        self._positions = np.zeros((0, 3))
        self._headings = np.zeros(0)
        self._tree: cKDTree | None = None

    def __len__(self) -> int:
        return len(self._headings)

    @property
    def viewpoints(self) -> tuple[Viewpoint, ...]:
        return tuple(Viewpoint(p.copy(), float(h)) for p, h in zip(self._positions, self._headings, strict=True))

    def add(self, viewpoint: Viewpoint) -> bool:
        """Block around ``viewpoint``; a non-finite pose is refused (returns ``False``)."""
        p = np.asarray(viewpoint.position, dtype=np.float64).reshape(-1)
        if p.shape != (3,) or not (np.isfinite(p).all() and np.isfinite(viewpoint.heading)):
            return False
        self._positions = np.vstack([self._positions, p[None]])
        self._headings = np.append(self._headings, float(viewpoint.heading))
        self._tree = None
        return True

    def blocked(self, positions: FloatArray, headings: FloatArray) -> BoolArray:
        """Whether each of ``(N, 3)`` positions with ``(N,)`` headings lies in a blocked region."""
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        out = np.zeros(len(p), dtype=bool)
        if len(self) == 0 or len(p) == 0:
            return out
        if self._tree is None:
            self._tree = cKDTree(self._positions)
        pairs = cKDTree(p).sparse_distance_matrix(self._tree, self.distance, output_type="ndarray")
        near = pairs[pairs["v"] < self.distance]
        turn = np.abs(wrap_angle(np.asarray(headings, dtype=np.float64)[near["i"]] - self._headings[near["j"]]))
        out[near["i"][turn < self.heading]] = True
        return out
