"""The autonomy daemon (``monospheres run``): one asyncio loop that joins VIO, workers, mission and vehicle.

Data flow: zenoh subscribers on ``vio/odometry``, ``vio/points`` and ``vio/status`` decode on zenoh threads
(bad payloads counted by a :class:`~monospheres_daemon.wire.DropCounter` and dropped) and hand messages to
the loop into a :class:`VioInbox` (newest wins). The newest frame goes to the mapping worker whenever it is
idle (at most ``daemon.mapping_rate``); snapshots come back and feed the exploration worker at
``exploration.replan_rate`` and the home-path requests every ``daemon.home_plan_period``. Planner decisions
go to the :class:`ExplorationPilot`, whose live-cloud check runs on every VIO frame.

The control loop runs at ``control.rate``: build the mission inputs, step the
:class:`MissionStateMachine`, carry out its action through :class:`ControlCore` (one-shot vehicle calls
in background tasks, setpoints through a latest-value sender task), ping systemd's watchdog, offer
telemetry. A separate :class:`LoopWatchdog` thread commands an emergency hold through the vehicle's
thread-safe ``emergency_hold()`` when the loop stalls while setpoints are streaming.

Supervision: a worker that dies or hangs is reported by its :class:`WorkerLink`; the mission holds
(``workers_alive`` false) while the daemon restarts it (mapping from its last checkpoint; the exploration
worker gets its blocked viewpoints back). Shutdown (SIGTERM/SIGINT or :meth:`Daemon.request_stop`): the
vehicle holds (or lands, ``daemon.shutdown_action``) if the daemon was commanding it, the map is saved,
the workers, zenoh and the vehicle link are closed. Every task runs in one ``asyncio.TaskGroup``, so an
unexpected exception ends the daemon (and triggers the same shutdown) instead of vanishing.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from monospheres_daemon import wire
from monospheres_daemon.config import Settings
from monospheres_daemon.control.exploration_pilot import ExplorationPilot, PilotState
from monospheres_daemon.control.mission import Command, MissionOutput, MissionState, MissionStateMachine
from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.daemon_core import (
    ControlCore,
    ControlDecision,
    Observation,
    PlanKind,
    VehicleCall,
    mission_inputs,
)
from monospheres_daemon.exploration.path_slope import slope_limit_warning
from monospheres_daemon.exploration.planning_cycle import CycleStatus
from monospheres_daemon.exploration.viewpoint_blocking import Viewpoint
from monospheres_daemon.geometry import Box, CameraModel, FloatArray, RigidTransform
from monospheres_daemon.ground_station_commands import ArgValue, AsyncioCommandBridge, CommandReply, CommandServer
from monospheres_daemon.loop_watchdog import LoopWatchdog
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.service_notifier import ServiceNotifier
from monospheres_daemon.telemetry import RateGate, TelemetryPublisher
from monospheres_daemon.vehicle.interface import Vehicle, VehicleError
from monospheres_daemon.vehicle.telemetry import VehicleTelemetry
from monospheres_daemon.vio import Odometry, VioFrame
from monospheres_daemon.vio_inbox import VioInbox
from monospheres_daemon.worker_link import WorkerLink
from monospheres_daemon.workers import (
    HomeReply,
    HomeRequest,
    MapFrameRequest,
    MapReply,
    PlanReply,
    PlanRequest,
    SaveReply,
    SaveRequest,
    WorkerError,
    exploration_worker_main,
    mapping_worker_main,
)

log = logging.getLogger(__name__)

CHECKPOINT_NAME = "map.npz"
#: A checkpoint found when the daemon starts is kept under this name and not loaded.
PREVIOUS_CHECKPOINT_NAME = "map.previous.npz"
#: Seconds between autostart attempts while the mission is idle and has not flown.
AUTOSTART_RETRY_S = 5.0
#: Seconds between vehicle connection attempts.
CONNECT_RETRY_S = 2.0
#: A home path ending this close (m) to home is complete, not partial.
HOME_PATH_END_TOLERANCE_M = 1e-6


@runtime_checkable
class EmergencyHold(Protocol):
    """A vehicle that can be told to hold from any thread, without the asyncio loop."""

    def emergency_hold(self) -> None: ...


def exploration_bounds(settings: Settings) -> Box:
    """The exploration box: ``daemon.bounds_lo/hi``, or the simulated world's bounds (SITL)."""
    d = settings.daemon
    if d.bounds_from_sim_world:
        from monospheres_daemon.sim.world import load_world

        return load_world(settings.sim.world).bounds
    return Box(np.asarray(d.bounds_lo), np.asarray(d.bounds_hi))


