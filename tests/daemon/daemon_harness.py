"""Test harness for the daemon: a simulated vehicle behind the Vehicle protocol and a zenoh VIO publisher.

``FakeVehicle`` flies :class:`MulticopterDynamics` in its own thread (100 Hz), like an autopilot that keeps
flying the last setpoint whatever Python does; ``VioPublisher`` observes the fake's true state with
:class:`SparseVioSensor` and publishes VIO frames, odometry and status over a real zenoh session.
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import zenoh

from monospheres_daemon import wire
from monospheres_daemon.config import Settings, load_settings
from monospheres_daemon.control.mission import MissionInputs, MissionOutput
from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.daemon import Daemon
from monospheres_daemon.sim.dynamics import MulticopterDynamics
from monospheres_daemon.sim.options import camera_model
from monospheres_daemon.sim.sensor import SparseVioSensor
from monospheres_daemon.sim.world import World, load_world
from monospheres_daemon.vehicle.interface import VehicleCommandError
from monospheres_daemon.vehicle.telemetry import FlightMode, LandedState, VehicleTelemetry
from monospheres_daemon.vio import Odometry, TrackingStatus
from monospheres_daemon.zenoh_config import loopback_endpoint, session_config

PHYSICS_RATE = 100.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_until(predicate: Callable[[], bool], timeout: float, what: str, poll: float = 0.05) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(poll)


class FakeVehicle:
    """A PX4-like vehicle: modes, arming, take-off, offboard, hold, land, on simulated dynamics."""

    def __init__(self, settings: Settings, world: World) -> None:
        self._lock = threading.Lock()
        start = world.start_position.copy()
        start[2] = world.ground_height  # on the ground below the world's start pose
        self.dynamics = MulticopterDynamics(settings.sim.dynamics, start, world.start_yaw,
                                            ground_height=world.ground_height)
        self.ground = world.ground_height
        self.mode = FlightMode.HOLD
        self.armed = False
        self.connected = False
        self.setpoint: Setpoint | None = None
        self._hold: Setpoint | None = None
        self.setpoints_received = 0
        self.emergency_holds = 0
        self.calls: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fake-vehicle", daemon=True)
        self._thread.start()

    # --- Vehicle protocol ---------------------------------------------------------------------------
    async def connect(self) -> None:
        self.connected = True

    async def wait_ready(self, timeout: float) -> VehicleTelemetry:
        return self.telemetry()

    async def arm(self) -> None:
        with self._lock:
            self.calls.append("arm")
            if not self.dynamics.state.on_ground:
                raise VehicleCommandError("arm", "COMMAND_DENIED", "in the air")
            self.armed = True

    async def takeoff(self, altitude: float) -> None:
        with self._lock:
            self.calls.append("takeoff")
            if not self.armed:
                raise VehicleCommandError("takeoff", "COMMAND_DENIED", "not armed")
            s = self.dynamics.state
            self._hold = Setpoint.hold(np.array([s.position[0], s.position[1], self.ground + altitude]), s.yaw)
            self.mode = FlightMode.TAKEOFF

    async def start_offboard(self, initial: Setpoint) -> None:
        with self._lock:
            self.calls.append("start_offboard")
            self.setpoint = initial
            self.mode = FlightMode.OFFBOARD

    async def send_setpoint(self, sp: Setpoint) -> None:
        with self._lock:
            if sp.is_finite():
                self.setpoint = sp
                self.setpoints_received += 1

    async def hold(self) -> None:
        with self._lock:
            self.calls.append("hold")
            self._enter_hold()

    async def land(self) -> None:
        with self._lock:
            self.calls.append("land")
            self.mode = FlightMode.LAND

    async def return_to_launch(self) -> None:
        with self._lock:
            self.calls.append("rtl")
            self._enter_hold()

    async def stop_offboard(self) -> None:
        with self._lock:
            self._enter_hold()

    async def send_odometry(self, odom: Odometry) -> None:
        return None

    def telemetry(self) -> VehicleTelemetry:
        with self._lock:
            s = self.dynamics.state
            if s.on_ground:
                landed = LandedState.ON_GROUND
            elif self.mode == FlightMode.LAND:
                landed = LandedState.LANDING
            else:
                landed = LandedState.IN_AIR
            return VehicleTelemetry(
                stamp=time.monotonic(), connected=self.connected, armed=self.armed, flight_mode=self.mode,
                landed_state=landed, position=s.position, velocity=s.velocity, attitude=s.attitude, yaw=s.yaw,
                home_position=np.array([*s.position[:2], self.ground]), battery_remaining=0.9,
                battery_voltage=16.0, local_position_ok=True, position_stamp=time.monotonic())

    async def close(self) -> None:
        self.connected = False

    # --- extras ----------------------------------------------------------------------------------------
    def emergency_hold(self) -> None:
        with self._lock:
            self.emergency_holds += 1
            self._enter_hold()

    def pilot_switches_to(self, mode: FlightMode) -> None:
        """An operator's mode change (the vehicle then holds where it is)."""
        with self._lock:
            self._enter_hold()
            self.mode = mode

    def true_state(self):
        with self._lock:
            return self.dynamics.state

    def shutdown(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _enter_hold(self) -> None:
        s = self.dynamics.state
        self._hold = Setpoint.hold(s.position, s.yaw)
        self.mode = FlightMode.HOLD

    def _run(self) -> None:
        dt = 1.0 / PHYSICS_RATE
        next_t = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                sp: Setpoint | None
                if not self.armed:
                    sp = None
                elif self.mode == FlightMode.OFFBOARD:
                    sp = self.setpoint
                elif self.mode == FlightMode.LAND:
                    p = self.dynamics.state.position
                    sp = Setpoint(np.array([p[0], p[1], math.nan]), np.array([0.0, 0.0, -1.0]), np.zeros(3),
                                  self.dynamics.state.yaw)
                else:
                    sp = self._hold
                state = self.dynamics.step(sp, dt)
                if self.mode == FlightMode.LAND and state.on_ground:
                    self.armed = False
            next_t += dt
            time.sleep(max(next_t - time.monotonic(), 0.0))


class VioPublisher:
    """Publishes simulated VIO of the fake vehicle's true state: frames 20 Hz, odometry 50 Hz, status 2 Hz."""

    def __init__(self, settings: Settings, world: World, vehicle: FakeVehicle, endpoint: str,
                 vehicle_id: str = wire.DEFAULT_VEHICLE_ID) -> None:
        self.vehicle = vehicle
        self.keys = wire.keys(vehicle_id)
        self.sensor = SparseVioSensor(world, camera_model(settings.sim.camera), settings.sim.sensor, seed=1)
        self.session = zenoh.open(session_config("peer", listen=(), connect=(endpoint,)))
        self.publishing = threading.Event()
        self.publishing.set()
        self.frames = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="vio-publisher", daemon=True)
        self._thread.start()

    def put_raw(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.session.close()

    def _run(self) -> None:
        k = 0
        last_stamp = -1.0
        while not self._stop.wait(0.02):
            k += 1
            if not self.publishing.is_set():
                continue
            state = self.vehicle.true_state()
            if state.stamp <= last_stamp:
                continue
            last_stamp = state.stamp
            self.session.put(self.keys.odometry, wire.encode(self.sensor.odometry(state)))
            if k % 25 == 0:
                self.session.put(self.keys.status, wire.encode(wire.VioStatus(state.stamp, TrackingStatus.OK)))
            if k % 3 == 0:
                self.session.put(self.keys.points, wire.encode(self.sensor.observe_state(state)))
                self.frames += 1


class DaemonRun:
    """A daemon in a background thread (its own asyncio loop) with a fake vehicle and a VIO publisher."""

    def __init__(self, tmp_path: Path, overrides: dict | None = None) -> None:
        self.port = free_port()
        base = {
            "daemon": {"autostart": True, "zenoh_listen": [loopback_endpoint(self.port)], "checkpoint_period": 1.0,
                       "worker_restart_delay": 0.2},
            "mission": {"vio_timeout": 0.5, "vio_land_timeout": 2.0, "mode_switch_grace": 1.0},
            "sim": {"world": "small_room"},
        }
        for section, values in (overrides or {}).items():
            base.setdefault(section, {}).update(values)
        self.settings = load_settings(overrides=base)
        self.world = load_world("small_room")
        self.vehicle = FakeVehicle(self.settings, self.world)
        self.state_dir = tmp_path / "state"
        conf = session_config("peer", listen=(loopback_endpoint(self.port),))
        self.daemon = Daemon(self.settings, self.vehicle, conf, self.state_dir, bounds=self.world.bounds,
                             handle_signals=False)
        self.history: list[tuple[str, frozenset]] = []  # every mission step's (state, hold reasons)
        step = self.daemon.mission.step

        def recording_step(inputs: MissionInputs, now: float) -> MissionOutput:
            out = step(inputs, now)
            self.history.append((out.state.value, out.hold_reasons))
            return out

        self.daemon.mission.step = recording_step  # type: ignore[method-assign]
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name="daemon", daemon=True)
        self._thread.start()
        assert self.daemon.wait_ready(30.0), "daemon did not come up"
        self.vio = VioPublisher(self.settings, self.world, self.vehicle, loopback_endpoint(self.port))

    def _main(self) -> None:
        import asyncio

        try:
            asyncio.run(self.daemon.run())
        except BaseException as e:  # surfaced by the test through .error
            self.error = e

    @property
    def state(self) -> str:
        out = self.daemon.last_output
        return out.state.value if out is not None else "none"

    def seen(self, state: str, since: int = 0, reason: object = None) -> bool:
        """Whether the mission was in ``state`` (with hold ``reason``) at some step after step ``since``."""
        return any(s == state and (reason is None or reason in r) for s, r in self.history[since:])

    def stop(self) -> None:
        self.daemon.request_stop()
        self._thread.join(timeout=20.0)
        self.vio.close()
        self.vehicle.shutdown()
        for link in (self.daemon.mapping, self.daemon.exploration):  # never leave a worker behind
            if link.pid is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(link.pid, 0)
                    os.kill(link.pid, 9)
