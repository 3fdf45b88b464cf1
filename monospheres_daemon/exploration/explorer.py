"""The explorer: one planning iteration from a map snapshot to a goal viewpoint and the path to it.

Each :meth:`Explorer.plan` call searches the sphere graph once from the vehicle, samples viewpoints
around the frontiers within ``local_radius`` of the vehicle first and around all frontiers only when
no local viewpoint is valid, scores them (:mod:`next_best_view`) and plans the path to the best one.
Exploration is done when no valid viewpoint is reachable. Visited viewpoints are blocked
(:mod:`viewpoint_blocking`) when ``blocking_enabled``. The class holds only the blocked set, the random
generator and a one-snapshot cache; time comes from the injected clock and is used for timings only.
"""

from __future__ import annotations

import enum
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from monospheres_daemon.exploration.flown_trail import trail_crossings
from monospheres_daemon.exploration.free_space import as_points
from monospheres_daemon.exploration.next_best_view import ranked_viewpoints, viewpoint_scores
from monospheres_daemon.exploration.options import ExplorationOptions
from monospheres_daemon.exploration.sphere_graph_planner import GraphSearch, PlannedPath, SphereGraph
from monospheres_daemon.exploration.viewpoint_blocking import Viewpoint, ViewpointBlocking
from monospheres_daemon.exploration.viewpoints import ViewpointCandidates, sample_viewpoints
from monospheres_daemon.geometry import Box, FloatArray
from monospheres_daemon.mapping.snapshot import MapSnapshot

#: Best-scored candidates tried for a path before the next stage.
PATH_ATTEMPTS = 5
#: Widest gap (m) between free balls that a bridge viewpoint looks across.
BRIDGE_GAP = 4.0
#: Nearest reachable spheres considered per unreachable sphere for the narrowest gap.
BRIDGE_NEIGHBOURS = 8
#: Longest stretch (m) of flown trail without usable spheres that a path back along it may cross.
TRAIL_GAP = 50.0


class PlanStatus(enum.Enum):
    GOAL = "goal"  # a viewpoint and the path to it
    DONE = "done"  # no reachable valid viewpoint left: exploration finished
    NO_START = "no_start"  # the vehicle is in no usable sphere (or its pose is not finite)


@dataclass(frozen=True)
class ExplorationPlan:
    """The result of one planning iteration.

    Attributes:
        status: see :class:`PlanStatus`.
        viewpoint: the goal pose (GOAL only).
        path: the path from the vehicle to the goal (GOAL only).
        frontiers_seen: frontiers in view from the goal (0 unless GOAL).
        candidates: valid viewpoints found in the stage that produced the goal.
        local: whether the goal came from the local stage (within ``local_radius``).
        reason: a human-readable explanation for DONE and NO_START.
        dropped: malformed snapshot entries ignored (spheres, edges, frontiers), for the caller to log.
        timings_ms: per stage: ``graph``, ``sampling``, ``scoring``, ``path``, ``total`` (ms).
    """

    status: PlanStatus
    viewpoint: Viewpoint | None = None
    path: PlannedPath | None = None
    frontiers_seen: int = 0
    candidates: int = 0
    local: bool = False
    reason: str = ""
    dropped: int = 0
    timings_ms: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Bridge:
    """A viewpoint looking across a gap in the sphere graph (see :meth:`Explorer.bridge_viewpoint`).

    Attributes:
        viewpoint: the pose to fly to, in the reachable free space.
        across: ``(3,)`` centre (m) of the unreachable sphere it faces.
        gap: distance (m) between the two free balls.
    """

    viewpoint: Viewpoint
    across: FloatArray
    gap: float


@dataclass(frozen=True)
class _MapCache:
    snapshot: MapSnapshot
    graph: SphereGraph
    frontiers: FloatArray
    frontier_tree: cKDTree
    dropped: int