def set_aside_previous_map(state_dir: Path) -> Path | None:
    """Move a map checkpoint left by an earlier daemon run to ``PREVIOUS_CHECKPOINT_NAME``; its new path.

    The map is in the world frame of the VIO session that built it. A new daemon run (a reboot, a new
    flight, a new ``monospheres sim``) comes with a new VIO session whose world frame starts at the new
    take-off pose, so the old spheres would claim free space in the wrong places. The mapping worker
    therefore starts empty; only its restarts within this run load the checkpoint. The old file is
    kept, not deleted, for inspection.
    """
    current = Path(state_dir) / CHECKPOINT_NAME
    if not current.exists():
        return None
    previous = current.with_name(PREVIOUS_CHECKPOINT_NAME)
    os.replace(current, previous)
    return previous


class Daemon:
    """One mission of one vehicle. ``await run()`` until :meth:`request_stop`, SIGTERM or SIGINT.

    ``clock`` is the monotonic clock (s) of every decision; ``zenoh_config`` a config with scouting off
    (:mod:`monospheres_daemon.zenoh_config`); the map checkpoint lives in ``state_dir``.
    """

    def __init__(
        self,
        settings: Settings,
        vehicle: Vehicle,
        zenoh_config: Any,
        state_dir: Path,
        *,
        bounds: Box | None = None,
        notifier: ServiceNotifier | None = None,
        clock: Callable[[], float] = time.monotonic,
        handle_signals: bool = True,
    ) -> None:
        self.settings = settings
        self.vehicle = vehicle
        self.options = settings.daemon
        self.keys = wire.keys(self.options.vehicle_id)
        self._zenoh_config = zenoh_config
        self.state_dir = Path(state_dir)
        self.checkpoint_path = self.state_dir / CHECKPOINT_NAME
        self.bounds = bounds if bounds is not None else exploration_bounds(settings)
        self.notifier = notifier if notifier is not None else ServiceNotifier(None)
        self._clock = clock
        self._handle_signals = handle_signals

        self.mission = MissionStateMachine(settings.mission)
        self.pilot = ExplorationPilot(settings.control, self.bounds)
        self.core = ControlCore(self.options.command_retry_interval)
        self.inbox = VioInbox()
        self.drops = wire.DropCounter(log)
        self._drop_lock = threading.Lock()
        self.counters: Counter[str] = Counter()
        self.watchdog = LoopWatchdog(self.options.watchdog_stall, self._emergency_hold)
        self.last_output: MissionOutput | None = None

        self.mapping = WorkerLink(
            "mapping", mapping_worker_main,
            (settings.mapping, self.options.seed, str(self.checkpoint_path), self.options.checkpoint_period),
            self._threadsafe(self._on_map_reply), self._threadsafe(lambda r: self._on_worker_down("mapping", r)),
            self.options.worker_hang_timeout, self.options.worker_startup_timeout)
        goal_box = self.bounds.shrink(settings.control.geofence_margin)  # goals the geofence lets us reach
        bounds_arg = (tuple(map(float, goal_box.lo)), tuple(map(float, goal_box.hi)))
        self.exploration = WorkerLink(
            "exploration", exploration_worker_main,
            (settings.exploration, bounds_arg, settings.mapping.vehicle_radius, self.options.seed),
            self._threadsafe(self._on_plan_reply), self._threadsafe(lambda r: self._on_worker_down("exploration", r)),
            self.options.worker_hang_timeout, self.options.worker_startup_timeout)

        self.snapshot: MapSnapshot | None = None
        self.blocked: tuple[Viewpoint, ...] = ()
        self.home: FloatArray | None = None
        self.home_path_length = math.nan
        self.exploration_done = False
        self.path_stamp = -math.inf
        self._ground_z = math.nan
        self._collision_pending = False
        self._abandon: str | None = None
        self._restore: tuple[Viewpoint, ...] = ()
        self._map_busy = False
        self._plan_busy = False
        self._checked_camera: CameraModel | None = None
        self._map_gate = RateGate(1.0 / self.options.mapping_rate)
        self._plan_gate = RateGate(1.0 / settings.exploration.replan_rate)
        self._home_gate = RateGate(self.options.home_plan_period)
        self._workers_down: set[str] = set()
        self._worker_restarts = 0
        self._follow: PlanKind | None = None
        self._home_path_ends_home = False  # the pilot's home path is complete (not partial)
        self._flew = False
        self._autostart_gate = RateGate(AUTOSTART_RETRY_S)
        self._setpoint: Setpoint | None = None
        self._setpoint_event: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop_event: asyncio.Event | None = None
        self._tg: asyncio.TaskGroup | None = None
        self._forever: list[asyncio.Task[None]] = []
        self._session: Any = None
        self._telemetry: TelemetryPublisher | None = None
        self._commands: CommandServer | None = None
        self._subscribers: list[Any] = []
        rates = settings.daemon.telemetry
        self._gates = {"state": RateGate(1.0 / rates.state_rate), "pose": RateGate(1.0 / rates.pose_rate),
                       "map": RateGate(1.0 / rates.map_rate)}
        self._ready = threading.Event()
        self._save_waiter: asyncio.Future[SaveReply] | None = None

    # ------------------------------------------------------------------------------------------ life cycle
    async def run(self) -> None:
        """Run until a stop is requested; always shuts down cleanly (also when a task fails)."""
        import zenoh

        self._loop = asyncio.get_running_loop()
        self._stop_event = asyncio.Event()
        self._setpoint_event = asyncio.Event()
        if self._handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._loop.add_signal_handler(sig, self.request_stop)
        try:
            self.state_dir.mkdir(parents=True, exist_ok=True)
            previous = set_aside_previous_map(self.state_dir)
            if previous is not None:
                log.warning("a map checkpoint from an earlier run was set aside as %s (a new run maps afresh)",
                            previous)
            self._session = zenoh.open(self._zenoh_config)
            self._telemetry = TelemetryPublisher(self._session, self.keys, self.options.telemetry)
            self._subscribe()
            self.mapping.start()
            self.exploration.start()
            self._commands = CommandServer(
                self._session, self.options.vehicle_id, self.settings.commands,
                AsyncioCommandBridge(self._loop, self._on_command, self.settings.commands.handler_timeout))
            self.watchdog.start()
            self.notifier.ready()
            self._event(wire.EventLevel.INFO, f"daemon up (vehicle {self.options.vehicle_id})")
            self._ready.set()
            async with asyncio.TaskGroup() as tg:
                self._tg = tg
                self._forever = [tg.create_task(self._connect_vehicle(), name="vehicle-connect"),
                                 tg.create_task(self._control_loop(), name="control"),
                                 tg.create_task(self._setpoint_sender(), name="setpoints")]
                tg.create_task(self._wait_for_stop(), name="stop")
        finally:
            self._tg = None
            await self._shutdown()

    def request_stop(self) -> None:
        """Ask the daemon to shut down (thread-safe)."""
        if self._loop is not None and self._stop_event is not None:
            self._loop.call_soon_threadsafe(self._stop_event.set)

    def wait_ready(self, timeout: float) -> bool:
        """Block (another thread) until the daemon is up: zenoh open, workers started."""
        return self._ready.wait(timeout)

    async def _wait_for_stop(self) -> None:
        """Ends the task group: cancels the endless tasks once a stop is requested."""
        assert self._stop_event is not None
        await self._stop_event.wait()
        log.info("stop requested")
        for task in self._forever:
            task.cancel()

    async def _connect_vehicle(self) -> None:
        while True:
            try:
                await self.vehicle.connect()
                self._event(wire.EventLevel.INFO, "vehicle connected")
                return
            except VehicleError as e:
                log.warning("vehicle not connected (%s); retrying in %.0f s", e, CONNECT_RETRY_S)
            await asyncio.sleep(CONNECT_RETRY_S)

    async def _shutdown(self) -> None:
        self.notifier.stopping()
        self.watchdog.stop()
        timeout = self.options.shutdown_timeout
        if self.core.streaming or (self.last_output is not None and self.last_output.state in (
                MissionState.TAKEOFF, MissionState.LANDING)):
            action = self.options.shutdown_action
            log.info("shutdown in flight: autopilot %s", action)
            try:
                call = self.vehicle.land() if action == "land" else self.vehicle.hold()
                await asyncio.wait_for(call, timeout)
            except (TimeoutError, VehicleError) as e:
                log.error("shutdown %s failed: %s", action, e)
        await self._save_map(timeout)
        loop = asyncio.get_running_loop()
        await asyncio.gather(loop.run_in_executor(None, self.mapping.stop),
                             loop.run_in_executor(None, self.exploration.stop))
        if self._commands is not None:
            self._commands.close()
        for sub in self._subscribers:
            sub.undeclare()
        self._subscribers.clear()
        if self._telemetry is not None:
            self._event(wire.EventLevel.INFO, "daemon shutting down")
            self._telemetry.close()
        if self._session is not None:
            self._session.close()
            self._session = None
        try:
            await asyncio.wait_for(self.vehicle.close(), timeout)
        except (TimeoutError, VehicleError) as e:
            log.error("vehicle close failed: %s", e)
        log.info("daemon stopped")

    async def _save_map(self, timeout: float) -> None:
        """Ask the mapping worker to save its map and wait for the answer."""
        if not self.mapping.running:
            return
        done = asyncio.get_running_loop().create_future()
        self._save_waiter = done
        self.mapping.submit(SaveRequest())
        try:
            reply = await asyncio.wait_for(done, timeout)
            if reply.ok:
                log.info("map saved to %s", reply.path)
            else:
                log.error("map not saved to %s: %s", reply.path, reply.reason)
        except TimeoutError:
            log.error("the mapping worker did not save the map within %.1f s", timeout)

    # -------------------------------------------------------------------------------------------- inputs
    def _threadsafe(self, fn: Callable[[Any], None]) -> Callable[[Any], None]:
        def call(arg: Any) -> None:
            loop = self._loop
            if loop is not None and not loop.is_closed():
                with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
                    loop.call_soon_threadsafe(fn, arg)

        return call

    def _subscribe(self) -> None:
        k = self.keys
        for key, kind in ((k.odometry, wire.MessageType.ODOMETRY), (k.points, wire.MessageType.VIO_FRAME),
                          (k.status, wire.MessageType.VIO_STATUS)):
            self._subscribers.append(self._session.declare_subscriber(key, self._subscriber(key, kind)))

    def _subscriber(self, key: str, kind: wire.MessageType) -> Callable[[Any], None]:
        def on_sample(sample: Any) -> None:
            now = self._clock()
            try:
                payload = sample.payload.to_bytes()
                with self._drop_lock:
                    msg = self.drops.decode(key, kind, payload, now)
            except Exception as e:  # nothing from the network may end a zenoh callback with an exception
                with self._drop_lock:
                    self.drops.drop(key, "invalid", f"{type(e).__name__}: {e}", now)
                return
            if msg is not None:
                self._threadsafe(lambda m: self._on_vio(m, now))(msg)

        return on_sample

    def _on_vio(self, msg: Any, received_at: float) -> None:
        if isinstance(msg, Odometry):
            self.inbox.offer_odometry(msg, received_at)
        elif isinstance(msg, wire.VioStatus):
            self.inbox.offer_status(msg.status, received_at)
        elif isinstance(msg, VioFrame) and self.inbox.offer_frame(msg, received_at):
            self._check_camera(msg.camera)
            self._safety_check(msg)

    def _check_camera(self, camera: CameraModel) -> None:
        """Warn once per camera model whose field of view the path slope limit does not fit."""
        if camera == self._checked_camera:
            return
        self._checked_camera = camera
        warning = slope_limit_warning(self.settings.exploration.max_path_slope, camera)
        if warning is not None:
            self._event(wire.EventLevel.WARNING, warning)

    def _safety_check(self, frame: VioFrame) -> None:
        if not self.core.streaming:
            return
        verdict = self.pilot.check(frame.positions, self._clock())
        if verdict.stopped:
            self._collision_pending = True
            self._abandon = "drop"
            self.counters["collision_stops"] += 1
            self._event(wire.EventLevel.WARNING, f"safety stop: {verdict.reason}")

    def _on_command(self, command: str, args: dict[str, ArgValue]) -> CommandReply:
        out = self._tick(Command(command))
        if out.reply is None:
            return CommandReply(False, "the mission gave no answer")
        return CommandReply(out.reply.accepted, out.reply.reason)

    # ------------------------------------------------------------------------------------------- workers
    def _feed_mapping(self, now: float) -> None:
        if self._map_busy or "mapping" in self._workers_down or not self._map_gate.due(now):
            return
        frame = self.inbox.take_frame()
        if frame is not None:
            self._map_busy = True
            self.mapping.submit(MapFrameRequest(frame))

    def _on_map_reply(self, reply: Any) -> None:
        if isinstance(reply, SaveReply):
            waiter = self._save_waiter
            if waiter is not None and not waiter.done():
                waiter.set_result(reply)
            return
        self._map_busy = False
        if isinstance(reply, WorkerError):
            self.counters["worker_errors"] += 1
            return
        assert isinstance(reply, MapReply)
        self.counters["map_updates"] += 1
        if reply.summary.skipped:
            self.counters["map_skipped"] += 1
        self.snapshot = reply.snapshot

    def _request_plans(self, now: float, decision: ControlDecision, t: VehicleTelemetry, pose: tuple[FloatArray, float]
                       ) -> None:
        if self._plan_busy or "exploration" in self._workers_down or self.snapshot is None:
            return
        position, yaw = pose
        if not (np.isfinite(position).all() and math.isfinite(yaw)):
            return
        home_wanted = decision.plan is PlanKind.HOME or (self.home is not None and self.core.streaming)
        if self.home is not None and home_wanted and self._home_gate.due(now):
            self._plan_busy = True
            self.exploration.submit(HomeRequest(self.snapshot, position, self.home, now, yaw))
            return
        if decision.plan is PlanKind.EXPLORE and self._plan_gate.due(now):
            self._plan_busy = True
            abandon, self._abandon = self._abandon, None
            restore, self._restore = self._restore, ()
            self.exploration.submit(PlanRequest(self.snapshot, position, yaw, now, abandon, restore))  # type: ignore[arg-type]

    def _on_plan_reply(self, reply: Any) -> None:
        self._plan_busy = False
        if isinstance(reply, WorkerError):
            self.counters["worker_errors"] += 1
            return
        if isinstance(reply, HomeReply):
            self.counters["home_plans"] += 1
            known = math.isfinite(self.home_path_length)
            path = reply.path
            # a partial path (home is not in the map yet) ends short of home: add the straight rest
            ends = path is not None and self.home is not None
            short = float(np.linalg.norm(self.home - path.waypoints[-1])) if ends else math.nan
            self.home_path_length = path.length + short if path is not None else math.nan
            if known and path is None:
                self._event(wire.EventLevel.WARNING, "no path home in the map any more")
            follow_home = self._follow is PlanKind.HOME and path is not None
            if follow_home and self._give_pilot(path.waypoints, None, reply.now, require_clear=False, fenced=False):
                self._home_path_ends_home = short <= HOME_PATH_END_TOLERANCE_M
            return
        assert isinstance(reply, PlanReply)
        self.counters["plans"] += 1
        self.blocked = reply.blocked
        d = reply.decision
        if d.reached is not None:
            self._event(wire.EventLevel.INFO, f"viewpoint reached at {np.round(d.reached.position, 1).tolist()}")
        if d.status is CycleStatus.DONE:
            if not self.exploration_done:
                self._event(wire.EventLevel.INFO, f"exploration done: {d.reason}")
            self.exploration_done = True
            return
        if self._follow is not PlanKind.EXPLORE:
            if d.status is CycleStatus.FOLLOW and d.path is not None:
                self.path_stamp = d.stamp  # a path exists again (clears a stuck hold)
            return
        if d.status is CycleStatus.FOLLOW and d.path is not None:
            heading = d.viewpoint.heading if d.viewpoint is not None else None
            if not self._give_pilot(d.path.waypoints, heading, d.stamp):
                self._abandon = "block"
        elif d.status is CycleStatus.HOLD and self.pilot.state == PilotState.FOLLOWING:
            self.pilot.hold()

    def _give_pilot(self, waypoints: FloatArray, heading: float | None, planned_at: float,
                    require_clear: bool = True, fenced: bool = True) -> bool:
        if not self.pilot.follow(waypoints, heading, planned_at, require_clear, fenced):
            self.counters["refused_paths"] += 1
            return False
        self.path_stamp = planned_at
        if self._telemetry is not None:
            self._telemetry.offer("path", wire.PlannedPath(planned_at, waypoints))
        return True

    def _on_worker_down(self, name: str, reason: str) -> None:
        if name in self._workers_down or self._tg is None:
            return
        self._workers_down.add(name)
        self._event(wire.EventLevel.ERROR, f"{name} worker down: {reason}; restarting")
        self._tg.create_task(self._restart_worker(name), name=f"restart-{name}")

    async def _restart_worker(self, name: str) -> None:
        link = self.mapping if name == "mapping" else self.exploration
        await asyncio.sleep(self.options.worker_restart_delay)
        await asyncio.get_running_loop().run_in_executor(None, link.restart)
        self._worker_restarts += 1
        if name == "mapping":
            self._map_busy = False
        else:
            self._plan_busy = False
            self._restore = self.blocked
        self._workers_down.discard(name)
        self._event(wire.EventLevel.WARNING, f"{name} worker restarted (pid {link.pid}, "
                                             f"{self._worker_restarts} restarts)")

    @property
    def workers_alive(self) -> bool:
        return not self._workers_down and self.mapping.running and self.exploration.running

    # ------------------------------------------------------------------------------------------- control
    async def _control_loop(self) -> None:
        period = 1.0 / self.settings.control.rate
        next_tick = self._clock()
        while True:
            self._tick(None)
            next_tick += period
            delay = next_tick - self._clock()
            if delay < -period:  # late by more than a tick: do not try to catch up
                next_tick = self._clock()
                delay = 0.0
            await asyncio.sleep(max(delay, 0.0))

    def _pose(self, t: VehicleTelemetry, now: float) -> tuple[FloatArray, float]:
        """The vehicle position (world ENU) and yaw: VIO odometry while fresh, else the autopilot's."""
        odom = self.inbox.odometry
        if odom is not None and self.inbox.vio_age(now) <= self.settings.mission.vio_max_age:
            return odom.T_world_body.translation.copy(), odom.T_world_body.yaw()
        return np.asarray(t.position, dtype=np.float64).copy(), float(t.yaw)

    def _tick(self, command: Command | None) -> MissionOutput:
        """One control step at the clock's now; ``command`` from the ground station (or autostart)."""
        now = self._clock()
        t = self.vehicle.telemetry()
        if t.connected and not t.armed and np.isfinite(t.position[2]):
            self._ground_z = float(t.position[2])
        self._feed_mapping(now)
        pose = self._pose(t, now)
        if command is None and self.options.autostart and not self._flew and self.mission.state is MissionState.IDLE \
                and t.connected and self._autostart_gate.due(now):
            command = Command.START
        obs = Observation(
            vio_tracking=self.inbox.tracking(now, self.settings.mission.vio_max_age),
            vio_age_s=self.inbox.vio_age(now),
            position=pose[0],
            ground_z=self._ground_z,
            home_path_length=self.home_path_length,
            exploration_done=self.exploration_done,
            path_stamp=self.path_stamp,
            path_goal_reached=self.pilot.reached and (self._follow is not PlanKind.HOME or self._home_path_ends_home),
            collision_stop=self._collision_pending,
            workers_alive=self.workers_alive,
            worker_restarts=self._worker_restarts,
            command=command,
        )
        inputs = mission_inputs(obs, t, self.mission.state, self.bounds, self.settings.control.geofence_margin)
        out = self.mission.step(inputs, now)
        self._collision_pending = False
        self.last_output = out
        for text in out.events:
            self._event(wire.EventLevel.INFO, text)
        if out.state is MissionState.TAKEOFF and out.entered:
            self._flew = True
            self.home = pose[0] + np.array([0.0, 0.0, self.settings.mission.takeoff_altitude])
        decision = self.core.decide(out, now)
        self._execute(decision, t, pose, now)
        self._request_plans(now, decision, t, pose)
        self.watchdog.beat(armed=self.core.streaming and self.core.offboard)
        self.notifier.watchdog()
        self._publish(now, out, t, pose)
        return out

    def _execute(self, d: ControlDecision, t: VehicleTelemetry, pose: tuple[FloatArray, float], now: float) -> None:
        self._follow = d.follow
        if d.reset_pilot:
            p = np.asarray(t.position, dtype=np.float64) if np.isfinite(t.position).all() else pose[0]
            v = np.asarray(t.velocity, dtype=np.float64) if np.isfinite(t.velocity).all() else None
            yaw = float(t.yaw) if math.isfinite(t.yaw) else pose[1]
            self.pilot.reset(p, v, yaw)
        if d.hold_pilot:
            self.pilot.hold()
        setpoint = self.pilot.step(now) if d.stream else None
        if setpoint is not None:
            self._setpoint = setpoint
            assert self._setpoint_event is not None
            self._setpoint_event.set()
        if d.call is not None and self._tg is not None:
            self.core.call_started(d.call, now)
            self._tg.create_task(self._vehicle_call(d.call, setpoint), name=f"vehicle-{d.call.value}")

    async def _vehicle_call(self, call: VehicleCall, setpoint: Setpoint | None) -> None:
        v = self.vehicle
        try:
            if call is VehicleCall.ARM:
                await v.arm()
            elif call is VehicleCall.TAKEOFF:
                await v.takeoff(self.settings.mission.takeoff_altitude)
            elif call is VehicleCall.START_OFFBOARD:
                assert setpoint is not None
                await v.start_offboard(setpoint)
            elif call is VehicleCall.LAND:
                await v.land()
            else:
                await v.hold()
        except VehicleError as e:
            self.counters["vehicle_call_failures"] += 1
            self._event(wire.EventLevel.WARNING, f"{call.value} failed: {e}")
            self.core.call_finished(call, False)
            return
        log.info("vehicle %s accepted", call.value)
        self.core.call_finished(call, True)

    async def _setpoint_sender(self) -> None:
        """Sends the newest setpoint; a slow send never delays the control loop (older ones are skipped)."""
        assert self._setpoint_event is not None
        while True:
            await self._setpoint_event.wait()
            self._setpoint_event.clear()
            sp = self._setpoint
            if sp is None or not self.core.streaming:
                continue
            try:
                await self.vehicle.send_setpoint(sp)
                self.counters["setpoints"] += 1
            except VehicleError as e:
                self.counters["setpoint_failures"] += 1
                if self.counters["setpoint_failures"] in (1, 10, 100) or self.counters["setpoint_failures"] % 1000 == 0:
                    log.warning("setpoint not sent: %s", e)

    def _emergency_hold(self, silence_s: float) -> None:
        """Called on the watchdog thread while the loop is stalled."""
        if isinstance(self.vehicle, EmergencyHold):
            self.vehicle.emergency_hold()
        else:
            log.error("the vehicle backend has no emergency_hold(); the stale setpoint keeps streaming")
        self._threadsafe(lambda s: self._event(wire.EventLevel.ERROR, f"control loop stalled {s:.2f} s: "
                                                                      "emergency hold"))(silence_s)

    # ----------------------------------------------------------------------------------------- telemetry
    def _event(self, level: wire.EventLevel, text: str) -> None:
        log.log(int(level), "%s", text)
        if self._telemetry is not None:
            self._telemetry.offer("events", wire.Event(self._clock(), level, text))

    def telemetry_counters(self) -> dict[str, int]:
        """Every counter of the daemon (for the state message)."""
        c: dict[str, int] = dict(self.counters)
        c["worker_restarts"] = self._worker_restarts
        c["vio_dropped"] = self.drops.total()
        c.update({f"inbox_{k}": n for k, n in self.inbox.dropped.items()})
        c["mapping_replaced"] = self.mapping.counters.replaced
        c["watchdog_trips"] = self.watchdog.trips
        return c

    def _publish(self, now: float, out: MissionOutput, t: VehicleTelemetry, pose: tuple[FloatArray, float]) -> None:
        pub = self._telemetry
        if pub is None:
            return
        position, yaw = pose
        if self._gates["state"].due(now):
            p = tuple(float(x) for x in position)
            pub.offer("state", wire.VehicleState(now, out.state.value, t.flight_mode.value, t.armed,
                                                 t.battery_remaining, (p[0], p[1], p[2]), float(yaw),
                                                 self.telemetry_counters()))
        if self._gates["pose"].due(now) and np.isfinite(position).all() and math.isfinite(yaw):
            odom = self.inbox.odometry
            rotation = odom.T_world_body.rotation if odom is not None else None
            if rotation is None and np.isfinite(t.attitude).all():
                rotation = t.attitude
            T = RigidTransform(rotation, position) if rotation is not None else RigidTransform.from_yaw(yaw, position)
            velocity = t.velocity if np.isfinite(t.velocity).all() else np.zeros(3)
            pub.offer("pose", wire.VehiclePose(now, T, velocity))
        if self.snapshot is not None and self._gates["map"].due(now):
            pub.offer("map", self.snapshot)
