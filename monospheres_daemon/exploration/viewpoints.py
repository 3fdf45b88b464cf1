"""Exploration viewpoint sampling (Section V-A): poses in reachable free space that face frontiers.

Candidates are drawn only from spheres reachable from the vehicle in the sphere graph, at positions
inside their free balls shrunk by ``viewpoint_margin`` (the vehicle fits there with room to spare: a
sphere bounded by a sparsely textured wall can reach up to the wall), and biased towards frontiers:
each sample picks a frontier (the *anchor*), one of the reachable spheres whose free ball comes within
``frontier_visibility_distance`` of it, a uniform position in that shrunk free ball (its centre when
the margin is larger than the ball), and the heading that faces the anchor. A candidate is valid if
it lies in the exploration bounds, outside the blocked regions, at least ``min_viewpoint_distance``
from the vehicle, and sees at least ``min_frontiers_per_viewpoint`` frontiers: within
``frontier_visibility_distance`` and inside the horizontal (``viewpoint_fov``) and vertical
(``viewpoint_vertical_fov``) field of view about its heading. Visibility ignores occlusion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from monospheres_daemon.exploration.options import ExplorationOptions
from monospheres_daemon.exploration.sphere_graph_planner import GraphSearch, SphereGraph
from monospheres_daemon.exploration.viewpoint_blocking import Viewpoint, ViewpointBlocking
from monospheres_daemon.geometry import BoolArray, Box, FloatArray, wrap_angle

IntArray = NDArray[np.int64]

#: Reachable spheres considered around each anchor frontier.
SPHERES_PER_ANCHOR = 8


@dataclass(frozen=True)
class ViewpointCandidates:
    """Valid candidate viewpoints of one planning iteration.

    Attributes:
        positions: ``(N, 3)`` world (m).
        headings: ``(N,)`` world yaw (rad).
        spheres: ``(N,)`` graph index of the reachable sphere each position lies in.
        frontiers_seen: ``(N,)`` frontiers in view.
    """

    positions: FloatArray
    headings: FloatArray
    spheres: IntArray
    frontiers_seen: IntArray

    def __len__(self) -> int:
        return len(self.headings)

    def select(self, mask: BoolArray | IntArray) -> ViewpointCandidates:
        return ViewpointCandidates(self.positions[mask], self.headings[mask], self.spheres[mask],
                                   self.frontiers_seen[mask])

    def viewpoint(self, k: int) -> Viewpoint:
        return Viewpoint(self.positions[k].copy(), float(self.headings[k]))

    @staticmethod
    def empty() -> ViewpointCandidates:
        return ViewpointCandidates(np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64),
                                   np.zeros(0, dtype=np.int64))


def count_visible_frontiers(
    positions: FloatArray,
    headings: FloatArray,
    frontier_tree: cKDTree,
    frontiers: FloatArray,
    options: ExplorationOptions,
) -> IntArray:
    """Frontiers within range and field of view of each of ``(N, 3)`` positions with ``(N,)`` yaws."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    counts = np.zeros(len(p), dtype=np.int64)
    if len(p) == 0 or len(frontiers) == 0:
        return counts
    rng = options.frontier_visibility_distance
    pairs = cKDTree(p).sparse_distance_matrix(frontier_tree, rng, output_type="ndarray")
    pairs = pairs[(pairs["v"] <= rng) & (pairs["v"] > 0.0)]
    i = pairs["i"]
    delta = frontiers[pairs["j"]] - p[i]
    bearing = np.arctan2(delta[:, 1], delta[:, 0])
    elevation = np.arctan2(delta[:, 2], np.hypot(delta[:, 0], delta[:, 1]))
    seen = (np.abs(wrap_angle(bearing - np.asarray(headings)[i])) <= options.viewpoint_fov / 2.0) & (
        np.abs(elevation) <= options.viewpoint_vertical_fov / 2.0
    )
    return np.bincount(i[seen], minlength=len(p)).astype(np.int64)


def sample_viewpoints(
    graph: SphereGraph,
    search: GraphSearch,
    frontiers: FloatArray,
    frontier_tree: cKDTree,
    anchors: IntArray,
    options: ExplorationOptions,
    bounds: Box,
    blocking: ViewpointBlocking | None,
    rng: np.random.Generator,
    region: tuple[FloatArray, float] | None = None,
    vehicle: FloatArray | None = None,
) -> ViewpointCandidates:
    """Sample ``options.viewpoint_samples`` candidates around the frontiers ``anchors`` (indices) and keep the valid.

    ``region`` = (centre, radius) additionally keeps only candidates within ``radius`` (m) of ``centre``;
    candidates closer than ``min_viewpoint_distance`` to ``vehicle`` are dropped (reaching them would
    give no translation, hence no parallax).
    """
    reachable = search.reachable
    if len(reachable) == 0 or len(anchors) == 0:
        return ViewpointCandidates.empty()
    count = options.viewpoint_samples
    anchor = frontiers[anchors[rng.integers(len(anchors), size=count)]]

    centers = graph.centers[reachable]
    free = graph.free_radii[reachable]
    k = min(SPHERES_PER_ANCHOR, len(reachable))
    reach = options.frontier_visibility_distance
    dist, idx = cKDTree(centers).query(anchor, k=k, distance_upper_bound=reach + float(free.max()))
    dist, idx = dist.reshape(count, k), idx.reshape(count, k)
    near = idx < len(reachable)
    near[near] = dist[near] < reach + free[idx[near]]
    pick = np.where(near, rng.random((count, k)), -1.0).argmax(axis=1)
    has = near[np.arange(count), pick]
    local = idx[np.arange(count), pick][has]
    anchor = anchor[has]

    direction = rng.normal(size=(len(local), 3))
    direction /= np.maximum(np.linalg.norm(direction, axis=1), 1e-12)[:, None]
    room = np.maximum(free[local] - options.viewpoint_margin, 0.0)
    depth = room * rng.random(len(local)) ** (1.0 / 3.0)
    positions = centers[local] + direction * depth[:, None]
    to_anchor = anchor - positions
    headings = np.arctan2(to_anchor[:, 1], to_anchor[:, 0])

    keep = bounds.contains(positions)
    if region is not None:
        keep &= np.linalg.norm(positions - np.asarray(region[0]), axis=1) <= region[1]
    if vehicle is not None:
        keep &= np.linalg.norm(positions - np.asarray(vehicle), axis=1) >= options.min_viewpoint_distance
    if blocking is not None:
        keep[keep] = ~blocking.blocked(positions[keep], headings[keep])
    positions, headings, spheres = positions[keep], headings[keep], reachable[local[keep]]
    seen = count_visible_frontiers(positions, headings, frontier_tree, frontiers, options)
    valid = seen >= options.min_frontiers_per_viewpoint
    return ViewpointCandidates(positions[valid], headings[valid], spheres[valid].astype(np.int64), seen[valid])
