"""The project's SITL vehicle: a MAVLink autopilot on loopback that behaves like PX4 towards MAVSDK.

It steps :class:`MulticopterDynamics` and :class:`Battery` at a fixed rate in (scaled) real time,
runs :class:`Px4Commander` for modes, arming and failsafes, and speaks MAVLink 2 over three UDP links,
all bound to 127.0.0.1 (never broadcast):

- autopilot link: ``udpout`` to ``127.0.0.1:14540`` where the companion (MAVSDK ``udpin://127.0.0.1:14540``)
  listens, as PX4 SITL's onboard link does. HEARTBEAT, SYS_STATUS, LOCAL_POSITION_NED, ATTITUDE(_QUATERNION),
  GLOBAL_POSITION_INT, EXTENDED_SYS_STATE, BATTERY_STATUS, HOME_POSITION; COMMAND_ACK for every command.
- control link: ``udpin`` on ``127.0.0.1:18570`` for an operator or a test (the role of QGC): the same
  commands (a DO_SET_MODE here is a pilot's mode change), plus ``MAV_CMD_BATTERY_RESET`` (42651,
  param2 = remaining percent) to inject a low battery.
- truth link: ``udpout`` to ``127.0.0.1:14560``: the true body pose as LOCAL_POSITION_NED +
  ATTITUDE_QUATERNION for the simulated VIO adapter (the same messages a PX4 SITL streams).

World ENU (the simulator) is converted to the autopilot's local NED here, at this boundary only.
"""

from __future__ import annotations

import logging
import math
import os
import select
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
from monospheres_daemon.geometry import rotation_flu_enu_to_frd_ned, wrap_angle
from monospheres_daemon.sim.battery import Battery
from monospheres_daemon.sim.dynamics import MulticopterDynamics, MulticopterState
from monospheres_daemon.sim.options import SimOptions
from monospheres_daemon.sim.px4_modes import (
    PX4_PARAM_NAMES,
    CommandResult,
    Px4Commander,
    Px4Mode,
    Px4Params,
    mode_from_px4,
    params_with,
)

log = logging.getLogger(__name__)
mav = mavutil.mavlink

LOOPBACK = "127.0.0.1"
#: PX4 SITL's default origin (lat deg, lon deg, alt m AMSL); GLOBAL_POSITION_INT is derived from it.
ORIGIN = (47.397742, 8.545594, 488.0)
_EARTH_RADIUS = 6_378_137.0
#: PX4's "force" magic for ARM_DISARM param2.
_FORCE = 21196.0

#: Default message rates on the autopilot link (Hz), like PX4's onboard-mode MAVLink instance.
DEFAULT_RATES: dict[int, float] = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mav.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
}

_SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
)


@dataclass(frozen=True)
class SitlLinks:
    """UDP ports on 127.0.0.1; a port of 0 disables that link (the autopilot link is always on)."""

    autopilot_port: int = 14540
    control_port: int = 18570
    truth_port: int = 14560


@dataclass
class SitlStats:
    """Counters of what the SITL vehicle received."""

    messages: int = 0
    bad_data: int = 0
    commands: int = 0
    commands_unsupported: int = 0
    setpoints: int = 0
    setpoints_dropped: int = 0
    odometry: int = 0
    params_set: int = 0
    by_type: dict[str, int] = field(default_factory=dict)


@dataclass
class _Link:
    name: str
    conn: Any  # mavutil.mavudp
    rates: dict[int, float]
    due: dict[int, float] = field(default_factory=dict)
    parser: Any = field(default_factory=lambda: _parser())


def _parser() -> Any:
    """A MAVLink 2 parser that returns BAD_DATA for corrupt frames instead of raising."""
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    return parser


