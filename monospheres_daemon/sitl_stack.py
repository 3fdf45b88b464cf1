"""The SITL stack: the SITL vehicle, the simulated VIO adapter and the daemon as three processes on loopback.

:class:`SitlStack` picks free ports, writes the daemon's config for the run (the autopilot's base config with
the run's ports, world, seed and mission time limit), starts

    monospheres sitl --autopilot A --world W --port AP --control-port CP --truth-port TP   (MAVLink, 127.0.0.1)
    python -m vio_adapters.sim --world W --truth-url udpin://127.0.0.1:TP --zenoh-connect tcp/127.0.0.1:ZP
    monospheres run --config OUT/daemon.yaml --state-dir OUT/state                 (zenoh listen ZP, MAVLink AP)

with the autopilot ``A`` (``px4``: the SITL vehicle as PX4 and the daemon's MAVSDK backend, from
``config/sim.yaml``; ``ardupilot``: as ArduCopter and the pymavlink backend in GUIDED, from
``config/ardupilot_sitl.yaml``, EKF origin set by the daemon), waits for each to be ready, and stops them by
PID (SIGTERM, then SIGKILL) when it exits. The observer side lives here too: :class:`Operator` is the ground
operator on the SITL's control link (true pose, flight mode, battery injection, pilot mode switches) and
:class:`TelemetryMonitor` subscribes to the daemon's telemetry.
Used by ``monospheres sim``, ``monospheres bench daemon`` and the end-to-end tests.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import socket
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

os.environ["MAVLINK20"] = "1"  # before the first import of mavutil: MAVLink 2 dialect

import zenoh
from pymavlink import mavutil

from monospheres_daemon import wire
from monospheres_daemon.config import CONFIG_DIR, read_yaml
from monospheres_daemon.geometry import ned_to_enu
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.options import merge_overrides
from monospheres_daemon.process_group import ProcessGroup, free_port
from monospheres_daemon.sim.ardupilot_modes import CopterMode
from monospheres_daemon.sim.px4_modes import Px4Mode, mode_from_custom_mode
from monospheres_daemon.zenoh_config import loopback_endpoint, session_config

log = logging.getLogger(__name__)
mav = mavutil.mavlink

SIM_CONFIG = CONFIG_DIR / "sim.yaml"
Autopilot = Literal["px4", "ardupilot"]
#: The daemon's base config per autopilot the SITL vehicle speaks as.
SITL_CONFIGS: dict[str, Path] = {"px4": SIM_CONFIG, "ardupilot": CONFIG_DIR / "ardupilot_sitl.yaml"}
#: PX4's MAV_CMD for battery injection understood by the project's SITL on its control link.
BATTERY_RESET = 42651


@dataclass(frozen=True)
class StackPorts:
    """Loopback ports of one run: zenoh TCP of the daemon and the adapter, MAVLink UDP of the SITL's links."""

    zenoh: int
    vio_zenoh: int
    autopilot: int
    control: int
    truth: int

    @staticmethod
    def allocate() -> StackPorts:
        """Ports that are free now (distinct)."""
        while True:
            tcp = [free_port(socket.SOCK_STREAM) for _ in range(2)]
            udp = [free_port(socket.SOCK_DGRAM) for _ in range(3)]
            if len(set(tcp)) == 2 and len(set(udp)) == 3:
                return StackPorts(tcp[0], tcp[1], udp[0], udp[1], udp[2])


@dataclass(frozen=True)
class StackSpec:
    """What to run. ``autopilot`` is what the SITL vehicle speaks as and the daemon's backend; ``base_config``
    (default: ``SITL_CONFIGS[autopilot]``) is the daemon's config before the run's settings;
    ``mission_time_limit`` (s after take-off) sends the vehicle home; ``overrides`` are merged into the daemon's
    config last; ``sitl_params`` are ``NAME=VALUE`` for ``monospheres sitl --param`` (the autopilot's names);
    ``sitl_command`` replaces ``monospheres sitl`` (same arguments), e.g. with a probe that logs setpoints."""

    world: str
    out_dir: Path
    seed: int = 0
    autopilot: Autopilot = "px4"
    mission_time_limit: float = 300.0
    vehicle_id: str = wire.DEFAULT_VEHICLE_ID
    base_config: Path | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)
    sitl_params: tuple[str, ...] = ()
    sitl_command: tuple[str, ...] = (sys.executable, "-m", "monospheres_daemon.cli", "sitl")
    vio_args: tuple[str, ...] = ()
    daemon_args: tuple[str, ...] = ()
    ready_timeout: float = 60.0


