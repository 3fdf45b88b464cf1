"""Shortest safe paths on the sphere graph (world frame, metres).

The vehicle's centre may be anywhere in a sphere shrunk by the vehicle radius (its *free ball*,
radius ``r_i - vehicle_radius``). Spheres with ``r_i < min_planning_radius`` are not used, and two
spheres are connected if their free balls overlap, so every route can be flown. Where that leaves the
graph in parts that the map's edges join through a sphere pair's waist (:mod:`sphere_passage`), the
widest such waist between each two parts is added as a chain of *waist balls* on the pair's line of
centres: graph nodes that lie inside the pair (snapshot index -1), so the free space stays a union of
free balls and every test below stays exact.

Edge cost (the SphereMap criterion, with the sign that prefers clearance)::

    cost_ij = d_ij * (1 + w * s_ij**2),   s_ij = max(0, 1 - min(r_i, r_j) / clearance_radius)

``d_ij`` is the centre distance, ``w = clearance_weight``. The penalty grows as the narrower sphere of
the pair gets smaller and vanishes for spheres of at least ``clearance_radius``, so a longer route
through wide spheres beats a shorter one through narrow spheres. The legs from the start and to the
goal cost their length times the same factor of the sphere they lie in.

One Dijkstra search from the start (``scipy.sparse.csgraph.dijkstra`` on a sparse graph) gives the
cost to every sphere; the next-best-view scoring reuses it, and routes to any goal are read off its
predecessor tree. A route's waypoints are the start, for each pair of consecutive spheres the middle
of the chord their free balls share on the line of centres, and the goal: every segment then lies in
one convex free ball. The route is then shortened by string pulling, keeping a shortcut only if an
exact segment test (:mod:`free_space`) proves it inside the free balls of the route's spheres, and its
segments steeper than ``max_path_slope`` are folded into zigzags inside the free balls
(:mod:`path_slope`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from monospheres_daemon.exploration.free_space import (
    TOLERANCE,
    as_points,
    as_values,
    points_in_balls,
    segments_in_balls,
)
from monospheres_daemon.exploration.options import ExplorationOptions
from monospheres_daemon.exploration.path_slope import limit_slope
from monospheres_daemon.geometry import BoolArray, FloatArray
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.mapping.sphere_passage import passable, waist, waist_balls

IntArray = NDArray[np.int64]

#: Waypoints ahead tried per string-pulling step (bounds the cost on long routes).
SHORTCUT_WINDOW = 24


@dataclass(frozen=True)
class PlannedPath:
    """A collision-free polyline for the vehicle's centre.

    Attributes:
        waypoints: ``(K, 3)`` world positions (m), first the start, last the goal.
        length: polyline length (m).
        cost: clearance-weighted graph cost of the sphere route, plus the length folding added (m).
        spheres: snapshot indices of the spheres the route passes, in order (-1 for a waist ball).
    """

    waypoints: FloatArray
    length: float
    cost: float
    spheres: IntArray


@dataclass(frozen=True)
class GraphSearch:
    """The result of one Dijkstra search from ``start``.

    Attributes:
        start: ``(3,)`` start position (m).
        costs: ``(N,)`` cost from the start to each graph node's centre; ``inf`` if unreachable.
        predecessors: ``(N + 1,)`` predecessor of each node (node ``N`` is the start), negative for none.
        yaw: the vehicle's heading at the start (rad, ENU), where folds of a steep first segment go first;
            ``None`` for none.
    """

    start: FloatArray
    costs: FloatArray
    predecessors: IntArray
    yaw: float | None = None

    @property
    def reachable(self) -> IntArray:
        """Graph indices of the spheres reachable from the start."""
        return np.flatnonzero(np.isfinite(self.costs))


class SphereGraph:
    """The usable spheres of one snapshot and their clearance-weighted graph.

    Sphere indices of this class are *graph indices* into the usable spheres, followed by the waist
    balls; ``index`` maps them back to snapshot indices (-1 for a waist ball). Malformed or non-finite
    spheres and malformed or out-of-range edges in the snapshot are dropped and counted in ``dropped``.
    """

    def __init__(self, snapshot: MapSnapshot, options: ExplorationOptions, vehicle_radius: float) -> None:
        centers = as_points(snapshot.sphere_centers)
        radii = as_values(snapshot.sphere_radii)
        n_all = len(centers) if len(radii) == len(centers) else 0
        mismatched = max(len(centers), len(radii)) - n_all
        centers, radii = centers[:n_all], radii[:n_all]
        finite = np.isfinite(centers).all(axis=1) & np.isfinite(radii)
        usable = finite & (radii >= options.min_planning_radius) & (radii - vehicle_radius > 0.0)
        index = np.flatnonzero(usable)
        centers, radii = centers[usable], radii[usable]

        local = np.full(n_all, -1, dtype=np.int64)
        local[index] = np.arange(len(index))
        raw = np.asarray(snapshot.edges)
        well_formed = raw.ndim == 2 and raw.shape[1] == 2 and np.issubdtype(raw.dtype, np.integer)
        edges = raw.astype(np.int64) if well_formed else np.zeros((0, 2), dtype=np.int64)
        in_range = ((edges >= 0) & (edges < n_all)).all(axis=1)
        malformed = 0 if well_formed or raw.size == 0 else max(len(raw), 1)
        self.dropped = int(mismatched + (~finite).sum() + (~in_range).sum() + malformed)
        edges = local[edges[in_range]]
        edges = edges[(edges >= 0).all(axis=1) & (edges[:, 0] != edges[:, 1])]
        d = np.linalg.norm(centers[edges[:, 0]] - centers[edges[:, 1]], axis=1)
        free = radii - vehicle_radius
        overlap = d < free[edges[:, 0]] + free[edges[:, 1]] - TOLERANCE
        waist_centers, waist_radii, waist_edges = _waist_chains(centers, radii, edges[overlap], edges[~overlap],
                                                                vehicle_radius)

        self.index: IntArray = np.concatenate([index, np.full(len(waist_radii), -1, dtype=np.int64)])
        self.centers: FloatArray = np.vstack([centers, waist_centers])
        self.radii: FloatArray = np.concatenate([radii, waist_radii])
        self.free_radii: FloatArray = self.radii - vehicle_radius
        self._shortcut_radii: FloatArray = np.maximum(self.free_radii - options.path_margin, 0.0)
        self.penalty: FloatArray = 1.0 + options.clearance_weight * _clearance(self.radii, options) ** 2
        self.tree = cKDTree(self.centers)
        self._max_free_radius = float(self.free_radii.max()) if len(self.free_radii) else 0.0
        self._max_slope = options.max_path_slope

        i, j = np.concatenate([edges[overlap], waist_edges]).T
        d = np.linalg.norm(self.centers[i] - self.centers[j], axis=1)
        s = _clearance(np.minimum(self.radii[i], self.radii[j]), options)
        w = np.maximum(d * (1.0 + options.clearance_weight * s**2), TOLERANCE)
        self._rows = np.concatenate([i, j])
        self._cols = np.concatenate([j, i])
        self._weights = np.concatenate([w, w])

    def __len__(self) -> int:
        return len(self.index)

    def containing(self, point: FloatArray) -> IntArray:
        """Graph indices of the spheres whose free ball contains ``point``."""
        p = np.asarray(point, dtype=np.float64).reshape(3)
        if len(self) == 0 or not np.isfinite(p).all():
            return np.zeros(0, dtype=np.int64)
        near = np.asarray(self.tree.query_ball_point(p, self._max_free_radius + TOLERANCE), dtype=np.int64)
        if len(near) == 0:
            return near
        inside = np.linalg.norm(self.centers[near] - p, axis=1) <= self.free_radii[near] + TOLERANCE
        return near[inside]

    def containment(self, points: FloatArray) -> tuple[IntArray, IntArray]:
        """``(point, sphere)`` index pairs: each of the ``(N, 3)`` points with each free ball containing it.

        Point indices are rows of ``points``, sphere indices graph indices; non-finite points are in none.
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        finite = np.flatnonzero(np.isfinite(p).all(axis=1))
        if len(self) == 0 or len(finite) == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        near = self.tree.query_ball_point(p[finite], self._max_free_radius + TOLERANCE)
        rows = np.repeat(finite, [len(c) for c in near])
        cols = np.concatenate([np.asarray(c, dtype=np.int64) for c in near])
        inside = np.linalg.norm(self.centers[cols] - p[rows], axis=1) <= self.free_radii[cols] + TOLERANCE
        return rows[inside], cols[inside]

    def search(self, start: FloatArray, yaw: float | None = None) -> GraphSearch | None:
        """Dijkstra from ``start`` (heading ``yaw``, rad) to every sphere; ``None`` if the start is in no free ball."""
        p = np.asarray(start, dtype=np.float64).reshape(3)
        first = self.containing(p)
        if len(first) == 0:
            return None
        n = len(self)
        leg = np.maximum(np.linalg.norm(self.centers[first] - p, axis=1) * self.penalty[first], TOLERANCE)
        graph = csr_matrix(
            (np.concatenate([self._weights, leg]),
             (np.concatenate([self._rows, np.full(len(first), n)]), np.concatenate([self._cols, first]))),
            shape=(n + 1, n + 1),
        )
        costs, predecessors = dijkstra(graph, directed=True, indices=n, return_predecessors=True)
        return GraphSearch(start=p, costs=costs[:n], predecessors=predecessors.astype(np.int64), yaw=yaw)

    def leg_costs(self, search: GraphSearch, points: FloatArray, spheres: IntArray) -> FloatArray:
        """Cost of reaching each of ``(N, 3)`` points through the sphere (graph index) it lies in."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return search.costs[spheres] + np.linalg.norm(p - self.centers[spheres], axis=1) * self.penalty[spheres]

    def route(self, search: GraphSearch, goal: FloatArray) -> PlannedPath | None:
        """The shortened path from the search's start to ``goal``; ``None`` if unreachable."""
        g = np.asarray(goal, dtype=np.float64).reshape(3)
        last = self.containing(g)
        if len(last) == 0:
            return None
        totals = self.leg_costs(search, np.repeat(g[None], len(last), axis=0), last)
        best = int(np.argmin(totals))
        if not np.isfinite(totals[best]):
            return None
        chain = [int(last[best])]
        n = len(self)
        while (prev := int(search.predecessors[chain[-1]])) != n:
            chain.append(prev)
        spheres = np.asarray(chain[::-1], dtype=np.int64)
        raw = np.vstack([search.start[None], self._transitions(spheres), g[None]])
        shortened = self._shorten(raw, spheres)
        waypoints = limit_slope(shortened, self.segments_free, self._max_slope, search.yaw)
        length = float(np.linalg.norm(np.diff(waypoints, axis=0), axis=1).sum())
        folding = length - float(np.linalg.norm(np.diff(shortened, axis=0), axis=1).sum())
        return PlannedPath(waypoints=waypoints, length=length, cost=float(totals[best]) + folding,
                           spheres=self.index[spheres])

    def path_is_free(self, waypoints: FloatArray) -> bool:
        """Whether every segment of the ``(K, 3)`` polyline lies in the union of the free balls."""
        w = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
        if len(w) == 0 or len(self) == 0 or not np.isfinite(w).all():
            return False
        if len(w) == 1:
            return bool(points_in_balls(w, self.centers, self.free_radii)[0])
        return bool(self.segments_free(w[:-1], w[1:]).all())

    def segments_free(self, starts: FloatArray, ends: FloatArray) -> BoolArray:
        """Whether each segment ``starts[k] -> ends[k]`` (``(N, 3)`` each) lies in the union of the free balls."""
        p0 = np.asarray(starts, dtype=np.float64).reshape(-1, 3)
        p1 = np.asarray(ends, dtype=np.float64).reshape(-1, 3)
        if len(p0) == 0 or len(self) == 0:
            return np.zeros(len(p0), dtype=bool)
        reach = np.linalg.norm(p1 - p0, axis=1) / 2.0 + self._max_free_radius + TOLERANCE
        near = self.tree.query_ball_point((p0 + p1) / 2.0, reach)
        candidates = np.unique(np.concatenate([np.asarray(c, dtype=np.int64) for c in near]))
        if len(candidates) == 0:
            return np.zeros(len(p0), dtype=bool)
        return segments_in_balls(p0, p1, self.centers[candidates], self.free_radii[candidates])

    def _transitions(self, spheres: IntArray) -> FloatArray:
        """Middle of the chord shared by consecutive free balls on their line of centres, ``(len-1, 3)``."""
        a, b = spheres[:-1], spheres[1:]
        ca, cb = self.centers[a], self.centers[b]
        ra, rb = self.free_radii[a], self.free_radii[b]
        d = np.linalg.norm(cb - ca, axis=1)
        lo = np.maximum(-ra, d - rb)
        hi = np.minimum(ra, d + rb)
        x = (lo + hi) / 2.0
        direction = (cb - ca) / np.maximum(d, TOLERANCE)[:, None]
        return ca + direction * x[:, None]

    def _shorten(self, waypoints: FloatArray, spheres: IntArray) -> FloatArray:
        """String pulling: from each kept waypoint jump to the farthest one reachable in a straight line.

        Waypoint ``k`` (1 <= k < len) joins free balls ``spheres[k-1]`` and ``spheres[k]``; a shortcut
        ``i -> j`` is tested against the free balls ``spheres[i-1 .. j-1]``. The next waypoint is always
        reachable (both lie in one free ball), so the result exists and stays in free space. A shortcut
        must also keep ``path_margin`` from the free balls' surfaces: the spheres are bounded by sparse
        points, and between them a wall can be nearer than the sphere says (most at convex corners, which
        string pulling would otherwise graze).
        """
        kept = [0]
        i, last = 0, len(waypoints) - 1
        while i < last:
            ahead = np.arange(i + 1, min(i + SHORTCUT_WINDOW, last) + 1)
            balls = spheres[max(i - 1, 0): ahead[-1]]
            ok = segments_in_balls(
                np.repeat(waypoints[i][None], len(ahead), axis=0), waypoints[ahead],
                self.centers[balls], self._shortcut_radii[balls],
            )
            ok[0] = True
            i = int(ahead[np.flatnonzero(ok)[-1]])
            kept.append(i)
        return waypoints[kept]


