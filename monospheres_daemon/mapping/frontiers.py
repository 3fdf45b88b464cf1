"""Frontier points sampled on the free-space polyhedron (Section V-A of the paper).

A frontier is a point on the surface of P_f that lies outside every sphere but near the sphere
surfaces, not too close to obstacle points yet not in textureless space far from all of them, and
spaced from other frontiers. Frontiers around each update's visible region are re-checked every update.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from monospheres_daemon.geometry import BoolArray, FloatArray
from monospheres_daemon.mapping.obstacle_points import ObstaclePoints
from monospheres_daemon.mapping.options import MappingOptions
from monospheres_daemon.mapping.polyhedron import FreeSpacePolyhedron
from monospheres_daemon.mapping.sphere_graph import SphereGraph


@dataclass(frozen=True)
class FrontierUpdate:
    added: int
    deleted: int


class Frontiers:
    """The frontier set (world frame, m)."""

    def __init__(self, options: MappingOptions) -> None:
        self.options = options
        self.points: FloatArray = np.zeros((0, 3))

    def __len__(self) -> int:
        return len(self.points)

    def _search_radius(self, spheres: SphereGraph) -> float:
        return spheres.max_radius() + self.options.frontier_band_max * self.options.r_min

    def valid(self, points: FloatArray, spheres: SphereGraph, obstacles: ObstaclePoints) -> BoolArray:
        """The frontier criteria, without the spacing between frontiers."""
        o = self.options
        gap = spheres.distance_to_surfaces(points, self._search_radius(spheres))
        in_band = (gap > 0) & (gap >= o.frontier_band_min * o.r_min) & (gap <= o.frontier_band_max * o.r_min)
        band = np.nonzero(in_band)[0]
        d_obs, _ = obstacles.index.nearest(points[band], upper=o.frontier_max_obstacle_distance)
        in_band[band] = (d_obs > o.frontier_obstacle_clearance) & np.isfinite(d_obs)
        return in_band

    def update(
        self,
        polyhedron: FreeSpacePolyhedron,
        spheres: SphereGraph,
        obstacles: ObstaclePoints,
        rng: np.random.Generator,
    ) -> FrontierUpdate:
        """Re-check frontiers near ``polyhedron`` and add new ones sampled on its surface."""
        o = self.options
        margin = self._search_radius(spheres)
        lo, hi = polyhedron.lo - margin, polyhedron.hi + margin
        near = ((self.points >= lo) & (self.points <= hi)).all(axis=1)
        idx = np.nonzero(near)[0]
        cand = polyhedron.sample_surface(rng, o.frontier_samples_per_update)
        ok = self.valid(np.concatenate([self.points[idx], cand], axis=0), spheres, obstacles)
        bad = idx[~ok[: len(idx)]]
        cand = cand[ok[len(idx) :]]
        kept = np.delete(self.points, bad, axis=0)
        if len(cand) and len(kept):
            local = kept[((kept >= lo) & (kept <= hi)).all(axis=1)]
            if len(local):
                d, _ = cKDTree(local).query(cand, k=1, distance_upper_bound=o.frontier_resolution)
                cand = cand[~np.isfinite(d)]
        if len(cand) > 1:
            pairs = cKDTree(cand).query_pairs(o.frontier_resolution, output_type="ndarray")
            if len(pairs):
                cand = np.delete(cand, np.unique(pairs.max(axis=1)), axis=0)
        self.points = np.concatenate([kept, cand], axis=0)
        return FrontierUpdate(added=len(cand), deleted=len(bad))
