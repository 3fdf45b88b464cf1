"""ArduPilot (ArduCopter 4.x) through pymavlink: the :class:`Vehicle` interface for ArduPilot.

A receive thread parses every datagram on its own (malformed ones are counted in ``bad_messages`` and
dropped), caches telemetry (HEARTBEAT mode and armed state, LOCAL_POSITION_NED, ATTITUDE(_QUATERNION),
SYS_STATUS / BATTERY_STATUS, EXTENDED_SYS_STATE, HOME_POSITION, EKF_STATUS_REPORT, GPS_GLOBAL_ORIGIN),
sends the companion's HEARTBEAT at 1 Hz and hands COMMAND_ACKs to the waiting command.

External control is GUIDED: ``start_offboard`` switches to GUIDED and sends the first
SET_POSITION_TARGET_LOCAL_NED (``MAV_FRAME_LOCAL_NED``, relative to the EKF origin, position + velocity +
acceleration + yaw on all axes). A background task re-sends the latest setpoint at
``ardupilot.setpoint_resend_rate`` so GUIDED's 3 s target timeout never fires while the daemon's loop
runs; a re-sent setpoint older than ``ardupilot.setpoint_stale`` carries no velocity or acceleration
(the vehicle stops at it). When the loop stalls the re-sending stops with it and ArduPilot's timeout
stops the vehicle; ``emergency_hold()`` (any thread) switches to BRAKE or LOITER at once. A mode change
by a pilot or a failsafe shows in ``telemetry().flight_mode`` and ends the re-sending.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

os.environ["MAVLINK20"] = "1"  # before the first import of mavutil: MAVLink 2 dialect

from pymavlink import mavutil

from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.geometry import ned_to_enu
from monospheres_daemon.vehicle.interface import VehicleCommandError, VehicleConnectionError, wait_local_position
from monospheres_daemon.vehicle.ned import attitude_from_ned, odometry_to_ned, setpoint_to_ned
from monospheres_daemon.vehicle.options import VehicleOptions
from monospheres_daemon.vehicle.telemetry import FlightMode, LandedState, VehicleTelemetry
from monospheres_daemon.vio import Odometry

log = logging.getLogger(__name__)
mav = mavutil.mavlink

#: ArduCopter custom modes (HEARTBEAT ``custom_mode``) as interface flight modes.
COPTER_MODES: dict[int, FlightMode] = {
    mav.COPTER_MODE_STABILIZE: FlightMode.STABILIZED,
    mav.COPTER_MODE_ACRO: FlightMode.ACRO,
    mav.COPTER_MODE_ALT_HOLD: FlightMode.ALTCTL,
    mav.COPTER_MODE_AUTO: FlightMode.MISSION,
    mav.COPTER_MODE_GUIDED: FlightMode.GUIDED,
    mav.COPTER_MODE_LOITER: FlightMode.HOLD,
    mav.COPTER_MODE_RTL: FlightMode.RTL,
    mav.COPTER_MODE_LAND: FlightMode.LAND,
    mav.COPTER_MODE_DRIFT: FlightMode.MANUAL,
    mav.COPTER_MODE_SPORT: FlightMode.ALTCTL,
    mav.COPTER_MODE_POSHOLD: FlightMode.POSCTL,
    mav.COPTER_MODE_BRAKE: FlightMode.HOLD,
    mav.COPTER_MODE_SMART_RTL: FlightMode.RTL,
    mav.COPTER_MODE_AUTO_RTL: FlightMode.RTL,
}
_HOLD_MODES = {"brake": mav.COPTER_MODE_BRAKE, "loiter": mav.COPTER_MODE_LOITER}
_LANDED_STATES: dict[int, LandedState] = {
    mav.MAV_LANDED_STATE_ON_GROUND: LandedState.ON_GROUND,
    mav.MAV_LANDED_STATE_IN_AIR: LandedState.IN_AIR,
    mav.MAV_LANDED_STATE_TAKEOFF: LandedState.TAKING_OFF,
    mav.MAV_LANDED_STATE_LANDING: LandedState.LANDING,
}
#: This companion's MAVLink address (same system as the autopilot, onboard-computer component).
SOURCE_SYSTEM = 1
SOURCE_COMPONENT = mav.MAV_COMP_ID_ONBOARD_COMPUTER
#: No autopilot heartbeat for this long (s): disconnected.
HEARTBEAT_TIMEOUT = 3.0
#: An unanswered COMMAND_LONG is sent again after this long (s), until ``command_timeout``.
_COMMAND_RETRY = 1.0
#: Seconds between repeated warnings of one kind.
_WARN_INTERVAL = 5.0
#: The receive thread wakes at least this often (s) to send heartbeats and check the link.
_POLL = 0.05
_EKF_POSITION = mav.EKF_POS_HORIZ_REL | mav.EKF_POS_VERT_ABS
_ALL_AXES = 0  # SET_POSITION_TARGET type_mask: position, velocity, acceleration, yaw and yaw rate given


def pymavlink_address(url: str) -> tuple[str, dict[str, Any]]:
    """The pymavlink device string and keyword arguments of a MAVSDK-style or pymavlink URL.

    Accepts ``udpin``, ``udpout``, ``tcp``, ``tcpin`` (``scheme://host:port`` or ``scheme:host:port``) and
    ``serial:///dev/ttyX:baud``.

    Raises:
        VehicleConnectionError: another scheme (broadcast and multicast are never used).
    """
    scheme, sep, rest = url.partition(":")
    rest = rest.removeprefix("//")
    if sep and rest and scheme in ("udpin", "udpout", "tcp", "tcpin"):
        return f"{scheme}:{rest}", {}
    if sep and rest and scheme == "serial":
        device, _, baud = rest.rpartition(":")
        if device and baud.isdigit():
            return device, {"baud": int(baud)}
    raise VehicleConnectionError(
        f"unsupported MAVLink URL {url!r}: use udpin://, udpout://, tcp://, tcpin:// or serial:///dev/X:baud"
    )


def result_name(result: int) -> str:
    """A MAV_RESULT as a :class:`VehicleCommandError` result: ``COMMAND_DENIED``, ``COMMAND_FAILED``, ..."""
    entry = mav.enums["MAV_RESULT"].get(result)
    return "COMMAND_" + entry.name.removeprefix("MAV_RESULT_") if entry is not None else f"COMMAND_RESULT_{result}"


@dataclass
class _AckWaiter:
    """A command waiting for its COMMAND_ACK; ``wake`` is called from the receive thread when it arrives."""

    command: int
    done: threading.Event = field(default_factory=threading.Event)
    result: int | None = None
    in_progress: bool = False
    wake: Callable[[], None] | None = None


class ArduPilotVehicle:
    """ArduPilot over pymavlink. Create, ``await connect()``, use, ``await close()``.

    ``clock`` is the local monotonic clock (s) used for telemetry stamps, link timeouts and thinning.
    """

    def __init__(self, options: VehicleOptions, clock: Callable[[], float] = time.monotonic) -> None:
        self._o = options
        self._ap = options.ardupilot
        self._clock = clock
        self._boot = clock()
        self._conn: Any = None
        self._datagrams = False
        self._parser = _parser()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._send_lock = threading.Lock()
        self._waiters_lock = threading.Lock()
        self._waiters: dict[int, list[_AckWaiter]] = {}
        self._t = VehicleTelemetry()
        self._target: tuple[int, int] | None = None  # the autopilot's (system, component)
        self._heartbeat_at = -math.inf
        self._has_quaternion = False
        self._setpoint: Setpoint | None = None
        self._setpoint_at = -math.inf
        self._sent_at = -math.inf
        self._streaming = False
        self._guided_seen = False
        self._resender: asyncio.Task[None] | None = None
        self._last_odometry = -math.inf
        self._warned: dict[str, float] = {}
        #: The EKF origin the autopilot reported (GPS_GLOBAL_ORIGIN): latitude, longitude (deg), altitude (m).
        self.ekf_origin: tuple[float, float, float] | None = None
        #: Setpoints and odometry dropped because they were not finite.
        self.dropped_setpoints = 0
        self.dropped_odometry = 0
        #: MAVLink received: messages parsed, malformed data and unusable values dropped.
        self.messages = 0
        self.bad_messages = 0

    # --- link ------------------------------------------------------------------------------------------

    async def connect(self) -> None:
        device, kwargs = pymavlink_address(self._o.connection_url)
        try:
            conn = mavutil.mavlink_connection(device, source_system=SOURCE_SYSTEM,
                                              source_component=SOURCE_COMPONENT, **kwargs)
            if device.startswith("udpout:") and _is_loopback(device.split(":")[1]):
                conn.port.bind(("127.0.0.1", 0))  # the default would be every interface
        except (OSError, ValueError) as e:
            raise VehicleConnectionError(f"cannot open {self._o.connection_url}: {e}") from e
        self._conn = conn
        self._datagrams = device.startswith("udp")
        self._stop.clear()
        self._thread = threading.Thread(target=self._receive_loop, name="ardupilot-rx", daemon=True)
        self._thread.start()
        deadline = self._clock() + self._o.connect_timeout
        while not self._t.connected:
            if self._clock() >= deadline:
                await self.close()
                raise VehicleConnectionError(
                    f"no autopilot heartbeat on {self._o.connection_url} within {self._o.connect_timeout:.1f} s"
                )
            await asyncio.sleep(0.02)
        if self._ap.set_ekf_origin:
            await self._set_origin()
        await self._request_rates()
        log.info("connected to ArduPilot system %s on %s", self._target, self._o.connection_url)

    async def close(self) -> None:
        self._stop_streaming()
        if self._resender is not None:
            self._resender.cancel()
            await asyncio.gather(self._resender, return_exceptions=True)
            self._resender = None
        self._stop.set()
        if self._thread is not None:
            await asyncio.to_thread(self._thread.join, 2.0)
            self._thread = None
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        self._target = None
        self._t = self._t.updated(self._clock(), connected=False)

    async def wait_ready(self, timeout: float) -> VehicleTelemetry:
        return await wait_local_position(self, timeout)

    def telemetry(self) -> VehicleTelemetry:
        return self._t

    # --- commands ----------------------------------------------------------------------------------------

    async def arm(self) -> None:
        """Switch to GUIDED (unless in it) and arm: ArduCopter takes off from GUIDED."""
        await self._ensure_guided("arm")
        await self._command("arm", mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    async def takeoff(self, altitude: float) -> None:
        if not (math.isfinite(altitude) and altitude > 0.0):
            raise VehicleCommandError("takeoff", "INVALID_ARGUMENT", f"altitude {altitude!r} m")
        await self._ensure_guided("takeoff")
        await self._command("takeoff", mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, float(altitude))

    async def start_offboard(self, initial: Setpoint) -> None:
        if not initial.is_finite():
            raise VehicleCommandError("start_offboard", "INVALID_ARGUMENT", "initial setpoint is not finite")
        self._connected()
        self._remember(initial)
        await self._set_mode("start_offboard", mav.COPTER_MODE_GUIDED)
        self._transmit(initial)
        self._guided_seen = False
        self._streaming = True
        if self._resender is None or self._resender.done():
            self._resender = asyncio.create_task(self._resend_setpoints(), name="ardupilot-setpoints")

    async def send_setpoint(self, sp: Setpoint) -> None:
        if not sp.is_finite():
            self.dropped_setpoints += 1
            self._warn("setpoint", "dropped %d non-finite setpoints", self.dropped_setpoints)
            return
        self._connected()
        self._remember(sp)
        self._transmit(sp)

    async def stop_offboard(self) -> None:
        await self.hold()

    async def hold(self) -> None:
        self._stop_streaming()
        await self._set_mode("hold", _HOLD_MODES[self._ap.hold_mode])

    def emergency_hold(self) -> None:
        """Switch to BRAKE (or LOITER, ``ardupilot.hold_mode``) from any thread, without the asyncio loop.

        For the daemon's control-loop watchdog; blocks until ArduPilot answers (``command_timeout``).

        Raises:
            VehicleCommandError: ArduPilot refused or did not answer.
        """
        self._stop_streaming()
        self._command_blocking("emergency_hold", mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                               float(_HOLD_MODES[self._ap.hold_mode]))

    async def land(self) -> None:
        self._stop_streaming()
        await self._set_mode("land", mav.COPTER_MODE_LAND)

    async def return_to_launch(self) -> None:
        self._stop_streaming()
        await self._set_mode("return_to_launch", mav.COPTER_MODE_RTL)

    async def send_odometry(self, odom: Odometry) -> None:
        """ODOMETRY (frame LOCAL_FRD, child BODY_FRD: the VIO frame is not north-aligned), thinned."""
        now = self._clock()
        if now - self._last_odometry < 1.0 / self._o.odometry_max_rate:
            return
        if not (odom.T_world_body.is_finite() and np.isfinite(odom.velocity).all()
                and np.isfinite(odom.angular_velocity).all()):
            self.dropped_odometry += 1
            self._warn("odometry", "dropped %d non-finite odometry messages", self.dropped_odometry)
            return
        conn = self._connected()
        self._last_odometry = now
        ned = odometry_to_ned(odom)
        cov = [float(c) for c in ned.pose_covariance] if np.isfinite(ned.pose_covariance).all() else [math.nan] * 21
        with self._send_lock:
            conn.mav.odometry_send(
                int(odom.stamp * 1e6), mav.MAV_FRAME_LOCAL_FRD, mav.MAV_FRAME_BODY_FRD,
                *map(float, ned.position), [float(q) for q in ned.quaternion_wxyz],
                *map(float, ned.velocity_body), *map(float, ned.angular_velocity_body),
                cov, [math.nan] * 21, 0, mav.MAV_ESTIMATOR_TYPE_VIO, 0,
            )

    # --- setpoints ------------------------------------------------------------------------------------------

    def _remember(self, sp: Setpoint) -> None:
        self._setpoint = sp
        self._setpoint_at = self._clock()

    def _transmit(self, sp: Setpoint) -> None:
        """Send one SET_POSITION_TARGET_LOCAL_NED (all axes given) to the autopilot."""
        target = self._target
        conn = self._conn
        if target is None or conn is None:
            return
        ned = setpoint_to_ned(sp)
        t_ms = int((self._clock() - self._boot) * 1000) & 0xFFFFFFFF
        with self._send_lock:
            conn.mav.set_position_target_local_ned_send(
                t_ms, target[0], target[1], mav.MAV_FRAME_LOCAL_NED, _ALL_AXES,
                *map(float, ned.position), *map(float, ned.velocity), *map(float, ned.acceleration),
                ned.yaw, ned.yaw_rate,
            )
        self._sent_at = self._clock()

    async def _resend_setpoints(self) -> None:
        """Keep GUIDED's target alive while streaming; stop when a pilot or failsafe took another mode."""
        period = 1.0 / self._ap.setpoint_resend_rate
        while True:
            await asyncio.sleep(period / 2)
            if not self._streaming:
                continue
            mode = self._t.flight_mode
            if mode == FlightMode.GUIDED:
                self._guided_seen = True
            elif self._guided_seen:
                log.warning("vehicle left GUIDED for %s: setpoints stop", mode.value)
                self._stop_streaming()
                continue
            now = self._clock()
            if self._setpoint is None or now - self._sent_at < period:
                continue
            sp = self._setpoint
            if now - self._setpoint_at > self._ap.setpoint_stale:
                sp = Setpoint.hold(sp.position, sp.yaw)
            self._transmit(sp)

    def _stop_streaming(self) -> None:
        self._streaming = False

    # --- commands (internals) -------------------------------------------------------------------------------

    def _connected(self) -> Any:
        if self._conn is None or self._target is None:
            raise VehicleConnectionError("not connected: call connect() first")
        return self._conn

    async def _ensure_guided(self, name: str) -> None:
        if self._t.flight_mode != FlightMode.GUIDED:
            await self._set_mode(name, mav.COPTER_MODE_GUIDED)

    async def _set_mode(self, name: str, copter_mode: int) -> None:
        await self._command(name, mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, float(copter_mode))

    async def _command(self, name: str, command: int, *params: float) -> None:
        """COMMAND_LONG, re-sent every second until acknowledged or ``command_timeout``; raises on refusal."""
        self._connected()
        loop = asyncio.get_running_loop()
        woken = asyncio.Event()
        waiter = _AckWaiter(command, wake=lambda: loop.call_soon_threadsafe(woken.set))
        self._add_waiter(waiter)
        deadline = self._clock() + self._o.command_timeout
        try:
            attempt = 0
            while not waiter.done.is_set():
                remaining = deadline - self._clock()
                if remaining <= 0:
                    raise VehicleCommandError(name, "TIMEOUT", f"no answer within {self._o.command_timeout:.1f} s")
                if not waiter.in_progress:
                    self._send_command(command, attempt, params)
                    attempt += 1
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(woken.wait(), min(_COMMAND_RETRY, remaining))
        finally:
            self._remove_waiter(waiter)
        self._check_result(name, waiter)

    def _command_blocking(self, name: str, command: int, *params: float) -> None:
        """:meth:`_command` for threads other than the asyncio loop's."""
        self._connected()
        waiter = _AckWaiter(command)
        self._add_waiter(waiter)
        deadline = self._clock() + self._o.command_timeout
        try:
            attempt = 0
            while not waiter.done.is_set():
                remaining = deadline - self._clock()
                if remaining <= 0:
                    raise VehicleCommandError(name, "TIMEOUT", f"no answer within {self._o.command_timeout:.1f} s")
                if not waiter.in_progress:
                    self._send_command(command, attempt, params)
                    attempt += 1
                waiter.done.wait(min(_COMMAND_RETRY, remaining))
        finally:
            self._remove_waiter(waiter)
        self._check_result(name, waiter)

    def _send_command(self, command: int, confirmation: int, params: tuple[float, ...]) -> None:
        conn, target = self._conn, self._target
        if conn is None or target is None:
            raise VehicleConnectionError("link closed")
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        with self._send_lock:
            conn.mav.command_long_send(target[0], target[1], command, min(confirmation, 255), *p)

    @staticmethod
    def _check_result(name: str, waiter: _AckWaiter) -> None:
        if waiter.result != mav.MAV_RESULT_ACCEPTED:
            raise VehicleCommandError(name, result_name(int(waiter.result or 0)))

    def _add_waiter(self, waiter: _AckWaiter) -> None:
        with self._waiters_lock:
            self._waiters.setdefault(waiter.command, []).append(waiter)

    def _remove_waiter(self, waiter: _AckWaiter) -> None:
        with self._waiters_lock:
            waiters = self._waiters.get(waiter.command, [])
            if waiter in waiters:
                waiters.remove(waiter)

    async def _set_origin(self) -> None:
        """SET_GPS_GLOBAL_ORIGIN until GPS_GLOBAL_ORIGIN confirms it (the message has no COMMAND_ACK)."""
        lat, lon, alt = self._ap.ekf_origin
        deadline = self._clock() + self._o.command_timeout
        while self.ekf_origin is None and self._clock() < deadline:
            conn, target = self._conn, self._target
            if conn is None or target is None:
                return
            with self._send_lock:
                conn.mav.set_gps_global_origin_send(target[0], int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                    int(round(alt * 1000)), 0)
            for _ in range(int(_COMMAND_RETRY / 0.02)):
                if self.ekf_origin is not None:
                    break
                await asyncio.sleep(0.02)
        if self.ekf_origin is None:
            log.warning("ArduPilot did not confirm the EKF origin within %.1f s", self._o.command_timeout)
        elif not np.allclose(self.ekf_origin, (lat, lon, alt), atol=1e-6, rtol=0.0):
            log.warning("ArduPilot keeps its EKF origin %s instead of %s", self.ekf_origin, (lat, lon, alt))

    async def _request_rates(self) -> None:
        interval_us = 1e6 / self._o.telemetry_rate
        for msg_id in (mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
            try:
                await self._command("set_message_interval", mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)
            except VehicleCommandError as e:
                log.warning("ArduPilot did not accept %.0f Hz for message %d: %s", self._o.telemetry_rate, msg_id, e)
        for msg_id in (mav.MAVLINK_MSG_ID_HOME_POSITION, mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
            try:
                await self._command("request_message", mav.MAV_CMD_REQUEST_MESSAGE, msg_id)
            except VehicleCommandError as e:
                log.info("message %d not available yet: %s", msg_id, e)

    # --- the receive thread ------------------------------------------------------------------------------

    def _receive_loop(self) -> None:
        next_heartbeat = -math.inf
        while not self._stop.is_set():
            conn = self._conn
            if conn is None:
                return
            now = self._clock()
            if now >= next_heartbeat:
                next_heartbeat = now + 1.0
                self._send_heartbeat(conn)
            if self._t.connected and now - self._heartbeat_at > HEARTBEAT_TIMEOUT:
                self._warn("link", "no heartbeat from ArduPilot for %.1f s", HEARTBEAT_TIMEOUT)
                self._t = self._t.updated(now, connected=False)
            try:
                if not conn.select(_POLL):
                    continue
                data = conn.recv()
            except (OSError, ValueError) as e:  # closed under us or a transient socket error
                if self._stop.is_set():
                    return
                self._warn("recv", "MAVLink receive failed: %r", e)
                time.sleep(_POLL)
                continue
            if data:
                self._parse(data)

    def _send_heartbeat(self, conn: Any) -> None:
        try:
            with self._send_lock:
                conn.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                        mav.MAV_STATE_ACTIVE)
        except OSError as e:  # udpin before the autopilot's first datagram has no peer yet
            self._warn("heartbeat", "heartbeat not sent: %r", e)

    def _parse(self, data: bytes) -> None:
        """Handle the messages in ``data``; a datagram is parsed on its own, so junk cannot eat the next one."""
        try:
            msgs = self._parser.parse_buffer(bytes(data)) or []
        except Exception as e:  # malformed data: count and go on
            msgs = []
            self.bad_messages += 1
            self._warn("parse", "malformed MAVLink dropped (%d so far): %r", self.bad_messages, e)
            self._parser = _parser()
        if self._datagrams and self._parser.buf_len() > 0:
            self.bad_messages += 1
            self._parser = _parser()
        for msg in msgs:
            try:
                self._on_message(msg)
            except Exception as e:  # an unusable field must not end the receive thread
                self.bad_messages += 1
                self._warn("message", "MAVLink %s dropped: %r", msg.get_type(), e)

    def _on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.bad_messages += 1
            self._warn("bad-data", "malformed MAVLink dropped (%d so far)", self.bad_messages)
            return
        self.messages += 1
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT" and self._target is None and _is_autopilot(msg):
            if msg.autopilot != mav.MAV_AUTOPILOT_ARDUPILOTMEGA:
                log.warning("the autopilot at %s is not ArduPilot (MAV_AUTOPILOT %d)", source, msg.autopilot)
            self._target = source
        if source != self._target:
            return
        now = self._clock()
        changes = self._changes(kind, msg, now)
        if changes:
            self._t = self._t.updated(now, **changes)

    def _changes(self, kind: str, msg: Any, now: float) -> dict[str, Any]:
        if kind == "HEARTBEAT":
            self._heartbeat_at = now
            mode = FlightMode.UNKNOWN
            if msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                mode = COPTER_MODES.get(msg.custom_mode, FlightMode.UNKNOWN)
            return {"connected": True, "armed": bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED),
                    "flight_mode": mode}
        if kind == "COMMAND_ACK":
            if getattr(msg, "target_system", 0) in (0, SOURCE_SYSTEM) and \
                    getattr(msg, "target_component", 0) in (0, SOURCE_COMPONENT):
                self._resolve(msg.command, msg.result)
            return {}
        if kind == "LOCAL_POSITION_NED":
            p = _finite([msg.x, msg.y, msg.z], kind)
            v = _finite([msg.vx, msg.vy, msg.vz], kind)
            return {"position": ned_to_enu(p), "velocity": ned_to_enu(v), "position_stamp": now}
        if kind == "ATTITUDE_QUATERNION":
            self._has_quaternion = True
            return _attitude(_finite([msg.q1, msg.q2, msg.q3, msg.q4], kind))
        if kind == "ATTITUDE" and not self._has_quaternion:
            rpy = _finite([msg.roll, msg.pitch, msg.yaw], kind)
            x, y, z, w = Rotation.from_euler("ZYX", rpy[::-1]).as_quat()
            return _attitude(np.array([w, x, y, z]))
        if kind == "SYS_STATUS":
            out: dict[str, Any] = {}
            if msg.voltage_battery not in (0, 0xFFFF):
                out["battery_voltage"] = msg.voltage_battery / 1000.0
            if 0 <= msg.battery_remaining <= 100:
                out["battery_remaining"] = msg.battery_remaining / 100.0
            return out
        if kind == "BATTERY_STATUS":
            cells = [v for v in msg.voltages if v != 0xFFFF]
            out = {"battery_voltage": sum(cells) / 1000.0} if cells else {}
            if 0 <= msg.battery_remaining <= 100:
                out["battery_remaining"] = msg.battery_remaining / 100.0
            return out
        if kind == "EXTENDED_SYS_STATE":
            return {"landed_state": _LANDED_STATES.get(msg.landed_state, LandedState.UNKNOWN)}
        if kind == "HOME_POSITION":
            return {"home_position": ned_to_enu(_finite([msg.x, msg.y, msg.z], kind))}
        if kind == "EKF_STATUS_REPORT":
            ok = (msg.flags & _EKF_POSITION) == _EKF_POSITION and not msg.flags & mav.EKF_CONST_POS_MODE
            return {"local_position_ok": bool(ok)}
        if kind == "GPS_GLOBAL_ORIGIN":
            self.ekf_origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        elif kind == "STATUSTEXT":
            log.info("ArduPilot: %s", msg.text)
        return {}

    def _resolve(self, command: int, result: int) -> None:
        with self._waiters_lock:
            waiters = self._waiters.get(command)
            if not waiters:
                return
            waiter = waiters[0]
            if result == mav.MAV_RESULT_IN_PROGRESS:
                waiter.in_progress = True
                return
            waiters.pop(0)
        waiter.result = result
        waiter.done.set()
        if waiter.wake is not None:
            waiter.wake()

    def _warn(self, kind: str, fmt: str, *args: object) -> None:
        now = self._clock()
        if now - self._warned.get(kind, -math.inf) >= _WARN_INTERVAL:
            self._warned[kind] = now
            log.warning(fmt, *args)


def _parser() -> Any:
    """A MAVLink 2 parser that returns BAD_DATA for corrupt frames instead of raising."""
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    return parser


def _is_autopilot(msg: Any) -> bool:
    return msg.autopilot != mav.MAV_AUTOPILOT_INVALID and msg.type not in (
        mav.MAV_TYPE_GCS, mav.MAV_TYPE_ONBOARD_CONTROLLER)


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def _finite(values: Any, kind: str) -> np.ndarray:
    a = np.asarray(values, dtype=np.float64)
    if not np.isfinite(a).all():
        raise ValueError(f"{kind} with non-finite values")
    return a


def _attitude(wxyz: np.ndarray) -> dict[str, Any]:
    if np.linalg.norm(wxyz) < 0.5:
        raise ValueError("attitude quaternion is not a rotation")
    r = attitude_from_ned(wxyz)
    return {"attitude": r, "yaw": float(np.arctan2(r[1, 0], r[0, 0]))}
