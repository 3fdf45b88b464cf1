"""The planning cycle: what the planner does at every planning tick, around one :class:`Explorer`.

The explorer picks a goal viewpoint (next-best view); the cycle keeps that goal until it is reached,
times out or becomes unreachable, and re-plans the path to it on every tick so the path follows the
map as it changes. A reached viewpoint is handed to the explorer's blocking. Exploration counts as
done only after several consecutive DONE answers (viewpoint sampling is random). When the vehicle is
in no usable sphere (at start, before the map exists, or after the spheres around it shrank) the
cycle proposes a short straight move: forward along the current heading while the map is empty (a
monocular camera needs translation to measure any depth), else to the nearest usable sphere. A map
that is "done" while the graph cannot reach some of its usable spheres from the vehicle is young or
has fallen apart (in a narrow tunnel the first spheres can leave the vehicle's own sphere unconnected;
later, spheres shrink as points arrive and a junction can split the graph): the cycle then flies
straight to the nearest unreachable sphere where that move stays inside the spheres, or else to a
viewpoint that looks across the narrowest gap to an unreachable part (:meth:`Explorer.bridge_viewpoint`),
or to the best viewpoint that viewpoint blocking left out, up to ``RECONNECT_MOVES`` times in all. Last,
up to ``TRAIL_MOVES`` times, it flies back along the flown trail into an unreachable part that has
frontiers (:meth:`Explorer.retrace_path`: the vehicle flew through there, so the passage exists though
its spheres shrank). Only then does it accept DONE.

Pure: time is passed in; the same cycle runs in the exploration worker and in the lockstep loop.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from monospheres_daemon.exploration.explorer import ExplorationPlan, Explorer, PlanStatus
from monospheres_daemon.exploration.flown_trail import FlownTrail
from monospheres_daemon.exploration.free_space import segments_in_balls
from monospheres_daemon.exploration.options import PlanningCycleOptions
from monospheres_daemon.exploration.sphere_graph_planner import PlannedPath
from monospheres_daemon.exploration.viewpoint_blocking import Viewpoint
from monospheres_daemon.geometry import FloatArray
from monospheres_daemon.mapping.snapshot import MapSnapshot

#: Straight moves to an unreachable part of the map tried before exploration counts as done.
RECONNECT_MOVES = 5
#: ... each must stay this deep (m) inside the spheres, all along it.
RECONNECT_DEPTH = 0.5
#: Paths back along the flown trail tried before exploration counts as done (a budget of their own).
TRAIL_MOVES = 3
#: Segments of a path back along the trail searched ahead of the last one flown, for the vehicle's progress.
RETRACE_LOOKAHEAD = 8


class CycleStatus(enum.Enum):
    FOLLOW = "follow"  # follow ``path`` (to ``viewpoint`` if set)
    DONE = "done"  # exploration finished (confirmed)
    HOLD = "hold"  # nothing to follow this tick


@dataclass(frozen=True)
class CycleDecision:
    """What the controller should do after one planning tick at ``stamp`` (s)."""

    status: CycleStatus
    stamp: float
    path: PlannedPath | None = None
    viewpoint: Viewpoint | None = None
    new_goal: bool = False
    reached: Viewpoint | None = None
    plan: ExplorationPlan | None = None
    reason: str = ""


class PlanningCycle:
    """Keeps the current goal of an :class:`Explorer` and re-plans the path to it every tick."""

    def __init__(self, explorer: Explorer, options: PlanningCycleOptions) -> None:
        self.explorer = explorer
        self.options = options
        self.goal: Viewpoint | None = None
        self._goal_deadline = 0.0
        self._done_count = 0
        #: Moves made before accepting DONE, by kind: ``straight``, ``bridge`` and ``look`` share
        #: ``RECONNECT_MOVES``; ``trail`` has ``TRAIL_MOVES``.
        self.moves = {"straight": 0, "bridge": 0, "look": 0, "trail": 0}
        self._reconnect_to: FloatArray | None = None  # target of the straight move being flown
        self._goal_blocks = True  # a reached or abandoned goal blocks its surroundings (not a bridge)
        self._bridged: list[FloatArray] = []  # unreachable spheres a bridge viewpoint has looked at
        self.trail = FlownTrail()
        self._retrace: FloatArray | None = None  # waypoints of the path back along the trail being flown
        self._retrace_next = 1  # index of its next waypoint
        self._retrace_deadline = 0.0

    def abandon_goal(self, block: bool = True) -> None:
        """Drop the current goal (for example after a collision stop on its path), blocking it if asked.

        A path back along the trail being flown is dropped only with ``block`` (a refused path); after a
        collision stop (``block=False``) it is flown on from where the vehicle is, until its deadline.
        """
        if self.goal is not None and block and self._goal_blocks:
            self.explorer.mark_reached(self.goal)
        self.goal = None
        if block:
            self._retrace = None

    @property
    def reconnect_moves(self) -> int:
        """Straight moves, bridges and looks made so far (they share ``RECONNECT_MOVES``)."""
        return self.moves["straight"] + self.moves["bridge"] + self.moves["look"]

    def step(self, snapshot: MapSnapshot, position: FloatArray, yaw: float, now: float) -> CycleDecision:
        """One planning tick for the vehicle at ``position`` ``(3,)`` (m) with ``yaw`` (rad)."""
        p = np.asarray(position, dtype=np.float64).reshape(3)
        if not (np.isfinite(p).all() and np.isfinite(yaw)):
            return CycleDecision(CycleStatus.HOLD, now, reason="vehicle pose is not finite")
        self.trail.add(p)
        reached = self._check_reached(p, now)
        if self.goal is not None:
            path = self.explorer.plan_home(snapshot, p, self.goal.position, fenced=True, yaw=yaw)
            if path is not None:
                return CycleDecision(CycleStatus.FOLLOW, now, path, self.goal, reached=reached)
            self.abandon_goal(block=True)
        if self._retrace is not None:
            rest = self._retrace_rest(p, now)
            if rest is not None:
                return CycleDecision(CycleStatus.FOLLOW, now, rest, reached=reached,
                                     reason="the graph is split: back along the flown trail")
        if self._reconnect_to is not None:
            move = None
            if np.linalg.norm(self._reconnect_to - p) > self.explorer.options.reaching_distance:
                move = self._straight_inside(snapshot, p, self._reconnect_to)
            if move is not None:
                return CycleDecision(CycleStatus.FOLLOW, now, move, reached=reached,
                                     reason="part of the map is unreachable: a straight move to it")
            self._reconnect_to = None
        plan = self.explorer.plan(snapshot, p, yaw, now)
        if plan.status == PlanStatus.GOAL and plan.viewpoint is not None and plan.path is not None:
            self._done_count = 0
            self._set_goal(plan.viewpoint, plan.path, now, blocks=True)
            return CycleDecision(CycleStatus.FOLLOW, now, plan.path, plan.viewpoint, True, reached, plan)
        if plan.status == PlanStatus.DONE:
            self._done_count += 1
            if self._done_count >= self.options.done_confirmations:
                target = (self.explorer.reconnect_target(snapshot, p)
                          if self.reconnect_moves < RECONNECT_MOVES else None)
                move = None if target is None else self._straight_inside(snapshot, p, target)
                if move is not None:
                    self.moves["straight"] += 1
                    self._reconnect_to = target
                    self._done_count = 0
                    return CycleDecision(CycleStatus.FOLLOW, now, move, reached=reached, plan=plan,
                                         reason="part of the map is unreachable: a straight move to it")
                decision = (self._bridge(snapshot, p, yaw, now, reached, plan)
                            or self._look_again(snapshot, p, yaw, now, reached)
                            or self._retrace_trail(snapshot, p, yaw, now, reached, plan))
                if decision is not None:
                    return decision
                return CycleDecision(CycleStatus.DONE, now, reached=reached, plan=plan, reason=plan.reason)
            return CycleDecision(CycleStatus.HOLD, now, reached=reached, plan=plan, reason=plan.reason)
        move = self._escape(snapshot, p, yaw)
        if move is not None:
            return CycleDecision(CycleStatus.FOLLOW, now, move, reached=reached, plan=plan, reason=plan.reason)
        return CycleDecision(CycleStatus.HOLD, now, reached=reached, plan=plan, reason=plan.reason)

    def _set_goal(self, viewpoint: Viewpoint, path: PlannedPath, now: float, blocks: bool) -> None:
        self.goal = viewpoint
        self._goal_blocks = blocks
        self._goal_deadline = now + self.options.goal_timeout_base + self.options.goal_timeout_per_metre * path.length

    def _retrace_trail(self, snapshot: MapSnapshot, p: FloatArray, yaw: float, now: float,
                       reached: Viewpoint | None, plan: ExplorationPlan) -> CycleDecision | None:
        """A path back along the flown trail into an unreachable part with frontiers, if there is one.

        It counts against ``TRAIL_MOVES``, ends within ``reaching_distance`` of its last point or at the
        goal timeout for its length, and is dropped with a refused path (see :meth:`abandon_goal`).
        """
        if self.moves["trail"] >= TRAIL_MOVES:
            return None
        path = self.explorer.retrace_path(snapshot, p, self.trail.points, yaw)
        if path is None:
            return None
        self.moves["trail"] += 1
        self._done_count = 0
        self._retrace, self._retrace_next = path.waypoints, 1
        o = self.options
        self._retrace_deadline = now + o.goal_timeout_base + o.goal_timeout_per_metre * path.length
        return CycleDecision(CycleStatus.FOLLOW, now, path, reached=reached, plan=plan,
                             reason=f"the map looks done but its graph is split: {path.length:.0f} m back "
                                    "along the flown trail")

    def _retrace_rest(self, p: FloatArray, now: float) -> PlannedPath | None:
        """What is left of the path back along the trail, from the vehicle at ``p``; ``None`` once it is over."""
        w = self._retrace
        if w is None or now > self._retrace_deadline or \
                np.linalg.norm(w[-1] - p) <= self.explorer.options.reaching_distance:
            self._retrace = None
            return None
        first = self._retrace_next - 1
        a, b = w[first:-1][:RETRACE_LOOKAHEAD], w[first + 1:][:RETRACE_LOOKAHEAD]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0.0, 1.0)
        self._retrace_next = first + 1 + int(np.argmin(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))
        waypoints = np.vstack([p[None], w[self._retrace_next:]])
        length = float(np.linalg.norm(np.diff(waypoints, axis=0), axis=1).sum())
        return PlannedPath(waypoints, length, length, np.zeros(0, dtype=np.int64))

    def _bridge(self, snapshot: MapSnapshot, p: FloatArray, yaw: float, now: float, reached: Viewpoint | None,
                plan: ExplorationPlan) -> CycleDecision | None:
        """A goal that looks across the narrowest gap to an unreachable part of the map, if any is left.

        It counts against ``RECONNECT_MOVES`` and does not block its surroundings when reached: once the
        gap is mapped, viewpoints there must stay available.
        """
        if self.reconnect_moves >= RECONNECT_MOVES:
            return None
        tried = np.array(self._bridged).reshape(-1, 3)
        bridge = self.explorer.bridge_viewpoint(snapshot, p, tried)
        path = None if bridge is None else self.explorer.plan_home(snapshot, p, bridge.viewpoint.position,
                                                                   fenced=True, yaw=yaw)
        if bridge is None or path is None:
            return None
        self.moves["bridge"] += 1
        self._bridged.append(bridge.across)
        self._done_count = 0
        self._set_goal(bridge.viewpoint, path, now, blocks=False)
        return CycleDecision(CycleStatus.FOLLOW, now, path, bridge.viewpoint, True, reached, plan,
                             reason=f"the map looks done but has a {bridge.gap:.1f} m gap: a viewpoint across it")

    def _look_again(self, snapshot: MapSnapshot, p: FloatArray, yaw: float, now: float,
                    reached: Viewpoint | None) -> CycleDecision | None:
        """A goal among the viewpoints that blocking (VPB) left out, if one sees enough frontiers.

        In a tunnel, the viewpoints that look round a bend can all lie within the blocking distance of
        one visited short of it. It counts against ``RECONNECT_MOVES``, so a textureless wall, which
        VPB is for, is looked at only a few more times.
        """
        if self.reconnect_moves >= RECONNECT_MOVES or not self.explorer.blocked_viewpoints:
            return None
        plan = self.explorer.plan(snapshot, p, yaw, now, unblocked=True)
        if plan.status != PlanStatus.GOAL or plan.viewpoint is None or plan.path is None:
            return None
        self.moves["look"] += 1
        self._done_count = 0
        self._set_goal(plan.viewpoint, plan.path, now, blocks=True)
        return CycleDecision(CycleStatus.FOLLOW, now, plan.path, plan.viewpoint, True, reached, plan,
                             reason=f"the map looks done, but a viewpoint near a visited one sees "
                                    f"{plan.frontiers_seen} frontiers: one more look")

    def _check_reached(self, p: FloatArray, now: float) -> Viewpoint | None:
        goal = self.goal
        if goal is None:
            return None
        if np.linalg.norm(goal.position - p) <= self.explorer.options.reaching_distance:
            if self._goal_blocks:
                self.explorer.mark_reached(goal)
            self.goal = None
            return goal
        if now > self._goal_deadline:
            self.abandon_goal(block=True)
        return None

    @staticmethod
    def _straight_inside(snapshot: MapSnapshot, p: FloatArray, target: FloatArray) -> PlannedPath | None:
        """The straight path ``p -> target`` if every point of it is ``RECONNECT_DEPTH`` inside a sphere."""
        length = float(np.linalg.norm(target - p))
        radii = snapshot.sphere_radii - RECONNECT_DEPTH
        # only the balls that can cut the segment: centre within half its length plus the radius of the midpoint
        near = np.linalg.norm(snapshot.sphere_centers - (p + target) / 2.0, axis=1) <= length / 2.0 + radii
        near &= radii > 0.0
        if not segments_in_balls(p[None], target[None], snapshot.sphere_centers[near], radii[near])[0]:
            return None
        return PlannedPath(np.stack([p, target]), length, length, np.zeros(0, dtype=np.int64))

    def _escape(self, snapshot: MapSnapshot, p: FloatArray, yaw: float) -> PlannedPath | None:
        """A straight move into free space when the vehicle is in no usable sphere."""
        radii = snapshot.sphere_radii
        usable = radii - self.explorer.vehicle_radius >= self.explorer.options.min_planning_radius * 0.5
        if not usable.any():
            d = self.options.bootstrap_distance
            if d <= 0.0:
                return None
            goal = p + d * np.array([np.cos(yaw), np.sin(yaw), 0.0])
            return PlannedPath(np.stack([p, goal]), d, d, np.zeros(0, dtype=np.int64))
        centers = snapshot.sphere_centers[usable]
        gap = np.linalg.norm(centers - p, axis=1) - (radii[usable] - self.explorer.vehicle_radius)
        i = int(np.argmin(gap))
        if gap[i] > self.options.rejoin_distance:
            return None
        target = centers[i]
        length = float(np.linalg.norm(target - p))
        return PlannedPath(np.stack([p, target]), length, length, np.zeros(0, dtype=np.int64))
