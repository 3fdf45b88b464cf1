"""The two worker processes of the daemon: the mapping worker and the exploration worker.

Each runs in a spawned process under :func:`monospheres_daemon.worker_link.serve` and answers one request
with one reply. BLAS is pinned to one thread (threadpoolctl) and SIGINT is ignored, so a Ctrl-C reaches only
the daemon, which stops its workers itself. A request that makes the core raise is answered with a
:class:`WorkerError` instead of killing the process.

Mapping worker: a :class:`MapFrameRequest` (one VIO frame) -> :class:`MapReply` (snapshot and a summary);
it saves the map atomically to ``checkpoint_path`` every ``checkpoint_period`` seconds and on a
:class:`SaveRequest`, and loads that checkpoint at start when it exists (after a restart).

Exploration worker: a :class:`PlanRequest` -> :class:`PlanReply` (the planning cycle's decision and the
blocked viewpoints, which the daemon hands back with ``restore`` after a restart); a :class:`HomeRequest`
-> :class:`HomeReply` (the path home, or None).
"""

from __future__ import annotations

import logging
import signal
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any, Literal

import numpy as np

from monospheres_daemon.exploration.explorer import Explorer
from monospheres_daemon.exploration.options import ExplorationOptions
from monospheres_daemon.exploration.planning_cycle import CycleDecision, PlanningCycle
from monospheres_daemon.exploration.sphere_graph_planner import PlannedPath
from monospheres_daemon.exploration.viewpoint_blocking import Viewpoint
from monospheres_daemon.geometry import Box, FloatArray
from monospheres_daemon.mapping.options import MappingOptions
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.mapping.sphere_map import SphereMap
from monospheres_daemon.vio import VioFrame
from monospheres_daemon.worker_link import serve

log = logging.getLogger(__name__)


# --- messages --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MapFrameRequest:
    frame: VioFrame


@dataclass(frozen=True)
class SaveRequest:
    """Save the map now (the daemon sends it before stopping the worker)."""


@dataclass(frozen=True)
class MapSummary:
    """What one update did: ``stamp`` (VIO s), compute time (ms) and map sizes."""

    stamp: float
    skipped: bool
    reason: str
    total_ms: float
    spheres: int
    obstacle_points: int
    frontiers: int


@dataclass(frozen=True)
class MapReply:
    snapshot: MapSnapshot
    summary: MapSummary


@dataclass(frozen=True)
class SaveReply:
    path: str
    ok: bool
    reason: str = ""


@dataclass(frozen=True)
class PlanRequest:
    """One planning tick at daemon time ``now`` (s) for the vehicle at ``position`` (world, m) with ``yaw``.

    ``abandon`` drops the current goal first (``"block"`` also blocks it), ``restore`` re-blocks viewpoints
    visited before a worker restart.
    """

    snapshot: MapSnapshot
    position: FloatArray
    yaw: float
    now: float
    abandon: Literal["block", "drop"] | None = None
    restore: tuple[Viewpoint, ...] = ()


@dataclass(frozen=True)
class PlanReply:
    decision: CycleDecision
    blocked: tuple[Viewpoint, ...]


@dataclass(frozen=True)
class HomeRequest:
    """A path home at daemon time ``now`` (s) for the vehicle at ``position`` (world, m) with ``yaw`` (rad)."""

    snapshot: MapSnapshot
    position: FloatArray
    home: FloatArray
    now: float
    yaw: float | None = None


@dataclass(frozen=True)
class HomeReply:
    path: PlannedPath | None
    now: float


@dataclass(frozen=True)
class WorkerError:
    """The core raised on a request; the worker goes on."""

    request: str
    reason: str


# --- worker mains ----------------------------------------------------------------------------------------


def _prepare_process() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def _guarded(handle: Any) -> Any:
    def run(request: Any) -> Any:
        try:
            return handle(request)
        except Exception as e:
            log.exception("worker request %s failed", type(request).__name__)
            return WorkerError(type(request).__name__, f"{type(e).__name__}: {e}")

    return run