class SitlVehicle:
    """The simulated PX4 vehicle. ``open()``, then ``run(stop)`` (real time) or ``tick()`` per step.

    Args:
        sim: dynamics and battery options (``sim.dynamics``, ``sim.battery``).
        params: the PX4 parameters honoured (:class:`Px4Params`).
        start_position: ``(3,)`` world ENU (m); the vehicle starts on the ground below it.
        start_yaw: ENU heading (rad).
        ground_height: world z of the ground (m).
        links: UDP ports.
        rate: physics steps per simulated second (Hz).
        realtime_factor: simulated seconds per wall-clock second.
        seed: seed of the dynamics' disturbance.
        clock: wall clock (s), injectable for tests.
    """

    #: The autopilot named in the log (the ArduPilot flavour subclasses this shell).
    autopilot_name = "PX4"

    def __init__(
        self,
        sim: SimOptions,
        params: Px4Params,
        start_position: np.ndarray,
        start_yaw: float,
        ground_height: float = 0.0,
        links: SitlLinks | None = None,
        rate: float = 100.0,
        realtime_factor: float = 1.0,
        seed: int = 0,
        clock: Callable[[], float] = time.monotonic,
        system_id: int = 1,
    ) -> None:
        if not (rate > 0 and realtime_factor > 0):
            raise ValueError(f"rate {rate} Hz and realtime factor {realtime_factor} must be positive")
        start = np.asarray(start_position, dtype=np.float64).reshape(3).copy()
        start[2] = ground_height
        self.dynamics = MulticopterDynamics(sim.dynamics, start, start_yaw, seed=seed, ground_height=ground_height)
        self.battery = Battery(sim.battery)
        self._cells = sim.battery.cells
        self.commander = self._create_commander(params, start)
        self.links = links or SitlLinks()
        self.dt = 1.0 / rate
        self.realtime_factor = realtime_factor
        self.stats = SitlStats()
        self.system_id = system_id
        self._clock = clock
        self._wall0 = math.nan
        self._t = 0.0  # simulated time since boot (s)
        self._state: MulticopterState = self.dynamics.state
        self._ap: _Link | None = None
        self._control: _Link | None = None
        self._truth: _Link | None = None
        self._home_sent_version = -1

    # --- lifecycle ------------------------------------------------------------------------------------------

    def open(self) -> None:
        """Create the three loopback sockets."""
        self._ap = _Link("autopilot", self._udp(f"udpout:{LOOPBACK}:{self.links.autopilot_port}"), dict(DEFAULT_RATES))
        if self.links.control_port:
            rates = {mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0}
            self._control = _Link("control", self._udp(f"udpin:{LOOPBACK}:{self.links.control_port}"), rates)
        if self.links.truth_port:
            rates = {mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: math.inf,
                     mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: math.inf}
            self._truth = _Link("truth", self._udp(f"udpout:{LOOPBACK}:{self.links.truth_port}"), rates)
        self._wall0 = self._clock()
        log.info(
            "SITL vehicle up: autopilot link -> %s:%d, control link %s:%d, truth link -> %s:%d",
            LOOPBACK, self.links.autopilot_port, LOOPBACK, self.links.control_port, LOOPBACK, self.links.truth_port,
        )

    def _create_commander(self, params: Any, home: np.ndarray) -> Any:
        """The autopilot logic stepped by this shell (PX4 here)."""
        return Px4Commander(params, boot_time=0.0, home_position=home)

    def close(self) -> None:
        for link in self._all_links():
            link.conn.close()
        self._ap = self._control = self._truth = None

    def _udp(self, url: str) -> Any:
        conn = mavutil.mavlink_connection(url, source_system=self.system_id, source_component=1)
        if url.startswith("udpout:"):
            conn.port.bind((LOOPBACK, 0))  # the default would be 0.0.0.0
        return conn

    def _all_links(self) -> list[_Link]:
        return [link for link in (self._ap, self._control, self._truth) if link is not None]

    @property
    def time(self) -> float:
        """Simulated time since boot (s)."""
        return self._t

    @property
    def state(self) -> MulticopterState:
        return self._state

    def run(self, stop: threading.Event) -> None:
        """Step in real time (scaled by ``realtime_factor``) until ``stop`` is set; receives between steps."""
        period = self.dt / self.realtime_factor
        next_wall = self._clock()
        fds = [link.conn.port.fileno() for link in self._all_links()]
        while not stop.is_set():
            self.tick()
            next_wall += period
            now = self._clock()
            if now - next_wall > 10 * period:  # far behind (machine busy): do not try to catch up
                next_wall = now
            while (wait := next_wall - self._clock()) > 0 and not stop.is_set():
                readable, _, _ = select.select(fds, [], [], wait)
                if readable:
                    self._receive_all()

    def tick(self) -> None:
        """One physics step of ``dt`` simulated seconds, with message handling and telemetry."""
        self._receive_all()
        c = self.commander
        setpoint = c.update(self._t, self._state)
        self._state = self.dynamics.step(setpoint, self.dt)
        self._t += self.dt
        self.battery.step(self.dynamics.thrust_ratio if c.armed else 0.0, self.dt)
        c.battery(self.battery.remaining, self._t, self._state)
        for text in c.take_events():
            log.info("%s: %s", self.autopilot_name, text)
            self._statustext(text)
        self._send_due()

    # --- receiving -----------------------------------------------------------------------------------------------

    def _receive_all(self) -> None:
        for link in self._all_links():
            for _ in range(1000):  # bounded: a flood cannot starve the physics
                data = link.conn.recv()  # one datagram; remembers the sender for replies on udpin links
                if not data:
                    break
                for msg in self._parse(link, data):
                    self._handle(link, msg)

    def _parse(self, link: _Link, data: bytes) -> list[Any]:
        """The messages in one datagram; a datagram is parsed on its own, so junk cannot eat the next one."""
        try:
            msgs = link.parser.parse_buffer(data) or []
        except Exception as e:  # malformed datagram: count and go on
            log.debug("bad MAVLink data on %s: %r", link.name, e)
            msgs = []
            self.stats.bad_data += 1
        if link.parser.buf_len() > 0:
            self.stats.bad_data += 1
            link.parser = _parser()
        return msgs

    def _handle(self, link: _Link, msg: Any) -> None:
        kind = msg.get_type()
        self.stats.messages += 1
        self.stats.by_type[kind] = self.stats.by_type.get(kind, 0) + 1
        if kind == "BAD_DATA":
            self.stats.bad_data += 1
            return
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.system_id):
            return
        if kind == "COMMAND_LONG":
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
            self._command(link, msg.command, params, msg.get_srcSystem(), msg.get_srcComponent())
        elif kind == "COMMAND_INT":
            params = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
            self._command(link, msg.command, params, msg.get_srcSystem(), msg.get_srcComponent())
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._position_target(msg)
        elif kind == "ODOMETRY":
            self.stats.odometry += 1
        elif kind == "PARAM_REQUEST_LIST":
            for i, name in enumerate(sorted(PX4_PARAM_NAMES)):
                self._param_value(link, name, i)
        elif kind == "PARAM_REQUEST_READ":
            self._param_read(link, msg)
        elif kind == "PARAM_SET":
            self._param_set(link, msg)

    def _command(self, link: _Link, command: int, p: list[float], src_sys: int, src_comp: int) -> None:
        self.stats.commands += 1
        try:
            result = self._run_command(link, command, p)
        except (ValueError, OverflowError) as e:  # NaN or out-of-range parameters where numbers are needed
            log.info("command %d with bad parameters %s: %s", command, p, e)
            result = CommandResult.DENIED
        if result == CommandResult.UNSUPPORTED:
            self.stats.commands_unsupported += 1
        log.debug("command %d %s from %d/%d on %s: %s", command, p, src_sys, src_comp, link.name, result.name)
        link.conn.mav.command_ack_send(command, int(result), 0, 0, src_sys, src_comp)

    def _run_command(self, link: _Link, command: int, p: list[float]) -> CommandResult:
        c, now, s = self.commander, self._t, self._state
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                return c.arm(now, s)
            if p[0] == 0.0:
                return c.disarm(now, s, force=p[1] == _FORCE)
            return CommandResult.DENIED
        if command == mav.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return CommandResult.UNSUPPORTED
            mode = mode_from_px4(int(p[1]), int(p[2]))
            return CommandResult.DENIED if mode is None else c.set_mode(mode, now, s)
        if command == mav.MAV_CMD_NAV_TAKEOFF:
            above_home = p[6] - (ORIGIN[2] + c.home_position[2]) if math.isfinite(p[6]) else None
            return c.takeoff(now, s, above_home)
        if command == mav.MAV_CMD_NAV_LAND:
            return c.land(now, s)
        if command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return c.return_to_launch(now, s)
        if command == mav.MAV_CMD_REQUEST_MESSAGE:
            return self._send_requested(link, int(p[0]))
        if command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._autopilot_version(link)
            return CommandResult.ACCEPTED
        if command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(link, int(p[0]), p[1])
        if command == mav.MAV_CMD_BATTERY_RESET and link is self._control:
            if not 0.0 <= p[1] <= 100.0:
                return CommandResult.DENIED
            self.battery.set_remaining(p[1] / 100.0)
            log.info("battery set to %.0f %% by the control link", p[1])
            return CommandResult.ACCEPTED
        return CommandResult.UNSUPPORTED

    def _position_target(self, msg: Any) -> None:
        self.stats.setpoints += 1
        if msg.coordinate_frame != mav.MAV_FRAME_LOCAL_NED:
            self.stats.setpoints_dropped += 1
            return
        mask = msg.type_mask
        ned = np.array([msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz], dtype=np.float64)
        ignored = np.array([bool(mask & (1 << i)) for i in range(9)])
        ned[ignored] = np.nan
        if not np.isfinite(ned[~ignored]).all():
            self.stats.setpoints_dropped += 1
            return
        yaw = math.nan if mask & mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE else float(wrap_angle(math.pi / 2 - msg.yaw))
        yaw_rate = 0.0 if mask & mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else -msg.yaw_rate
        if not (math.isfinite(yaw_rate) and (math.isnan(yaw) or math.isfinite(yaw))):
            self.stats.setpoints_dropped += 1
            return
        # NED -> ENU by permutation and sign, so ignored (NaN) components stay on their own axis.
        enu = ned.reshape(3, 3)[:, [1, 0, 2]] * np.array([1.0, 1.0, -1.0])
        sp = Setpoint(enu[0], enu[1], enu[2], yaw, yaw_rate)
        if not self.commander.offboard_setpoint(sp, self._t):
            self.stats.setpoints_dropped += 1

    def _param_read(self, link: _Link, msg: Any) -> None:
        names = sorted(PX4_PARAM_NAMES)
        name = _param_name(msg.param_id)
        if msg.param_index >= 0 and msg.param_index < len(names):
            name = names[msg.param_index]
        if name in PX4_PARAM_NAMES:
            self._param_value(link, name, names.index(name))

    def _param_set(self, link: _Link, msg: Any) -> None:
        name = _param_name(msg.param_id)
        if name not in PX4_PARAM_NAMES:
            self._statustext(f"Parameter {name} unknown", mav.MAV_SEVERITY_WARNING)
            return
        updated = params_with(self.commander.params, name, float(msg.param_value))
        if updated is not None:
            self.commander.set_params(updated)
            self.stats.params_set += 1
        self._param_value(link, name, sorted(PX4_PARAM_NAMES).index(name))

    def _param_value(self, link: _Link, name: str, index: int) -> None:
        value = float(getattr(self.commander.params, PX4_PARAM_NAMES[name]))
        link.conn.mav.param_value_send(
            name.encode(), value, mav.MAV_PARAM_TYPE_REAL32, len(PX4_PARAM_NAMES), index
        )

    def _set_interval(self, link: _Link, msg_id: int, interval_us: float) -> CommandResult:
        if msg_id not in DEFAULT_RATES:
            return CommandResult.DENIED
        if interval_us == 0:
            link.rates[msg_id] = DEFAULT_RATES[msg_id]
        elif interval_us < 0:
            link.rates[msg_id] = 0.0
        else:
            link.rates[msg_id] = 1e6 / interval_us
        link.due.pop(msg_id, None)
        return CommandResult.ACCEPTED

    def _send_requested(self, link: _Link, msg_id: int) -> CommandResult:
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._autopilot_version(link)
        elif msg_id in DEFAULT_RATES:
            self._send(link, msg_id)
        else:
            return CommandResult.UNSUPPORTED
        return CommandResult.ACCEPTED

    # --- sending ----------------------------------------------------------------------------------------------------

    def _send_due(self) -> None:
        now = self._t
        if self._ap is not None and self.commander.home_version != self._home_sent_version:
            self._home_sent_version = self.commander.home_version
            self._send(self._ap, mav.MAVLINK_MSG_ID_HOME_POSITION)
        for link in self._all_links():
            for msg_id, rate in link.rates.items():
                if rate <= 0.0:
                    continue
                due = link.due.get(msg_id, now)
                if now + 1e-9 >= due:
                    self._send(link, msg_id)
                    interval = 1.0 / rate
                    link.due[msg_id] = due + interval if due + interval > now else now + interval

    def _send(self, link: _Link, msg_id: int) -> None:
        m = link.conn.mav
        s, c = self._state, self.commander
        t_ms = int(self._t * 1000) & 0xFFFFFFFF
        ned_p = _enu_to_ned(s.position)
        ned_v = _enu_to_ned(s.velocity)
        if msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
            if c.mode != Px4Mode.MANUAL:
                base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
            if c.mode.value[0] == 4:
                base |= mav.MAV_MODE_FLAG_AUTO_ENABLED
            if c.armed:
                base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
            status = mav.MAV_STATE_ACTIVE if c.armed else mav.MAV_STATE_STANDBY
            if c.failsafe_pending:
                status = mav.MAV_STATE_CRITICAL
            m.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, c.mode.custom_mode, status)
        elif msg_id == mav.MAVLINK_MSG_ID_SYS_STATUS:
            present = _SENSORS | mav.MAV_SYS_STATUS_SENSOR_VISION_POSITION | mav.MAV_SYS_STATUS_PREARM_CHECK
            healthy = _SENSORS
            if c.local_position_valid(self._t):
                healthy |= mav.MAV_SYS_STATUS_SENSOR_VISION_POSITION
                if self.battery.remaining >= c.params.battery_critical:
                    healthy |= mav.MAV_SYS_STATUS_PREARM_CHECK
            m.sys_status_send(present, present, healthy, 100, int(self.battery.voltage * 1000),
                              _clamp_int(self.battery.current_a * 100, -1, 32767), self._remaining_percent(),
                              0, 0, 0, 0, 0, 0)
        elif msg_id == mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            m.extended_sys_state_send(mav.MAV_VTOL_STATE_UNDEFINED, int(c.landed_state))
        elif msg_id == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            m.local_position_ned_send(t_ms, *map(float, ned_p), *map(float, ned_v))
        elif msg_id == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = _global(ned_p)
            hdg = int(round(math.degrees(float(wrap_angle(math.pi / 2 - s.yaw))) % 360.0 * 100)) % 36000
            rel = (s.position[2] - c.home_position[2]) * 1000
            m.global_position_int_send(t_ms, lat, lon, int(alt * 1000), int(rel),
                                       *(_clamp_int(v * 100, -32768, 32767) for v in ned_v), hdg)
        elif msg_id in (mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mav.MAVLINK_MSG_ID_ATTITUDE):
            r = rotation_flu_enu_to_frd_ned(s.attitude)
            yaw_rate = -s.yaw_rate  # ENU CCW -> NED CW; roll and pitch rates are not modelled
            if msg_id == mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
                w, x, y, z = _quaternion_wxyz(r)
                m.attitude_quaternion_send(t_ms, w, x, y, z, 0.0, 0.0, yaw_rate)
            else:
                roll = math.atan2(r[2, 1], r[2, 2])
                pitch = -math.asin(max(-1.0, min(1.0, r[2, 0])))
                m.attitude_send(t_ms, roll, pitch, math.atan2(r[1, 0], r[0, 0]), 0.0, 0.0, yaw_rate)
        elif msg_id == mav.MAVLINK_MSG_ID_BATTERY_STATUS:
            self._battery_status(link)
        elif msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
            home = _enu_to_ned(c.home_position)
            lat, lon, alt = _global(home)
            m.home_position_send(lat, lon, int(alt * 1000), *map(float, home), (1.0, 0.0, 0.0, 0.0),
                                 0.0, 0.0, 0.0, int(self._t * 1e6))

    def _battery_status(self, link: _Link) -> None:
        b, cells = self.battery, self._cells
        cell_mv = _clamp_int(b.voltage / cells * 1000, 0, 65534)
        volts = [cell_mv] * min(cells, 10) + [65535] * (10 - min(cells, 10))
        ext = [cell_mv] * max(0, cells - 10) + [0] * (4 - max(0, cells - 10))
        charge = self._charge_state(b.remaining)
        consumed_mah = b.energy_used_wh / (3.7 * cells) * 1000
        link.conn.mav.battery_status_send(
            0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 32767, volts,
            _clamp_int(b.current_a * 100, -1, 32767), int(consumed_mah), int(b.energy_used_wh * 36),
            self._remaining_percent(), 0, charge, ext,
        )

    def _charge_state(self, remaining: float) -> int:
        """MAV_BATTERY_CHARGE_STATE of the remaining charge (fraction), by the autopilot's thresholds."""
        p = self.commander.params
        if remaining < p.battery_emergency:
            return mav.MAV_BATTERY_CHARGE_STATE_EMERGENCY
        if remaining < p.battery_critical:
            return mav.MAV_BATTERY_CHARGE_STATE_CRITICAL
        return mav.MAV_BATTERY_CHARGE_STATE_OK

    def _remaining_percent(self) -> int:
        return _clamp_int(self.battery.remaining * 100, 0, 100)

    def _autopilot_version(self, link: _Link) -> None:
        caps = (
            mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        )
        version = (1 << 24) | (15 << 16) | 255  # 1.15.0, FIRMWARE_VERSION_TYPE_OFFICIAL
        link.conn.mav.autopilot_version_send(caps, version, version, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                             self.system_id)

    def _statustext(self, text: str, severity: int = mav.MAV_SEVERITY_INFO) -> None:
        for link in (self._ap, self._control):
            if link is not None:
                link.conn.mav.statustext_send(severity, text.encode()[:50])