def _waist_chains(centers: FloatArray, radii: FloatArray, joined: IntArray, candidates: IntArray,
                  vehicle_radius: float) -> tuple[FloatArray, FloatArray, IntArray]:
    """Waist balls that join the parts of the graph the ``joined`` edges ``(E, 2)`` leave apart.

    Of the ``candidates`` (sphere pairs whose free balls do not overlap), those passable through their
    waist are taken widest waist first, each only if it joins two parts not joined yet (a spanning
    forest over the parts: few extra nodes). Returns the balls' centres ``(K, 3)``, radii ``(K,)`` and
    the chain edges ``(K + chains, 2)``, whose ball indices start at ``len(centers)``.
    """
    n = len(centers)
    empty = (np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2), dtype=np.int64))
    if len(candidates) == 0:
        return empty
    i, j = candidates.T
    d = np.linalg.norm(centers[i] - centers[j], axis=1)
    ok = passable(d, radii[i], radii[j], vehicle_radius)
    if not ok.any():
        return empty
    _, width = waist(d, radii[i], radii[j])
    graph = csr_matrix((np.ones(len(joined)), (joined[:, 0], joined[:, 1])), shape=(n, n))
    parts, part = connected_components(graph, directed=False)
    ok &= part[i] != part[j]  # most pairs lie in one part already
    if not ok.any():
        return empty
    parent = np.arange(parts)  # union-find over the parts

    def root(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = int(parent[k])
        return k

    balls_c, balls_r, chain_edges = [], [], []
    count = n
    for k in np.flatnonzero(ok)[np.argsort(-width[ok], kind="stable")].tolist():
        a, b = root(int(part[i[k]])), root(int(part[j[k]]))
        if a == b:
            continue
        parent[a] = b
        c, r = waist_balls(centers[i[k]], float(radii[i[k]]), centers[j[k]], float(radii[j[k]]), vehicle_radius)
        nodes = np.arange(count, count + len(r))
        chain = np.concatenate([[i[k]], nodes, [j[k]]])
        chain_edges.append(np.stack([chain[:-1], chain[1:]], axis=1))
        balls_c.append(c)
        balls_r.append(r)
        count += len(r)
    if not balls_r:
        return empty
    return np.vstack(balls_c), np.concatenate(balls_r), np.concatenate(chain_edges).astype(np.int64)


def _clearance(radii: FloatArray, options: ExplorationOptions) -> FloatArray:
    """Clearance penalty s in [0, 1]: 0 for spheres of at least ``clearance_radius``, larger for smaller ones."""
    return np.clip(1.0 - radii / options.clearance_radius, 0.0, 1.0)


def plan_path(
    snapshot: MapSnapshot,
    start: FloatArray,
    goal: FloatArray,
    options: ExplorationOptions,
    vehicle_radius: float,
    yaw: float | None = None,
) -> PlannedPath | None:
    """Path from ``start`` (heading ``yaw``, rad) to ``goal`` through the snapshot's free space; ``None`` if
    there is none.

    ``None`` also for a start or goal that is not finite or lies in no usable sphere's free ball.
    """
    s = np.asarray(start, dtype=np.float64).reshape(-1)
    g = np.asarray(goal, dtype=np.float64).reshape(-1)
    if s.shape != (3,) or g.shape != (3,) or not (np.isfinite(s).all() and np.isfinite(g).all()):
        return None
    graph = SphereGraph(snapshot, options, vehicle_radius)
    search = graph.search(s, yaw)
    return None if search is None else graph.route(search, g)