def daemon_config(spec: StackSpec, ports: StackPorts) -> dict[str, Any]:
    """The daemon's settings file for this run: the base config with the run's backend, ports, world and limits.

    ArduPilot without GPS has no EKF origin, so the daemon sets it (``vehicle.ardupilot.set_ekf_origin``)."""
    vehicle: dict[str, Any] = {"backend": spec.autopilot, "connection_url": f"udpin://127.0.0.1:{ports.autopilot}"}
    if spec.autopilot == "ardupilot":
        vehicle["ardupilot"] = {"set_ekf_origin": True}
    run = {
        "daemon": {
            "vehicle_id": spec.vehicle_id,
            "zenoh_config": "",
            "zenoh_listen": [loopback_endpoint(ports.zenoh)],
            "zenoh_connect": [],
            "autostart": True,
            "bounds_from_sim_world": True,
            "seed": spec.seed,
        },
        "vehicle": vehicle,
        "mission": {"mission_time_limit": float(spec.mission_time_limit)},
        "sim": {"world": spec.world, "seed": spec.seed},
    }
    base = spec.base_config or SITL_CONFIGS[spec.autopilot]
    return merge_overrides(merge_overrides(read_yaml(base), run), dict(spec.overrides))


class SitlStack:
    """Starts and stops the three processes of one SITL run; a context manager (stops everything on exit)."""

    def __init__(self, spec: StackSpec, ports: StackPorts | None = None) -> None:
        self.spec = spec
        self.ports = ports or StackPorts.allocate()
        self.out_dir = Path(spec.out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
        self.group = ProcessGroup(self.out_dir / "logs", env=env)
        self.config_path = self.out_dir / "daemon.yaml"
        self.keys = wire.keys(spec.vehicle_id)

    def __enter__(self) -> SitlStack:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start_vehicle_and_vio(self) -> None:
        """Start the SITL vehicle and the VIO adapter and wait until both are up."""
        s, p = self.spec, self.ports
        params = [a for kv in s.sitl_params for a in ("--param", kv)]
        self.group.start("sitl", [*s.sitl_command, "--autopilot", s.autopilot, "--world", s.world,
                                  "--seed", str(s.seed), "--port", str(p.autopilot), "--control-port", str(p.control),
                                  "--truth-port", str(p.truth), *params])
        self.group.wait_ready("sitl", r"SITL vehicle up", s.ready_timeout)
        self.group.start("vio", [sys.executable, "-m", "vio_adapters.sim", "--world", s.world, "--seed", str(s.seed),
                                 "--vehicle-id", s.vehicle_id, "--truth-url", f"udpin://127.0.0.1:{p.truth}",
                                 "--zenoh-connect", loopback_endpoint(p.zenoh),
                                 "--zenoh-listen", loopback_endpoint(p.vio_zenoh), *s.vio_args])
        self.group.wait_ready("vio", r"simulated VIO ready", s.ready_timeout)

    def start_daemon(self) -> None:
        """Write the run's daemon config and start ``monospheres run`` (readiness: see :meth:`wait_daemon`)."""
        self.config_path.write_text(yaml.safe_dump(daemon_config(self.spec, self.ports), sort_keys=False))
        self.group.start("daemon", [sys.executable, "-m", "monospheres_daemon.cli", "run", "--config",
                                    str(self.config_path), "--state-dir", str(self.out_dir / "state"),
                                    *self.spec.daemon_args])

    def start(self) -> None:
        self.start_vehicle_and_vio()
        self.start_daemon()

    def alive(self, name: str) -> bool:
        return name in self.group.children and self.group.children[name].alive()

    def stop(self) -> dict[str, int | None]:
        """Stop the daemon first (it may land or hold), then the adapter, then the vehicle."""
        return self.group.stop_all()

    def zenoh_endpoints(self) -> list[str]:
        """Where an observer connects: the daemon (telemetry) and the adapter (VIO input)."""
        return [loopback_endpoint(self.ports.zenoh), loopback_endpoint(self.ports.vio_zenoh)]


# --- observers ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TruthPoint:
    """The SITL vehicle's true position (world ENU, m) at ``stamp`` (s since its boot)."""

    stamp: float
    position: tuple[float, float, float]


#: A flight mode as the SITL vehicle's heartbeat names it: PX4 main/sub mode or ArduCopter mode.
VehicleMode = Px4Mode | CopterMode


def heartbeat_mode(autopilot: int, custom_mode: int) -> VehicleMode | None:
    """The mode of a HEARTBEAT from PX4 or ArduPilot (``custom_mode``); None for unknown modes or autopilots."""
    if autopilot == mav.MAV_AUTOPILOT_PX4:
        return mode_from_custom_mode(custom_mode)
    if autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA:
        with contextlib.suppress(ValueError):
            return CopterMode(custom_mode)
    return None


class Operator:
    """The operator on the SITL's control link: the true pose stream, mode, landed state and injections.

    The project's SITL takes SET_MESSAGE_INTERVAL per link, so the operator asks for LOCAL_POSITION_NED at
    ``truth_rate`` Hz (its local position is the truth) and HEARTBEAT at ``heartbeat_rate`` Hz (mode changes
    seen sooner). A reader thread keeps the latest values. Heartbeats of both flavours are understood:
    :attr:`mode` is a :class:`Px4Mode` (PX4) or a :class:`CopterMode` (ArduPilot).
    """

    def __init__(self, control_port: int, truth_rate: float = 20.0, heartbeat_rate: float = 1.0) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{control_port}", source_system=254)
        self.conn.port.bind(("127.0.0.1", 0))
        self.truth_rate = truth_rate
        self.heartbeat_rate = heartbeat_rate
        self.trajectory: list[TruthPoint] = []
        self._last_truth = -math.inf
        self.mode: VehicleMode | None = None
        self.armed = False
        self.landed_state = mav.MAV_LANDED_STATE_UNDEFINED
        self.battery_percent = math.nan
        self.statustext: list[str] = []
        self.mode_changes: list[tuple[float, VehicleMode | None]] = []  # (local monotonic s, new mode)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name="operator", daemon=True)
        self._thread.start()
        self._request_streams()

    def _request_streams(self) -> None:
        self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        for msg_id, rate in ((mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, self.truth_rate),
                             (mav.MAVLINK_MSG_ID_HEARTBEAT, self.heartbeat_rate),
                             (mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0),
                             (mav.MAVLINK_MSG_ID_BATTERY_STATUS, 1.0)):
            self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate)

    def command(self, command: int, *params: float) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.conn.mav.command_long_send(1, 1, command, 0, *p)

    def set_battery(self, percent: float) -> None:
        """Inject a battery state of charge (the SITL's MAV_CMD_BATTERY_RESET)."""
        self.command(BATTERY_RESET, 0, percent)

    def set_mode(self, mode: VehicleMode) -> None:
        """A pilot's mode switch (DO_SET_MODE with PX4 main and sub mode, or the ArduCopter mode number)."""
        if isinstance(mode, CopterMode):
            self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(mode))
            return
        main, sub = mode.value
        self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def on_ground(self) -> bool:
        """Landed: EXTENDED_SYS_STATE says on the ground or, without a landed state, the vehicle is disarmed."""
        with self._lock:
            if self.landed_state != mav.MAV_LANDED_STATE_UNDEFINED:
                return self.landed_state == mav.MAV_LANDED_STATE_ON_GROUND
            return self.mode is not None and not self.armed

    def _read(self) -> None:
        requested_at = time.monotonic()
        while not self._stop.is_set():
            if time.monotonic() - requested_at > 1.0 and self._silent():
                self._request_streams()  # the SITL was not listening yet (UDP): ask again
                requested_at = time.monotonic()
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.2)
            except (OSError, ValueError) as e:
                log.debug("operator link: %s", e)
                continue
            if msg is None:
                continue
            with self._lock:
                self._handle(msg)

    def _silent(self) -> bool:
        """No truth sample in the last second (never started, or the request was lost)."""
        with self._lock:
            return not self.trajectory or time.monotonic() - self._last_truth > 1.0

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            p = ned_to_enu(np.array([msg.x, msg.y, msg.z]))
            self.trajectory.append(TruthPoint(msg.time_boot_ms / 1000.0, (float(p[0]), float(p[1]), float(p[2]))))
            self._last_truth = time.monotonic()
        elif kind == "HEARTBEAT" and msg.autopilot in (mav.MAV_AUTOPILOT_PX4, mav.MAV_AUTOPILOT_ARDUPILOTMEGA):
            mode = heartbeat_mode(msg.autopilot, msg.custom_mode)
            if mode != self.mode:
                self.mode_changes.append((time.monotonic(), mode))
            self.mode = mode
            self.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = int(msg.landed_state)
        elif kind == "BATTERY_STATUS":
            self.battery_percent = float(msg.battery_remaining)
        elif kind == "STATUSTEXT":
            self.statustext.append(str(msg.text))

    def position(self) -> np.ndarray | None:
        with self._lock:
            return np.array(self.trajectory[-1].position) if self.trajectory else None

    def truth(self) -> tuple[np.ndarray, np.ndarray]:
        """``(N,)`` stamps (s) and ``(N, 3)`` true positions (world ENU, m) received so far."""
        with self._lock:
            pts = list(self.trajectory)
        return np.array([p.stamp for p in pts]), np.array([p.position for p in pts]).reshape(-1, 3)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.conn.close()