class Explorer:
    """Greedy next-best-view exploration on sphere-map snapshots (world ENU, metres, radians)."""

    def __init__(
        self,
        options: ExplorationOptions,
        bounds: Box,
        vehicle_radius: float,
        seed: int = 0,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.options = options
        self.bounds = bounds
        self.vehicle_radius = vehicle_radius
        self._clock = clock
        self._rng = np.random.default_rng(seed)
        self._blocking = ViewpointBlocking(options.blocking_distance, options.blocking_heading)
        self._cache: _MapCache | None = None

    @property
    def blocked_viewpoints(self) -> tuple[Viewpoint, ...]:
        return self._blocking.viewpoints

    def mark_reached(self, viewpoint: Viewpoint) -> None:
        """Record a visited viewpoint; it blocks new viewpoints around it if blocking is enabled."""
        if self.options.blocking_enabled:
            self._blocking.add(viewpoint)

    def plan(self, snapshot: MapSnapshot, position: FloatArray, yaw: float, now: float,
             unblocked: bool = False) -> ExplorationPlan:
        """One iteration from the vehicle at ``position`` ``(3,)`` with ``yaw`` (rad) at time ``now`` (s).

        ``unblocked`` samples viewpoints near visited ones too (VPB off for this iteration).

        ``yaw`` does not change the choice of goal (the heading policy lies with the controller), only where
        a steep first segment of the path folds to first (:func:`path_slope.limit_slope`); ``now`` changes
        nothing. A non-finite ``yaw`` is refused as a broken pose.
        """
        clock = self._clock
        t0 = clock()
        timings: dict[str, float] = {}
        p = np.asarray(position, dtype=np.float64).reshape(-1)
        if p.shape != (3,) or not np.isfinite(p).all() or not np.isfinite(yaw):
            return self._stop(PlanStatus.NO_START, "vehicle pose is not finite", 0, t0, timings)
        cache = self._map(snapshot)
        search = cache.graph.search(p, yaw)
        timings["graph"] = (clock() - t0) * 1e3
        if search is None:
            reason = "map has no usable sphere" if len(cache.graph) == 0 else "vehicle is in no usable sphere"
            return self._stop(PlanStatus.NO_START, reason, cache.dropped, t0, timings)
        if len(cache.frontiers) == 0:
            return self._stop(PlanStatus.DONE, "no frontiers", cache.dropped, t0, timings)

        anchor_range = self.options.local_radius + self.options.frontier_visibility_distance
        near = np.linalg.norm(cache.frontiers - p, axis=1) <= anchor_range
        stages = [(np.flatnonzero(near), (p, self.options.local_radius), True),
                  (np.arange(len(cache.frontiers)), None, False)]
        blocking = self._blocking if self.options.blocking_enabled and not unblocked else None
        # viewpoints at least min_viewpoint_distance away first (reaching them gives parallax); in tight
        # spaces where none is valid, also the nearer ones; exploration is done only when not even a
        # viewpoint seeing half the required frontiers is left (a young map in a narrow tunnel has few)
        strict = self.options
        relaxed = replace(strict, min_frontiers_per_viewpoint=max(1, strict.min_frontiers_per_viewpoint // 2))
        for options, (anchors, region, local), vehicle in itertools.product((strict, relaxed), stages, (p, None)):
            if len(anchors) == 0:
                continue
            t = clock()
            candidates = sample_viewpoints(cache.graph, search, cache.frontiers, cache.frontier_tree, anchors,
                                           options, self.bounds, blocking, self._rng, region, vehicle)
            timings["sampling"] = timings.get("sampling", 0.0) + (clock() - t) * 1e3
            plan = self._best(cache, search, candidates, local, timings)
            if plan is not None:
                return self._finish(plan, t0, timings)
        return self._stop(PlanStatus.DONE, "no reachable viewpoint left", cache.dropped, t0, timings)

    def reconnect_target(self, snapshot: MapSnapshot, position: FloatArray) -> FloatArray | None:
        """Centre ``(3,)`` of the nearest usable sphere that the graph cannot reach from ``position``.

        ``None`` if the vehicle is in no usable sphere or reaches them all. A young map in a narrow
        tunnel can leave the vehicle's sphere unconnected to the rest: no viewpoint is reachable then,
        though the map is far from explored.
        """
        split = self._split_graph(snapshot, position)
        if split is None:
            return None
        p, graph, _, far = split
        others = graph.centers[far]
        return others[int(np.argmin(np.linalg.norm(others - p, axis=1)))].copy()

    def bridge_viewpoint(self, snapshot: MapSnapshot, position: FloatArray,
                         tried: FloatArray | None = None) -> Bridge | None:
        """A viewpoint that looks across the narrowest gap from the reachable map to an unreachable part.

        The gap is the one between a reachable and an unreachable free ball that is narrowest, at most
        ``BRIDGE_GAP`` (m), and whose unreachable ball is not within ``BRIDGE_GAP`` of a ``tried`` point
        ``(K, 3)``. The viewpoint lies in the reachable ball, 0.9 of its free radius from the centre
        towards the gap, faces the unreachable ball, and is at least ``min_viewpoint_distance`` from the
        vehicle, so that it is approached with translation (parallax) into the gap. ``None`` if there is
        no such gap. A map whose graph fell apart (spheres shrink as points arrive) can hide most of the
        frontiers behind such a gap while it looks done.
        """
        split = self._split_graph(snapshot, position)
        if split is None:
            return None
        p, graph, search, far = split
        near = search.reachable
        if tried is not None and len(tried):
            done = cKDTree(np.asarray(tried, dtype=np.float64).reshape(-1, 3)).query(graph.centers[far])[0]
            far = far[done > BRIDGE_GAP]
        if len(far) == 0:
            return None
        k = min(BRIDGE_NEIGHBOURS, len(near))
        dist, idx = cKDTree(graph.centers[near]).query(graph.centers[far], k=k)
        dist, idx = dist.reshape(len(far), k), idx.reshape(len(far), k)
        ours = near[idx]
        gap = dist - graph.free_radii[ours] - graph.free_radii[far][:, None]
        towards = graph.centers[far][:, None, :] - graph.centers[ours]
        unit = towards / np.maximum(np.linalg.norm(towards, axis=2, keepdims=True), 1e-9)
        spots = graph.centers[ours] + unit * (0.9 * graph.free_radii[ours])[:, :, None]
        ok = (gap <= BRIDGE_GAP) & (np.linalg.norm(spots - p, axis=2) >= self.options.min_viewpoint_distance)
        ok &= self.bounds.contains(spots.reshape(-1, 3)).reshape(ok.shape)
        if not ok.any():
            return None
        i, j = np.unravel_index(int(np.argmin(np.where(ok, gap, np.inf))), gap.shape)
        view = Viewpoint(spots[i, j].copy(), float(np.arctan2(unit[i, j, 1], unit[i, j, 0])))
        return Bridge(view, graph.centers[far[i]].copy(), float(gap[i, j]))

    def retrace_path(self, snapshot: MapSnapshot, position: FloatArray, trail: FloatArray,
                     yaw: float | None = None) -> PlannedPath | None:
        """A path back along the flown ``trail`` ``(N, 3)`` into an unreachable part of the map with frontiers.

        The path is the graph route from ``position`` ``(3,)`` to the trail point where the trail leaves
        the reachable free space, then the trail itself, through the stretch without usable spheres, to
        its first point in an unreachable free ball (see :mod:`flown_trail`). Of the crossings at most
        ``TRAIL_GAP`` m of trail long, the cheapest (route cost plus trail length) into an unreachable part
        with frontiers in view (:meth:`_frontiers_beyond`). ``None`` if there is none, or if the
        vehicle is in no usable sphere or reaches every usable sphere.
        """
        split = self._split_graph(snapshot, position, yaw)
        if split is None:
            return None
        p, graph, search, _ = split
        pts = as_points(trail)
        rows, cols = graph.containment(pts)
        is_reachable = np.zeros(len(graph), dtype=bool)
        is_reachable[search.reachable] = True
        ours = is_reachable[cols]
        in_reachable = np.zeros(len(pts), dtype=bool)
        in_reachable[rows[ours]] = True
        in_unreachable = np.zeros(len(pts), dtype=bool)
        in_unreachable[rows[~ours]] = True
        crossings = trail_crossings(pts, in_reachable, in_unreachable, TRAIL_GAP)
        if not crossings:
            return None
        leg = np.full(len(pts), np.inf)  # cost of reaching each trail point through a reachable free ball
        np.minimum.at(leg, rows[ours], graph.leg_costs(search, pts[rows[ours]], cols[ours]))
        cache = self._map(snapshot)
        for crossing in sorted(crossings, key=lambda c: leg[c.near] + c.length)[:PATH_ATTEMPTS]:
            route = graph.route(search, pts[crossing.near])
            if route is None or not self._frontiers_beyond(cache, pts[crossing.far]):
                continue
            waypoints = np.vstack([route.waypoints, crossing.waypoints(pts)[1:]])
            return PlannedPath(waypoints, route.length + crossing.length, route.cost + crossing.length,
                               route.spheres)
        return None

    def _frontiers_beyond(self, cache: _MapCache, point: FloatArray) -> bool:
        """Whether a viewpoint in the spheres reachable from ``point`` could see enough frontiers.

        Enough is what the explorer's relaxed stage asks for (half of ``min_frontiers_per_viewpoint``),
        within ``frontier_visibility_distance`` of those spheres' free balls.
        """
        search = cache.graph.search(point)
        if search is None or len(cache.frontiers) == 0:
            return False
        part = search.reachable
        reach = cache.graph.free_radii[part] + self.options.frontier_visibility_distance
        hits = cache.frontier_tree.query_ball_point(cache.graph.centers[part], reach)
        found = np.unique(np.concatenate([np.asarray(h, dtype=np.int64) for h in hits]))
        return len(found) >= max(1, self.options.min_frontiers_per_viewpoint // 2)

    def _split_graph(self, snapshot: MapSnapshot, position: FloatArray, yaw: float | None = None
                     ) -> tuple[FloatArray, SphereGraph, GraphSearch, np.ndarray] | None:
        """``(position, graph, search, unreachable)``: the graph search from ``position`` ``(3,)`` (heading
        ``yaw``) and the graph indices it cannot reach; ``None`` if the vehicle is in no usable sphere, or if
        it reaches every usable sphere."""
        p = np.asarray(position, dtype=np.float64).reshape(-1)
        graph = self._map(snapshot).graph
        search = graph.search(p, yaw) if p.shape == (3,) and np.isfinite(p).all() else None
        if search is None:
            return None
        cut_off = np.ones(len(graph), dtype=bool)
        cut_off[search.reachable] = False
        if not cut_off.any():
            return None
        return p, graph, search, np.flatnonzero(cut_off)

    def plan_home(self, snapshot: MapSnapshot, position: FloatArray, home: FloatArray,
                  fenced: bool = False, partial: bool = False, yaw: float | None = None) -> PlannedPath | None:
        """Path from ``position`` to ``home`` (both ``(3,)``, m); ``None`` if there is none.

        ``yaw`` (rad) is the vehicle's heading, where a steep first segment folds to first.

        When home itself is outside the free space but within ``cycle.rejoin_distance`` of a reachable
        free ball, the path goes through that ball and ends with a straight segment to home; likewise,
        a vehicle outside every free ball but within that distance of one starts with a straight
        segment into it (the live-cloud check still guards both). ``fenced`` (paths to exploration
        goals) refuses a path that leaves the goal box's sides or top; home paths ignore the geofence.
        ``partial``: when home is farther than that from every reachable free ball, the path to the point
        of the reachable free space nearest to home (it does not end at home; the return makes progress and
        re-plans as the map grows; after a mapping restart from an old checkpoint, the map can lack the
        take-off area).
        """
        p = np.asarray(position, dtype=np.float64).reshape(-1)
        h = np.asarray(home, dtype=np.float64).reshape(-1)
        if p.shape != (3,) or h.shape != (3,) or not (np.isfinite(p).all() and np.isfinite(h).all()):
            return None
        path = self._route_home(self._map(snapshot).graph, p, h, partial, yaw)
        if path is None or (fenced and not self._inside_fence(path.waypoints)):
            return None
        return path

    def _route_home(self, graph: SphereGraph, p: FloatArray, h: FloatArray, partial: bool,
                    yaw: float | None) -> PlannedPath | None:
        search = graph.search(p, yaw)
        outside = search is None
        if outside:  # the vehicle is in no free ball: start with a straight segment into the nearest one
            entry = self._ball_point_near(graph, p, np.arange(len(graph)), depth=0.9)
            search = None if entry is None else graph.search(entry, yaw)
            if search is None:
                return None
        path = graph.route(search, h)
        if path is None and len(search.reachable):
            # home lies outside the free space (the spheres around the take-off point shrank or were
            # pruned): fly to the reachable free ball nearest to home, then the last straight metres
            edge = self._ball_point_near(graph, h, search.reachable, reach=np.inf)
            to_edge = None if edge is None else graph.route(search, edge)
            if to_edge is not None and np.linalg.norm(h - edge) <= self.options.cycle.rejoin_distance:
                path = replace(to_edge, waypoints=np.vstack([to_edge.waypoints, h[None]]),
                               length=to_edge.length + float(np.linalg.norm(h - edge)))
            elif partial:
                path = to_edge
        if path is None or not outside:
            return path
        return replace(path, waypoints=np.vstack([p[None], path.waypoints]),
                       length=path.length + float(np.linalg.norm(path.waypoints[0] - p)))

    def _ball_point_near(self, graph: SphereGraph, q: FloatArray, among: np.ndarray, depth: float = 1.0,
                         reach: float | None = None) -> FloatArray | None:
        """The point of the free ball (of graph indices ``among``) nearest to ``q``, at ``depth`` times its
        radius from its centre towards ``q``; ``None`` if that ball is over ``reach`` (m; default
        ``cycle.rejoin_distance``) away."""
        reach = self.options.cycle.rejoin_distance if reach is None else reach
        offset = q - graph.centers[among]
        dist = np.linalg.norm(offset, axis=1)
        gap = dist - graph.free_radii[among]
        if len(gap) == 0 or gap.min() > reach:
            return None
        k = int(np.argmin(gap))
        return graph.centers[among[k]] + offset[k] * (depth * graph.free_radii[among[k]] / max(dist[k], 1e-9))

    def _inside_fence(self, waypoints: FloatArray) -> bool:
        """Whether the waypoints after the start lie within the goal box's sides and top.

        The goal box is the geofence's region; its floor is not fenced (the ground keeps the vehicle up),
        and a straight segment between two points of a box stays in it.
        """
        w = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)[1:]
        lo, hi = self.bounds.lo, self.bounds.hi
        return bool(((w[:, :2] >= lo[:2]) & (w[:, :2] <= hi[:2])).all() and (w[:, 2] <= hi[2]).all())

    def path_still_valid(self, snapshot: MapSnapshot, path: PlannedPath, vehicle_radius: float) -> bool:
        """Whether every segment of ``path`` still lies in the free space of ``snapshot``."""
        if vehicle_radius == self.vehicle_radius:
            graph = self._map(snapshot).graph
        else:
            graph = SphereGraph(snapshot, self.options, vehicle_radius)
        return graph.path_is_free(path.waypoints)

    def _best(
        self,
        cache: _MapCache,
        search: GraphSearch,
        candidates: ViewpointCandidates,
        local: bool,
        timings: dict[str, float],
    ) -> ExplorationPlan | None:
        if len(candidates) == 0:
            return None
        t = self._clock()
        _, scores = viewpoint_scores(candidates, cache.graph, search, self.options)
        order = ranked_viewpoints(scores)[:PATH_ATTEMPTS]
        timings["scoring"] = timings.get("scoring", 0.0) + (self._clock() - t) * 1e3
        t = self._clock()
        try:
            for k in order:
                if scores[k] <= 0.0:
                    break
                path = cache.graph.route(search, candidates.positions[k])
                if path is not None and self._inside_fence(path.waypoints):
                    return ExplorationPlan(PlanStatus.GOAL, viewpoint=candidates.viewpoint(int(k)), path=path,
                                           frontiers_seen=int(candidates.frontiers_seen[k]),
                                           candidates=len(candidates), local=local, dropped=cache.dropped)
            return None
        finally:
            timings["path"] = timings.get("path", 0.0) + (self._clock() - t) * 1e3

    def _map(self, snapshot: MapSnapshot) -> _MapCache:
        if self._cache is None or self._cache.snapshot is not snapshot:
            graph = SphereGraph(snapshot, self.options, self.vehicle_radius)
            raw = as_points(snapshot.frontiers)
            f = raw[np.isfinite(raw).all(axis=1)]
            malformed = 0 if len(raw) or np.size(snapshot.frontiers) == 0 else 1
            self._cache = _MapCache(snapshot, graph, f, cKDTree(f), graph.dropped + len(raw) - len(f) + malformed)
        return self._cache

    def _stop(self, status: PlanStatus, reason: str, dropped: int, t0: float,
              timings: dict[str, float]) -> ExplorationPlan:
        return self._finish(ExplorationPlan(status, reason=reason, dropped=dropped), t0, timings)

    def _finish(self, plan: ExplorationPlan, t0: float, timings: dict[str, float]) -> ExplorationPlan:
        timings["total"] = (self._clock() - t0) * 1e3
        return replace(plan, timings_ms=timings)
