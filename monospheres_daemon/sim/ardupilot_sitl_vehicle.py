"""The ArduPilot flavour of the SITL vehicle: the same MAVLink shell, speaking as ArduCopter.

:class:`ArduPilotSitlVehicle` runs :class:`ArduCopterCommander` instead of PX4's commander and changes
what differs on the wire (links, dynamics, battery, truth stream and the other messages are the PX4
shell's):

- HEARTBEAT ``MAV_AUTOPILOT_ARDUPILOTMEGA``, ``MAV_TYPE_QUADROTOR``, ``custom_mode`` = ArduCopter mode number;
- DO_SET_MODE (param2 = mode number) and the SET_MODE message; NAV_TAKEOFF (param7 = m above home),
  NAV_LAND and NAV_RETURN_TO_LAUNCH switch modes as ArduCopter does; refusals answer ``FAILED``;
- SET_GPS_GLOBAL_ORIGIN sets the EKF origin (answered by GPS_GLOBAL_ORIGIN), MAV_CMD_DO_SET_HOME
  (param1 = 1: here, else param5..7 lat/lon/alt) needs it; GLOBAL_POSITION_INT and HOME_POSITION are
  sent only once the origin and home are known; EKF_STATUS_REPORT reports the estimate (2 Hz);
- LOCAL_POSITION_NED (relative to the EKF origin = the world origin) only while the EKF has a position;
- SET_POSITION_TARGET_LOCAL_NED in ``MAV_FRAME_LOCAL_NED`` with position, velocity and acceleration each
  given on all three axes or ignored on all three; anything else is counted and dropped;
- ODOMETRY and VISION_POSITION_ESTIMATE are external vision (counted; they keep the estimate alive when
  ``vision_required``); the parameter protocol answers ArduPilot names in ArduPilot units (cm, cm/s).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.geometry import wrap_angle
from monospheres_daemon.sim.ardupilot_modes import (
    ARDUCOPTER_PARAM_NAMES,
    POSITION_MODES,
    ArduCopterCommander,
    ArduCopterParams,
    CopterMode,
    GlobalOrigin,
    arducopter_params_with,
)
from monospheres_daemon.sim.px4_modes import CommandResult
from monospheres_daemon.sim.sitl_vehicle import _FORCE, SitlVehicle, _Link, _param_name, mav

#: Extra messages on the autopilot link (Hz), as ArduPilot's default streams send them.
_ARDUPILOT_RATES: dict[int, float] = {mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2.0}
_PARAM_NAMES = sorted(ARDUCOPTER_PARAM_NAMES)
#: Message kinds this flavour handles itself (everything else goes to the PX4 shell).
_OWN_KINDS = frozenset({"SET_GPS_GLOBAL_ORIGIN", "SET_MODE", "ODOMETRY", "VISION_POSITION_ESTIMATE",
                        "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})
_EKF_ATTITUDE_VELOCITY = mav.EKF_ATTITUDE | mav.EKF_VELOCITY_HORIZ | mav.EKF_VELOCITY_VERT
_EKF_RELATIVE = mav.EKF_POS_HORIZ_REL | mav.EKF_PRED_POS_HORIZ_REL | mav.EKF_POS_VERT_ABS
_EKF_ABSOLUTE = mav.EKF_POS_HORIZ_ABS | mav.EKF_PRED_POS_HORIZ_ABS


class ArduPilotSitlVehicle(SitlVehicle):
    """The simulated ArduCopter. Same constructor as :class:`SitlVehicle` with :class:`ArduCopterParams`."""

    autopilot_name = "ArduCopter"
    commander: ArduCopterCommander

    def _create_commander(self, params: ArduCopterParams, home: np.ndarray) -> ArduCopterCommander:
        return ArduCopterCommander(params, boot_time=0.0)

    def open(self) -> None:
        super().open()
        assert self._ap is not None
        self._ap.rates.update(_ARDUPILOT_RATES)

    # --- receiving ---------------------------------------------------------------------------------------------

    def _handle(self, link: _Link, msg: Any) -> None:
        kind = msg.get_type()
        set_home = kind == "COMMAND_INT" and msg.command == mav.MAV_CMD_DO_SET_HOME
        if set_home and msg.target_system in (0, self.system_id):
            self.stats.messages += 1
            self.stats.by_type[kind] = self.stats.by_type.get(kind, 0) + 1
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z]
            self._command(link, msg.command, params, msg.get_srcSystem(), msg.get_srcComponent())
            return
        if kind not in _OWN_KINDS:
            super()._handle(link, msg)
            return
        self.stats.messages += 1
        self.stats.by_type[kind] = self.stats.by_type.get(kind, 0) + 1
        if getattr(msg, "target_system", 0) not in (0, self.system_id):
            return
        c = self.commander
        if kind == "SET_GPS_GLOBAL_ORIGIN":
            c.set_origin(GlobalOrigin(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3))
            self._send(link, mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        elif kind == "SET_MODE":
            if msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self._request_mode(msg.custom_mode)
        elif kind in ("ODOMETRY", "VISION_POSITION_ESTIMATE"):
            self.stats.odometry += 1
            c.vision(self._t)
        elif kind == "PARAM_REQUEST_LIST":
            for i, name in enumerate(_PARAM_NAMES):
                self._param_value(link, name, i)
        elif kind == "PARAM_REQUEST_READ":
            name = _param_name(msg.param_id)
            if 0 <= msg.param_index < len(_PARAM_NAMES):
                name = _PARAM_NAMES[msg.param_index]
            if name in ARDUCOPTER_PARAM_NAMES:
                self._param_value(link, name, _PARAM_NAMES.index(name))
        else:
            self._param_set(link, msg)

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
            return self._request_mode(int(p[1]))
        if command == mav.MAV_CMD_NAV_TAKEOFF:
            return c.takeoff(now, s, p[6])
        if command == mav.MAV_CMD_NAV_LAND:
            return c.set_mode(CopterMode.LAND, now, s)
        if command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return c.set_mode(CopterMode.RTL, now, s)
        if command == mav.MAV_CMD_DO_SET_HOME:
            if p[0] == 1.0 or c.origin is None:
                return c.set_home(None, s)
            return c.set_home(c.origin.to_enu(p[4], p[5], p[6]), s)
        if command == mav.MAV_CMD_REQUEST_MESSAGE and int(p[0]) == mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            if c.origin is None:
                return CommandResult.FAILED
            self._send(link, mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            return CommandResult.ACCEPTED
        if command == mav.MAV_CMD_REQUEST_MESSAGE and int(p[0]) == mav.MAVLINK_MSG_ID_HOME_POSITION and not c.home_set:
            return CommandResult.FAILED
        return super()._run_command(link, command, p)

    def _request_mode(self, number: int) -> CommandResult:
        try:
            mode = CopterMode(number)
        except ValueError:
            return CommandResult.FAILED
        return self.commander.set_mode(mode, self._t, self._state)

    def _position_target(self, msg: Any) -> None:
        self.stats.setpoints += 1
        mask = msg.type_mask
        ned = np.array([msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz],
                       dtype=np.float64).reshape(3, 3)
        groups = [(mask >> (3 * g)) & 0b111 for g in range(3)]  # position, velocity, acceleration bits
        if msg.coordinate_frame != mav.MAV_FRAME_LOCAL_NED or any(b not in (0, 0b111) for b in groups):
            self.stats.setpoints_dropped += 1  # partial axes or another frame: not modelled
            return
        given = np.array([b == 0 for b in groups])
        if mask & mav.POSITION_TARGET_TYPEMASK_FORCE_SET or not np.isfinite(ned[given]).all():
            self.stats.setpoints_dropped += 1
            return
        ned[~given] = np.nan
        enu = ned[:, [1, 0, 2]] * np.array([1.0, 1.0, -1.0])
        yaw = math.nan if mask & mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE else float(wrap_angle(math.pi / 2 - msg.yaw))
        yaw_rate = 0.0 if mask & mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else -msg.yaw_rate
        if not (math.isfinite(yaw_rate) and (math.isnan(yaw) or math.isfinite(yaw))):
            self.stats.setpoints_dropped += 1
            return
        if not self.commander.guided_target(Setpoint(enu[0], enu[1], enu[2], yaw, yaw_rate), self._t):
            self.stats.setpoints_dropped += 1

    def _param_set(self, link: _Link, msg: Any) -> None:
        name = _param_name(msg.param_id)
        if name not in ARDUCOPTER_PARAM_NAMES:
            self._statustext(f"Parameter {name} unknown", mav.MAV_SEVERITY_WARNING)
            return
        updated = arducopter_params_with(self.commander.params, name, float(msg.param_value))
        if updated is not None:
            self.commander.set_params(updated)
            self.stats.params_set += 1
        self._param_value(link, name, _PARAM_NAMES.index(name))

    def _param_value(self, link: _Link, name: str, index: int) -> None:
        field_name, scale = ARDUCOPTER_PARAM_NAMES[name]
        value = float(getattr(self.commander.params, field_name)) * scale
        link.conn.mav.param_value_send(name.encode(), value, mav.MAV_PARAM_TYPE_REAL32, len(_PARAM_NAMES), index)

    # --- sending ----------------------------------------------------------------------------------------------------

    def _send(self, link: _Link, msg_id: int) -> None:
        c, m = self.commander, link.conn.mav
        if msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
            if c.mode in POSITION_MODES:
                base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
            if c.armed:
                base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
            status = mav.MAV_STATE_ACTIVE if c.armed else mav.MAV_STATE_STANDBY
            m.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(c.mode), status)
        elif msg_id == mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
            flags = 0
            if c.local_position_valid(self._t):
                flags = _EKF_ATTITUDE_VELOCITY | _EKF_RELATIVE | (_EKF_ABSOLUTE if c.origin is not None else 0)
            m.ekf_status_report_send(flags, 0.1, 0.1, 0.1, 0.1, 0.0)
        elif msg_id == mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            if c.origin is not None:
                m.gps_global_origin_send(*_global_ints(c.origin, np.zeros(3)), int(self._t * 1e6))
        elif msg_id == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            if link is self._truth or c.local_position_valid(self._t):
                super()._send(link, msg_id)
        elif msg_id == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            if c.origin is not None and c.home_set and c.local_position_valid(self._t):
                self._global_position(link)
        elif msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
            if c.origin is not None and c.home_set:
                home = c.home_position
                m.home_position_send(*_global_ints(c.origin, home), home[1], home[0], -home[2],
                                     (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, int(self._t * 1e6))
        else:
            super()._send(link, msg_id)

    def _global_position(self, link: _Link) -> None:
        s, c = self._state, self.commander
        assert c.origin is not None
        v = s.velocity
        hdg = int(round(math.degrees(float(wrap_angle(math.pi / 2 - s.yaw))) % 360.0 * 100)) % 36000
        rel_mm = int((s.position[2] - c.home_position[2]) * 1000)
        cm_s = [int(max(-32768, min(32767, round(x * 100)))) for x in (v[1], v[0], -v[2])]
        link.conn.mav.global_position_int_send(int(self._t * 1000) & 0xFFFFFFFF, *_global_ints(c.origin, s.position),
                                               rel_mm, *cm_s, hdg)

    def _charge_state(self, remaining: float) -> int:
        p = self.commander.params
        if remaining < p.battery_critical:
            return mav.MAV_BATTERY_CHARGE_STATE_CRITICAL
        if remaining < p.battery_low:
            return mav.MAV_BATTERY_CHARGE_STATE_LOW
        return mav.MAV_BATTERY_CHARGE_STATE_OK


def _global_ints(origin: GlobalOrigin, enu: np.ndarray) -> tuple[int, int, int]:
    """Latitude, longitude (1e-7 deg) and altitude AMSL (mm) of a world ENU point."""
    lat, lon, alt = origin.to_global(enu)
    return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000))