@dataclass
class MapSample:
    """One map snapshot as received: local monotonic receive time (s) and the snapshot."""

    received_at: float
    snapshot: MapSnapshot


class TelemetryMonitor:
    """Subscribes to a vehicle's telemetry (and optionally its VIO frames) and keeps what a report needs.

    Callbacks run on zenoh threads and only decode and append under a lock. ``on_map`` (optional) is called
    with each decoded snapshot on the zenoh thread.
    """

    def __init__(self, endpoints: Sequence[str], vehicle_id: str, watch_vio: bool = False,
                 on_map: Callable[[MapSnapshot], None] | None = None) -> None:
        self.keys = wire.keys(vehicle_id)
        self.session = zenoh.open(session_config("peer", listen=[], connect=list(endpoints)))
        self.drops = wire.DropCounter(log)
        self.states: list[tuple[float, wire.VehicleState]] = []
        self.events: list[wire.Event] = []
        self.maps: list[MapSample] = []
        self.latest_map: MapSnapshot | None = None
        self.frame_arrivals: dict[float, float] = {}  # VIO frame stamp -> local receive time (s)
        self.on_map = on_map
        self._lock = threading.Lock()
        self._subs = [
            self.session.declare_subscriber(self.keys.state, self._cb(wire.MessageType.STATE, self._state)),
            self.session.declare_subscriber(self.keys.events, self._cb(wire.MessageType.EVENT, self._event)),
            self.session.declare_subscriber(self.keys.map, self._cb(wire.MessageType.MAP, self._map)),
        ]
        if watch_vio:
            self._subs.append(self.session.declare_subscriber(self.keys.points, self._frame_arrival))

    def _cb(self, kind: wire.MessageType, handle: Callable[[Any, float], None]) -> Callable[[zenoh.Sample], None]:
        key = str(kind.name)

        def callback(sample: zenoh.Sample) -> None:
            now = time.monotonic()
            msg = self.drops.decode(key, kind, sample.payload.to_bytes(), now)
            if msg is not None:
                with self._lock:
                    handle(msg, now)

        return callback

    def _state(self, msg: wire.VehicleState, now: float) -> None:
        self.states.append((now, msg))

    def _event(self, msg: wire.Event, now: float) -> None:
        log.debug("daemon event: %s", msg.text)
        self.events.append(msg)

    def _map(self, msg: MapSnapshot, now: float) -> None:
        self.maps.append(MapSample(now, msg))
        self.latest_map = msg
        if self.on_map is not None:
            self.on_map(msg)

    def _frame_arrival(self, sample: zenoh.Sample) -> None:
        now = time.monotonic()
        with contextlib.suppress(wire.WireDecodeError):
            header = wire.decode_header(sample.payload.to_bytes())
            with self._lock:
                self.frame_arrivals[header.stamp] = now

    def state(self) -> wire.VehicleState | None:
        with self._lock:
            return self.states[-1][1] if self.states else None

    def mission_state(self) -> str:
        s = self.state()
        return s.mission_state if s is not None else "unknown"

    def event_texts(self) -> list[str]:
        with self._lock:
            return [e.text for e in self.events]

    def wait_for(self, predicate: Callable[[], bool], timeout: float, poll: float = 0.1) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(poll)
        return predicate()

    def close(self) -> None:
        for sub in self._subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        self.session.close()