def _enu_to_ned(v: np.ndarray) -> np.ndarray:
    return np.array([v[1], v[0], -v[2]], dtype=np.float64)


def _global(ned: np.ndarray) -> tuple[int, int, float]:
    """Lat and lon (1e-7 deg) and altitude AMSL (m) of a local NED point, flat earth around :data:`ORIGIN`."""
    lat0, lon0, alt0 = ORIGIN
    lat = lat0 + math.degrees(ned[0] / _EARTH_RADIUS)
    lon = lon0 + math.degrees(ned[1] / (_EARTH_RADIUS * math.cos(math.radians(lat0))))
    return int(round(lat * 1e7)), int(round(lon * 1e7)), alt0 - float(ned[2])


def _quaternion_wxyz(r: np.ndarray) -> tuple[float, float, float, float]:
    x, y, z, w = Rotation.from_matrix(r).as_quat()
    return (float(w), float(x), float(y), float(z)) if w >= 0 else (float(-w), float(-x), float(-y), float(-z))


def _clamp_int(v: float, lo: int, hi: int) -> int:
    return int(min(max(round(v), lo), hi)) if math.isfinite(v) else lo


def _param_name(raw: bytes | str) -> str:
    text = raw.decode(errors="replace") if isinstance(raw, bytes) else str(raw)
    return text.split("\x00", 1)[0]



if __name__ == "__main__":
    import sys

    from monospheres_daemon.cli import main

    sys.exit(main(["sitl", *sys.argv[1:]]))
