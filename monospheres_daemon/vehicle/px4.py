"""PX4 through MAVSDK 4.x (native binding, no mavsdk_server): the :class:`Vehicle` interface for PX4.

Telemetry streams are consumed by background tasks into one cached :class:`VehicleTelemetry`.
Setpoints go out as ``SET_POSITION_TARGET_LOCAL_NED`` (position + velocity + acceleration
feed-forward, yaw); MAVSDK re-sends the latest one at about 20 Hz by itself, so the daemon's own
watchdog must stop offboard when its control loop stalls. VIO odometry goes out as ``ODOMETRY``
(frame ``LOCAL_FRD``: the VIO frame is not north-aligned) through the Mocap plugin.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkError, System
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mocap import (
    AngularVelocityBody,
    Covariance,
    MocapAsync,
    PositionBody,
    Quaternion,
    SpeedBody,
)
from mavsdk.asyncio.plugins.mocap import Odometry as MocapOdometry
from mavsdk.asyncio.plugins.offboard import AccelerationNed, OffboardAsync, PositionNedYaw, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode as MavsdkFlightMode
from mavsdk.asyncio.plugins.telemetry import LandedState as MavsdkLandedState
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.geometry import ned_to_enu
from monospheres_daemon.vehicle.interface import VehicleCommandError, VehicleConnectionError, wait_local_position
from monospheres_daemon.vehicle.ned import attitude_from_ned, odometry_to_ned, setpoint_to_ned
from monospheres_daemon.vehicle.options import VehicleOptions
from monospheres_daemon.vehicle.telemetry import FlightMode, LandedState, VehicleTelemetry
from monospheres_daemon.vio import Odometry

log = logging.getLogger(__name__)

_FLIGHT_MODES: dict[MavsdkFlightMode, FlightMode] = {
    MavsdkFlightMode.UNKNOWN: FlightMode.UNKNOWN,
    MavsdkFlightMode.READY: FlightMode.READY,
    MavsdkFlightMode.TAKEOFF: FlightMode.TAKEOFF,
    MavsdkFlightMode.HOLD: FlightMode.HOLD,
    MavsdkFlightMode.MISSION: FlightMode.MISSION,
    MavsdkFlightMode.RETURN_TO_LAUNCH: FlightMode.RTL,
    MavsdkFlightMode.LAND: FlightMode.LAND,
    MavsdkFlightMode.OFFBOARD: FlightMode.OFFBOARD,
    MavsdkFlightMode.MANUAL: FlightMode.MANUAL,
    MavsdkFlightMode.ALTCTL: FlightMode.ALTCTL,
    MavsdkFlightMode.POSCTL: FlightMode.POSCTL,
    MavsdkFlightMode.ACRO: FlightMode.ACRO,
    MavsdkFlightMode.STABILIZED: FlightMode.STABILIZED,
}

_LANDED_STATES: dict[MavsdkLandedState, LandedState] = {
    MavsdkLandedState.UNKNOWN: LandedState.UNKNOWN,
    MavsdkLandedState.ON_GROUND: LandedState.ON_GROUND,
    MavsdkLandedState.IN_AIR: LandedState.IN_AIR,
    MavsdkLandedState.TAKING_OFF: LandedState.TAKING_OFF,
    MavsdkLandedState.LANDING: LandedState.LANDING,
}

#: Seconds between restarts of a telemetry stream that failed.
_STREAM_RETRY = 1.0
#: Seconds between repeated warnings of one kind.
_WARN_INTERVAL = 5.0


@dataclass(frozen=True)
class _Plugins:
    """The MAVSDK system and its plugins, present while connected."""

    system: System
    telemetry: TelemetryAsync
    action: ActionAsync
    offboard: OffboardAsync
    mocap: MocapAsync


class Px4Vehicle:
    """PX4 over MAVSDK. Create, ``await connect()``, use, ``await close()``.

    ``clock`` is the local monotonic clock (s) used for telemetry stamps and odometry thinning.
    """

    def __init__(self, options: VehicleOptions, clock: Callable[[], float] = time.monotonic) -> None:
        self._o = options
        self._clock = clock
        self._sdk: Mavsdk | None = None
        self._plugins: _Plugins | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._t = VehicleTelemetry()
        self._last_odometry = -math.inf
        self._warned: dict[str, float] = {}
        #: Setpoints and odometry messages dropped because they were not finite.
        self.dropped_setpoints = 0
        self.dropped_odometry = 0

    # --- link ------------------------------------------------------------------------------------------

    async def connect(self) -> None:
        cfg = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        self._sdk = Mavsdk(cfg)
        try:
            await self._sdk.add_any_connection(self._o.connection_url)
        except MavsdkError as e:
            await self.close()
            raise VehicleConnectionError(f"cannot open {self._o.connection_url}: {e}") from e
        system = await self._sdk.first_autopilot(timeout_s=self._o.connect_timeout)
        if system is None:
            await self.close()
            raise VehicleConnectionError(
                f"no autopilot heartbeat on {self._o.connection_url} within {self._o.connect_timeout:.1f} s"
            )
        plugins = _Plugins(
            system, TelemetryAsync(system), ActionAsync(system), OffboardAsync(system), MocapAsync(system)
        )
        self._plugins = plugins
        self._t = self._t.updated(self._clock(), connected=True)
        self._start_streams(plugins)
        await self._request_rates(plugins.telemetry)
        log.info("connected to PX4 on %s", self._o.connection_url)

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        if self._sdk is not None:
            self._sdk.destroy()
            self._sdk = None
        self._plugins = None
        self._t = self._t.updated(self._clock(), connected=False)

    async def wait_ready(self, timeout: float) -> VehicleTelemetry:
        return await wait_local_position(self, timeout)

    def telemetry(self) -> VehicleTelemetry:
        return self._t

    # --- commands ----------------------------------------------------------------------------------------

    async def arm(self) -> None:
        await self._command("arm", self._connected().action.arm())

    async def takeoff(self, altitude: float) -> None:
        if not (math.isfinite(altitude) and altitude > 0.0):
            raise VehicleCommandError("takeoff", "INVALID_ARGUMENT", f"altitude {altitude!r} m")
        action = self._connected().action
        await self._command("takeoff", action.set_takeoff_altitude(float(altitude)))
        await self._command("takeoff", action.takeoff())

    async def start_offboard(self, initial: Setpoint) -> None:
        if not initial.is_finite():
            raise VehicleCommandError("start_offboard", "INVALID_ARGUMENT", "initial setpoint is not finite")
        offboard = self._connected().offboard
        await self._command("start_offboard", self._set_setpoint(offboard, initial))
        await self._command("start_offboard", offboard.start())

    async def send_setpoint(self, sp: Setpoint) -> None:
        if not sp.is_finite():
            self.dropped_setpoints += 1
            self._warn("setpoint", "dropped %d non-finite setpoints", self.dropped_setpoints)
            return
        try:
            await self._set_setpoint(self._connected().offboard, sp)
        except MavsdkError as e:
            self._warn("setpoint-error", "setpoint not sent: %s", e)

    async def stop_offboard(self) -> None:
        await self._command("stop_offboard", self._connected().offboard.stop())

    async def hold(self) -> None:
        await self._command("hold", self._connected().action.hold())

    def emergency_hold(self) -> None:
        """Command hold from any thread without the asyncio loop (the daemon's control-loop watchdog).

        Calls MAVSDK's synchronous Action plugin, which the asyncio plugin otherwise runs in an executor, so it
        works while the loop is stalled; blocks until PX4 answers.

        Raises:
            VehicleCommandError: PX4 refused or did not answer.
        """
        try:
            self._connected().action._plugin.hold()
        except MavsdkError as e:
            result = getattr(e, "result", None)
            raise VehicleCommandError("emergency_hold", getattr(result, "name", str(result)), str(e)) from e

    async def land(self) -> None:
        await self._command("land", self._connected().action.land())

    async def return_to_launch(self) -> None:
        await self._command("return_to_launch", self._connected().action.return_to_launch())

    async def send_odometry(self, odom: Odometry) -> None:
        now = self._clock()
        if now - self._last_odometry < 1.0 / self._o.odometry_max_rate:
            return
        if not (odom.T_world_body.is_finite() and np.isfinite(odom.velocity).all()):
            self.dropped_odometry += 1
            self._warn("odometry", "dropped %d non-finite odometry messages", self.dropped_odometry)
            return
        self._last_odometry = now
        ned = odometry_to_ned(odom)
        nan_cov = Covariance([math.nan])
        msg = MocapOdometry(
            time_usec=int(odom.stamp * 1e6),
            frame_id=MocapOdometry.MavFrame.LOCAL_FRD,
            position_body=PositionBody(*map(float, ned.position)),
            q=Quaternion(*map(float, ned.quaternion_wxyz)),
            speed_body=SpeedBody(*map(float, ned.velocity_body)),
            angular_velocity_body=AngularVelocityBody(*map(float, ned.angular_velocity_body)),
            pose_covariance=Covariance([float(c) for c in ned.pose_covariance])
            if np.isfinite(ned.pose_covariance).all()
            else nan_cov,
            velocity_covariance=nan_cov,
            estimator_type=MocapOdometry.MavEstimatorType.VIO,
        )
        try:
            await self._connected().mocap.set_odometry(msg)
        except MavsdkError as e:
            self._warn("odometry-error", "odometry not sent: %s", e)

    # --- internals ------------------------------------------------------------------------------------------

    def _connected(self) -> _Plugins:
        if self._plugins is None:
            raise VehicleConnectionError("not connected: call connect() first")
        return self._plugins

    async def _command(self, name: str, call: Awaitable[Any]) -> None:
        try:
            await asyncio.wait_for(call, self._o.command_timeout)
        except MavsdkError as e:
            result = getattr(e, "result", None)
            raise VehicleCommandError(name, getattr(result, "name", str(result)), str(e)) from e
        except TimeoutError as e:
            raise VehicleCommandError(name, "TIMEOUT", f"no answer within {self._o.command_timeout:.1f} s") from e

    @staticmethod
    async def _set_setpoint(offboard: OffboardAsync, sp: Setpoint) -> None:
        ned = setpoint_to_ned(sp)
        p, v, a = (tuple(map(float, x)) for x in (ned.position, ned.velocity, ned.acceleration))
        await offboard.set_position_velocity_acceleration_ned(
            PositionNedYaw(*p, ned.yaw_deg), VelocityNedYaw(*v, ned.yaw_deg), AccelerationNed(*a)
        )

    def _warn(self, kind: str, fmt: str, *args: object) -> None:
        now = self._clock()
        if now - self._warned.get(kind, -math.inf) >= _WARN_INTERVAL:
            self._warned[kind] = now
            log.warning(fmt, *args)

    async def _request_rates(self, tp: TelemetryAsync) -> None:
        for name, call in (
            ("position_velocity_ned", tp.set_rate_position_velocity_ned),
            ("attitude_quaternion", tp.set_rate_attitude_quaternion),
        ):
            try:
                await asyncio.wait_for(call(self._o.telemetry_rate), self._o.command_timeout)
            except (TimeoutError, MavsdkError) as e:
                log.warning("PX4 did not accept the %s rate %.0f Hz: %r", name, self._o.telemetry_rate, e)

    def _start_streams(self, plugins: _Plugins) -> None:
        tp, system = plugins.telemetry, plugins.system
        streams: list[tuple[str, Callable[[], AsyncIterator[Any]], Callable[[Any], dict[str, Any]]]] = [
            ("position_velocity_ned", tp.subscribe_position_velocity_ned, self._position_changes),
            ("attitude_quaternion", tp.subscribe_attitude_quaternion, self._attitude_changes),
            ("battery", tp.subscribe_battery, self._battery_changes),
            ("flight_mode", tp.subscribe_flight_mode, self._mode_changes),
            ("armed", tp.subscribe_armed, lambda a: {"armed": bool(a)}),
            ("landed_state", tp.subscribe_landed_state, self._landed_changes),
            ("health", tp.subscribe_health, lambda h: {"local_position_ok": bool(h.is_local_position_ok)}),
            ("home", tp.subscribe_home, self._home_changes),
            ("connection", system.is_connected_state, lambda c: {"connected": bool(c)}),
        ]
        self._tasks = [
            asyncio.create_task(self._consume(name, subscribe, changes), name=f"px4-{name}")
            for name, subscribe, changes in streams
        ]

    async def _consume(
        self,
        name: str,
        subscribe: Callable[[], AsyncIterator[Any]],
        changes: Callable[[Any], dict[str, Any]],
    ) -> None:
        """Feed one MAVSDK stream into the cached telemetry; a failing stream is logged and restarted."""
        while True:
            try:
                async for item in subscribe():
                    self._t = self._t.updated(self._clock(), **changes(item))
            except asyncio.CancelledError:
                raise
            except Exception as e:  # a malformed update must not end telemetry
                self._warn(f"stream-{name}", "telemetry stream %s failed (%r); restarting", name, e)
            await asyncio.sleep(_STREAM_RETRY)

    def _position_changes(self, pv: Any) -> dict[str, Any]:
        p = np.array([pv.position.north_m, pv.position.east_m, pv.position.down_m], dtype=np.float64)
        v = np.array([pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s], dtype=np.float64)
        return {"position": ned_to_enu(p), "velocity": ned_to_enu(v), "position_stamp": self._clock()}

    @staticmethod
    def _attitude_changes(q: Any) -> dict[str, Any]:
        wxyz = np.array([q.w, q.x, q.y, q.z], dtype=np.float64)
        if not (np.isfinite(wxyz).all() and np.linalg.norm(wxyz) > 0.5):
            return {}
        r = attitude_from_ned(wxyz)
        return {"attitude": r, "yaw": float(np.arctan2(r[1, 0], r[0, 0]))}

    @staticmethod
    def _mode_changes(m: Any) -> dict[str, Any]:
        return {"flight_mode": _FLIGHT_MODES.get(m, FlightMode.UNKNOWN)}

    @staticmethod
    def _landed_changes(s: Any) -> dict[str, Any]:
        return {"landed_state": _LANDED_STATES.get(s, LandedState.UNKNOWN)}

    @staticmethod
    def _battery_changes(b: Any) -> dict[str, Any]:
        remaining = float(b.remaining_percent) / 100.0 if math.isfinite(b.remaining_percent) else math.nan
        return {"battery_remaining": remaining, "battery_voltage": float(b.voltage_v)}

    @staticmethod
    def _home_changes(h: Any) -> dict[str, Any]:
        p = np.array([h.local_north_m, h.local_east_m, h.local_down_m], dtype=np.float64)
        return {"home_position": ned_to_enu(p)} if np.isfinite(p).all() else {}