class MappingService:
    """The mapping worker's state: the map and its checkpoint schedule (clock: monotonic seconds)."""

    def __init__(self, options: MappingOptions, seed: int, checkpoint_path: str, checkpoint_period: float,
                 clock: Any = time.monotonic) -> None:
        self.path = Path(checkpoint_path) if checkpoint_path else None
        self.period = checkpoint_period
        self._clock = clock
        self.map = self._load(options, seed)
        self._saved_at = clock()

    def _load(self, options: MappingOptions, seed: int) -> SphereMap:
        if self.path is not None and self.path.exists():
            try:
                m = SphereMap.load(self.path, options)
                log.info("map loaded from %s (version %d)", self.path, m.version)
                return m
            except Exception as e:  # a damaged checkpoint must not stop the worker: start empty
                log.error("cannot load the map checkpoint %s (%s: %s); starting empty", self.path, type(e).__name__, e)
        return SphereMap(options, seed)

    def handle(self, request: Any) -> Any:
        if isinstance(request, MapFrameRequest):
            report = self.map.update(request.frame)
            summary = MapSummary(report.stamp, report.skipped, report.reason, report.total_ms, report.spheres,
                                 report.obstacle_points, report.frontiers)
            if self._clock() - self._saved_at >= self.period:
                self.save()
            return MapReply(self.map.snapshot(), summary)
        if isinstance(request, SaveRequest):
            return self.save()
        return WorkerError(type(request).__name__, "not a mapping request")

    def save(self) -> SaveReply:
        self._saved_at = self._clock()
        if self.path is None:
            return SaveReply("", False, "no checkpoint path")
        try:
            self.map.save(self.path)
        except OSError as e:
            log.error("map checkpoint %s failed: %s", self.path, e)
            return SaveReply(str(self.path), False, str(e))
        return SaveReply(str(self.path), True)


def mapping_worker_main(conn: Connection, options: MappingOptions, seed: int, checkpoint_path: str,
                        checkpoint_period: float) -> None:
    """Entry of the mapping worker process (``WorkerLink`` target)."""
    _prepare_process()
    service = MappingService(options, seed, checkpoint_path, checkpoint_period)
    serve(conn, _guarded(service.handle))


class ExplorationService:
    """The exploration worker's state: one planning cycle around one explorer."""

    def __init__(self, options: ExplorationOptions, bounds: tuple[tuple[float, ...], tuple[float, ...]],
                 vehicle_radius: float, seed: int) -> None:
        self.explorer = Explorer(options, Box(np.asarray(bounds[0]), np.asarray(bounds[1])), vehicle_radius, seed)
        self.cycle = PlanningCycle(self.explorer, options.cycle)

    def handle(self, request: Any) -> Any:
        if isinstance(request, PlanRequest):
            for viewpoint in request.restore:
                self.explorer.mark_reached(viewpoint)
            if request.abandon is not None:
                self.cycle.abandon_goal(block=request.abandon == "block")
            decision = self.cycle.step(request.snapshot, request.position, request.yaw, request.now)
            return PlanReply(decision, self.explorer.blocked_viewpoints)
        if isinstance(request, HomeRequest):
            path = self.explorer.plan_home(request.snapshot, request.position, request.home, partial=True,
                                           yaw=request.yaw)
            return HomeReply(path, request.now)
        return WorkerError(type(request).__name__, "not an exploration request")


def exploration_worker_main(conn: Connection, options: ExplorationOptions,
                            bounds: tuple[tuple[float, ...], tuple[float, ...]], vehicle_radius: float,
                            seed: int) -> None:
    """Entry of the exploration worker process (``WorkerLink`` target)."""
    _prepare_process()
    service = ExplorationService(options, bounds, vehicle_radius, seed)
    serve(conn, _guarded(service.handle))
