"""ArduCopter's flight modes, arming checks, GUIDED control and failsafes as a pure state machine.

:class:`ArduCopterCommander` is the ArduPilot flavour of the SITL vehicle's autopilot logic (the PX4
one is :class:`~monospheres_daemon.sim.px4_modes.Px4Commander`). Time is passed in (``now``, s); there
is no I/O. It follows ArduCopter 4.x where a companion computer cares:

- modes are ArduCopter custom modes (HEARTBEAT ``custom_mode`` = :class:`CopterMode`), refused changes
  answer ``FAILED``; the vehicle boots in ``initial_mode`` (STABILIZE);
- the EKF has no origin until one is set (SET_GPS_GLOBAL_ORIGIN; there is no GPS); home is set from
  the EKF position once the origin is known, again at every arming, or by MAV_CMD_DO_SET_HOME;
- arming in a position mode needs a position estimate and the EKF origin; manual modes need RC;
  an armed vehicle resting on the ground disarms after ``DISARM_DELAY``;
- NAV_TAKEOFF works only armed, landed and in GUIDED: it climbs at ``WPNAV_SPEED_UP`` to the altitude
  above home and then holds, still in GUIDED;
- GUIDED targets (:meth:`ArduCopterCommander.guided_target`) are taken only in GUIDED and only once
  airborne; a target with velocity or acceleration that is not renewed within ``GUID_TIMEOUT`` (3 s)
  loses them: the vehicle stops (at the target position if one was given) and holds, still in GUIDED;
- LAND descends at ``LAND_SPEED`` and disarms on touchdown; RTL climbs to ``RTL_ALT``, flies home
  at ``WPNAV_SPEED`` and lands; battery and EKF failsafes change the mode, as a pilot may.

World frame ENU (metres, m/s, rad); the MAVLink shell converts from and to NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum, IntEnum
from typing import Literal

import numpy as np

from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.geometry import FloatArray
from monospheres_daemon.options import option
from monospheres_daemon.sim.px4_modes import CommandResult, KinematicState, LandedState
from monospheres_daemon.sim.px4_modes import _approach as approach


class CopterMode(IntEnum):
    """The ArduCopter modes the SITL vehicle knows (value = HEARTBEAT ``custom_mode``)."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    LAND = 9
    POSHOLD = 16
    BRAKE = 17


#: Modes flown with RC sticks (here: they need ``rc_available``, and hold position).
MANUAL_MODES = frozenset({CopterMode.STABILIZE, CopterMode.ACRO, CopterMode.ALT_HOLD})
#: Modes that need a position estimate.
POSITION_MODES = frozenset({CopterMode.AUTO, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL,
                            CopterMode.POSHOLD, CopterMode.BRAKE})
#: Modes that cannot be armed in.
_NOT_ARMABLE = frozenset({CopterMode.AUTO, CopterMode.RTL, CopterMode.LAND, CopterMode.BRAKE})
#: A vehicle this close (m) to a takeoff or RTL altitude has reached it.
_ALTITUDE_ACCEPTANCE = 0.2
#: Carrots slow down towards their goal with this deceleration (m/s^2; ArduCopter's WPNAV_ACCEL_Z default).
_DECELERATION = 1.0
#: Above this height over the arming point (m) the vehicle counts as having taken off.
_TAKEN_OFF_HEIGHT = 0.3

InitialMode = Literal["STABILIZE", "ALT_HOLD", "LOITER", "POSHOLD", "GUIDED"]
FailsafeAction = Literal["none", "land", "rtl"]

_EARTH_RADIUS = 6_378_137.0


@dataclass(frozen=True)
class ArduCopterParams:
    """The ArduCopter parameters the SITL vehicle honours, in SI units (ArduPilot names in the docs)."""

    initial_mode: InitialMode = option("STABILIZE", doc="INITIAL_MODE: the mode at boot")
    takeoff_speed: float = option(2.5, lo=0.1, hi=10.0, unit="m/s", doc="WPNAV_SPEED_UP: climb speed")
    land_speed: float = option(0.5, lo=0.1, hi=5.0, unit="m/s", doc="LAND_SPEED: final descent speed")
    cruise_speed: float = option(5.0, lo=0.1, hi=20.0, unit="m/s", doc="WPNAV_SPEED: RTL horizontal speed")
    rtl_altitude: float = option(10.0, lo=0.0, hi=500.0, unit="m",
                                 doc="RTL_ALT above home (ArduPilot default 15 m; indoor-sized here)")
    guided_timeout: float = option(3.0, lo=0.1, hi=60.0, unit="s",
                                   doc="GUID_TIMEOUT: velocity/acceleration targets expire after this")
    disarm_delay: float = option(10.0, lo=0.1, hi=127.0, unit="s",
                                 doc="DISARM_DELAY: armed and resting on the ground this long: disarm")
    land_disarm_delay: float = option(1.0, lo=0.0, hi=10.0, unit="s", doc="land detector: touchdown to disarm in LAND")
    estimator_init_time: float = option(1.0, lo=0.0, hi=60.0, unit="s", doc="no position estimate until then")
    vision_required: bool = option(False, doc="EK3_SRC1_POSXY=6: position only while external vision arrives")
    vision_timeout: float = option(0.5, lo=0.05, hi=10.0, unit="s", doc="external vision older than this is lost")
    battery_low: float = option(0.2, lo=0.0, hi=1.0, doc="low-battery failsafe threshold (fraction)")
    battery_critical: float = option(0.1, lo=0.0, hi=1.0, doc="critical-battery failsafe threshold (fraction)")
    battery_low_action: FailsafeAction = option("none", doc="BATT_FS_LOW_ACT: none | land | rtl")
    battery_critical_action: FailsafeAction = option("none", doc="BATT_FS_CRT_ACT: none | land | rtl")
    rc_available: bool = option(False, doc="an RC link is present (manual modes can be entered and armed)")


#: ArduPilot parameter names of numeric :class:`ArduCopterParams` fields, with the factor SI -> ArduPilot units.
ARDUCOPTER_PARAM_NAMES: dict[str, tuple[str, float]] = {
    "WPNAV_SPEED_UP": ("takeoff_speed", 100.0),
    "LAND_SPEED": ("land_speed", 100.0),
    "WPNAV_SPEED": ("cruise_speed", 100.0),
    "RTL_ALT": ("rtl_altitude", 100.0),
    "GUID_TIMEOUT": ("guided_timeout", 1.0),
    "DISARM_DELAY": ("disarm_delay", 1.0),
}


def arducopter_params_with(params: ArduCopterParams, name: str, value: float) -> ArduCopterParams | None:
    """``params`` with ArduPilot parameter ``name`` set to ``value`` (ArduPilot units); None if unknown or invalid."""
    entry = ARDUCOPTER_PARAM_NAMES.get(name)
    if entry is None or not math.isfinite(value):
        return None
    field_name, scale = entry
    si = value / scale
    meta = ArduCopterParams.__dataclass_fields__[field_name].metadata
    if (meta["lo"] is not None and si < meta["lo"]) or (meta["hi"] is not None and si > meta["hi"]):
        return None
    return replace(params, **{field_name: float(si)})


@dataclass(frozen=True)
class GlobalOrigin:
    """The EKF origin: latitude, longitude (deg), altitude AMSL (m); flat-earth conversion to world ENU."""

    latitude: float
    longitude: float
    altitude: float

    def is_valid(self) -> bool:
        return (math.isfinite(self.altitude) and -90.0 <= self.latitude <= 90.0
                and -180.0 <= self.longitude <= 180.0)

    def to_enu(self, latitude: float, longitude: float, altitude: float) -> FloatArray:
        """The world ENU point (m) of a global position."""
        north = math.radians(latitude - self.latitude) * _EARTH_RADIUS
        east = math.radians(longitude - self.longitude) * _EARTH_RADIUS * math.cos(math.radians(self.latitude))
        return np.array([east, north, altitude - self.altitude])

    def to_global(self, enu: FloatArray) -> tuple[float, float, float]:
        """Latitude, longitude (deg) and altitude AMSL (m) of a world ENU point."""
        lat = self.latitude + math.degrees(float(enu[1]) / _EARTH_RADIUS)
        lon = self.longitude + math.degrees(float(enu[0]) / (_EARTH_RADIUS * math.cos(math.radians(self.latitude))))
        return lat, lon, self.altitude + float(enu[2])


class _RtlPhase(Enum):
    CLIMB = "climb"
    RETURN = "return"
    LAND = "land"


class ArduCopterCommander:
    """ArduCopter's mode logic for one multicopter. See the module docstring for the behaviour.

    Args:
        params: the parameters (replace them later with :meth:`set_params`).
        boot_time: time of boot (s); the position estimate is valid ``estimator_init_time`` later.
    """

    def __init__(self, params: ArduCopterParams, boot_time: float) -> None:
        self.params = params
        self._boot = boot_time
        self.mode = CopterMode[params.initial_mode]
        #: Time of the latest mode change (s).
        self.mode_since = boot_time
        self.armed = False
        self.landed_state = LandedState.ON_GROUND
        #: The EKF origin; None until SET_GPS_GLOBAL_ORIGIN.
        self.origin: GlobalOrigin | None = None
        #: Home, world ENU (m); NaN until set.
        self.home_position = np.full(3, np.nan)
        #: Incremented whenever home changes (the shell then sends HOME_POSITION).
        self.home_version = 0
        self._last_t: float | None = None
        self._armed_z = math.nan
        self._took_off = False
        self._ground_since = math.nan
        self._target: Setpoint | None = None  # hold / land / RTL / takeoff carrot
        self._goal = np.zeros(3)
        self._taking_off = False
        self._rtl_phase = _RtlPhase.CLIMB
        self._guided: Setpoint | None = None
        self._guided_t = -math.inf
        self._guided_expires = False
        self._last_vision = -math.inf
        self._battery_level = 0  # 0 ok, 1 low, 2 critical
        self._battery = 1.0
        self._events: list[str] = []
        #: GUIDED targets taken, targets ignored (wrong mode or unusable), targets that timed out.
        self.guided_targets = 0
        self.ignored_targets = 0
        self.guided_timeouts = 0
        #: External-vision messages received.
        self.vision_messages = 0

    # --- queries -----------------------------------------------------------------------------------------

    def local_position_valid(self, now: float) -> bool:
        """The EKF has a (relative) position estimate."""
        if now - self._boot < self.params.estimator_init_time:
            return False
        return not self.params.vision_required or now - self._last_vision <= self.params.vision_timeout

    @property
    def home_set(self) -> bool:
        return bool(np.isfinite(self.home_position).all())

    @property
    def taking_off(self) -> bool:
        return self._taking_off

    @property
    def last_guided_target(self) -> float:
        """Time of the latest accepted GUIDED target (s); -inf before the first."""
        return self._guided_t

    def take_events(self) -> list[str]:
        """Messages for the operator since the last call (sent as STATUSTEXT)."""
        events, self._events = self._events, []
        return events

    def set_params(self, params: ArduCopterParams) -> None:
        self.params = params

    # --- inputs ----------------------------------------------------------------------------------------------

    def set_origin(self, origin: GlobalOrigin) -> bool:
        """SET_GPS_GLOBAL_ORIGIN: taken once (the EKF does not move an origin it has); False if refused."""
        if not origin.is_valid():
            self._event("EKF origin invalid")
            return False
        if self.origin is not None:
            return self.origin == origin
        self.origin = origin
        self._event("EKF origin set")
        return True

    def set_home(self, position: FloatArray | None, state: KinematicState) -> CommandResult:
        """MAV_CMD_DO_SET_HOME: ``position`` world ENU (m), or None for the current position."""
        if self.origin is None:
            return CommandResult.FAILED
        p = np.asarray(state.position if position is None else position, dtype=np.float64)
        if p.shape != (3,) or not np.isfinite(p).all():
            return CommandResult.DENIED
        self._set_home(p)
        return CommandResult.ACCEPTED

    def vision(self, now: float) -> None:
        """An ODOMETRY or VISION_POSITION_ESTIMATE arrived."""
        self.vision_messages += 1
        self._last_vision = now

    def guided_target(self, sp: Setpoint, now: float) -> bool:
        """A SET_POSITION_TARGET_LOCAL_NED in ENU, NaN in the groups its type mask ignores.

        Taken only in GUIDED (ends a takeoff in progress, as in ArduCopter); False (counted) otherwise.
        """
        has_pos, has_vel, has_acc = (bool(np.isfinite(v).all()) for v in (sp.position, sp.velocity, sp.acceleration))
        if self.mode != CopterMode.GUIDED or not (has_pos or has_vel or has_acc):
            self.ignored_targets += 1
            return False
        self._guided = sp
        self._guided_t = now
        self._guided_expires = has_vel or has_acc
        self._taking_off = False
        self.guided_targets += 1
        return True

    def battery(self, remaining: float, now: float, state: KinematicState) -> None:
        """The battery's state of charge (0..1): crossing a threshold announces it and takes its action."""
        self._battery = remaining
        p = self.params
        level = 2 if remaining < p.battery_critical else 1 if remaining < p.battery_low else 0
        if level <= self._battery_level:
            self._battery_level = min(self._battery_level, level)
            return
        self._battery_level = level
        self._event("Battery 1 is critical" if level == 2 else "Battery 1 is low")
        action = p.battery_critical_action if level == 2 else p.battery_low_action
        if action == "none" or not self.armed or state.on_ground:
            return
        if action == "rtl" and self.home_set and self.mode not in (CopterMode.RTL, CopterMode.LAND):
            self._enter(CopterMode.RTL, now, state)
        elif self.mode != CopterMode.LAND and (action == "land" or not self.home_set):
            self._enter(CopterMode.LAND, now, state)

    # --- commands -----------------------------------------------------------------------------------------------

    def arm(self, now: float, state: KinematicState) -> CommandResult:
        if self.armed:
            return CommandResult.ACCEPTED
        reason = self._arming_failure(now)
        if reason:
            self._event(reason)
            return CommandResult.FAILED
        self.armed = True
        self._armed_z = float(state.position[2])
        self._took_off = False
        self._ground_since = math.nan
        if self.origin is not None:
            self._set_home(np.asarray(state.position, dtype=np.float64))
        self._hold_here(state)
        self._event("Arming motors")
        return CommandResult.ACCEPTED

    def disarm(self, now: float, state: KinematicState, force: bool = False) -> CommandResult:
        if not self.armed:
            return CommandResult.ACCEPTED
        if not state.on_ground and not force:
            self._event("Disarm: not landed")
            return CommandResult.FAILED
        self._disarm("commanded")
        return CommandResult.ACCEPTED

    def set_mode(self, mode: CopterMode, now: float, state: KinematicState) -> CommandResult:
        """A mode request (DO_SET_MODE / SET_MODE) by the companion or a pilot."""
        if mode == self.mode:
            return CommandResult.ACCEPTED
        reason = ""
        if mode == CopterMode.AUTO:
            reason = "no mission"
        elif mode in MANUAL_MODES and not self.params.rc_available:
            reason = "no RC"
        elif mode in POSITION_MODES and not self.local_position_valid(now):
            reason = "requires position"
        elif mode == CopterMode.RTL and not self.home_set:
            reason = "home not set"
        if reason:
            self._event(f"Mode change to {mode.name} failed: {reason}")
            return CommandResult.FAILED
        self._enter(mode, now, state)
        return CommandResult.ACCEPTED

    def takeoff(self, now: float, state: KinematicState, altitude_above_home: float) -> CommandResult:
        """MAV_CMD_NAV_TAKEOFF to ``altitude_above_home`` (m): armed, landed and in GUIDED only."""
        if not (self.armed and self.mode == CopterMode.GUIDED and state.on_ground and not self._taking_off):
            return CommandResult.FAILED
        if not (math.isfinite(altitude_above_home) and altitude_above_home > 0.0):
            return CommandResult.FAILED
        p = np.asarray(state.position, dtype=np.float64)
        base = self.home_position[2] if self.home_set else p[2]
        self._goal = np.array([p[0], p[1], base + altitude_above_home])
        self._target = Setpoint.hold(p, state.yaw)
        self._guided = None
        self._taking_off = True
        return CommandResult.ACCEPTED

    # --- the controller ------------------------------------------------------------------------------------------

    def update(self, now: float, state: KinematicState) -> Setpoint | None:
        """Advance the mode logic to ``now`` and return the position controller's setpoint.

        None means no control input: the vehicle rests on the ground (disarmed).
        """
        dt = 0.0 if self._last_t is None else max(0.0, now - self._last_t)
        self._last_t = now
        if not self.home_set and self.origin is not None and not self.armed and self.local_position_valid(now):
            self._set_home(np.asarray(state.position, dtype=np.float64))
        self._update_ekf_failsafe(now, state)
        self._update_guided_timeout(now, state)
        self._update_disarm(now, state)
        if not self.armed:
            self.landed_state = LandedState.ON_GROUND if state.on_ground else LandedState.IN_AIR
            return None
        if not state.on_ground and state.position[2] > self._armed_z + _TAKEN_OFF_HEIGHT:
            self._took_off = True
        sp = self._mode_setpoint(now, dt, state)
        self.landed_state = self._landed_state(state)
        return sp

    def _mode_setpoint(self, now: float, dt: float, state: KinematicState) -> Setpoint:
        if self.mode == CopterMode.GUIDED:
            if self._taking_off:
                return self._takeoff_step(now, dt, state)
            if self._guided is not None and self._took_off:
                return self._guided
        elif self.mode == CopterMode.LAND:
            return self._descend()
        elif self.mode == CopterMode.RTL:
            return self._rtl(dt, state)
        if self._target is None:
            self._hold_here(state)
        assert self._target is not None
        return self._target

    def _takeoff_step(self, now: float, dt: float, state: KinematicState) -> Setpoint:
        assert self._target is not None
        self._ground_since = math.nan
        self._target = _approach_and_slow(self._target, self._goal, self.params.takeoff_speed, dt)
        reached = abs(state.position[2] - self._goal[2]) < _ALTITUDE_ACCEPTANCE
        if reached and np.allclose(self._target.position, self._goal):
            self._taking_off = False
            self._target = Setpoint.hold(self._goal, self._target.yaw)
        return self._target

    def _rtl(self, dt: float, state: KinematicState) -> Setpoint:
        p = np.asarray(state.position, dtype=np.float64)
        assert self._target is not None
        if self._rtl_phase == _RtlPhase.CLIMB:
            self._target = _approach_and_slow(self._target, self._goal, self.params.takeoff_speed, dt)
            if abs(p[2] - self._goal[2]) < _ALTITUDE_ACCEPTANCE:
                self._rtl_phase = _RtlPhase.RETURN
                self._goal = np.array([self.home_position[0], self.home_position[1], self._goal[2]])
            return self._target
        if self._rtl_phase == _RtlPhase.RETURN:
            self._target = _approach_and_slow(self._target, self._goal, self.params.cruise_speed, dt)
            if np.linalg.norm(p[:2] - self._goal[:2]) < 0.5 and np.allclose(self._target.position, self._goal):
                self._rtl_phase = _RtlPhase.LAND
                self._target = Setpoint.hold(self._goal, self._target.yaw)
            return self._target
        return self._descend()

    def _descend(self) -> Setpoint:
        assert self._target is not None
        xy = self._target.position[:2]
        return Setpoint(np.array([xy[0], xy[1], np.nan]), np.array([0.0, 0.0, -self.params.land_speed]),
                        np.zeros(3), self._target.yaw)

    def _landed_state(self, state: KinematicState) -> LandedState:
        if state.on_ground and not self._taking_off:
            return LandedState.ON_GROUND
        if self._taking_off:
            return LandedState.TAKEOFF
        if self._landing():
            return LandedState.LANDING
        return LandedState.IN_AIR

    def _landing(self) -> bool:
        return self.mode == CopterMode.LAND or (self.mode == CopterMode.RTL and self._rtl_phase == _RtlPhase.LAND)

    def _update_guided_timeout(self, now: float, state: KinematicState) -> None:
        sp = self._guided
        if sp is None or not self._guided_expires or now - self._guided_t <= self.params.guided_timeout:
            return
        yaw = sp.yaw if math.isfinite(sp.yaw) else state.yaw
        stop_at = sp.position if np.isfinite(sp.position).all() else state.position
        self._guided = Setpoint.hold(np.asarray(stop_at, dtype=np.float64), yaw)
        self._guided_expires = False
        self.guided_timeouts += 1

    def _update_ekf_failsafe(self, now: float, state: KinematicState) -> None:
        if not self.armed or state.on_ground or self.mode not in POSITION_MODES or self.local_position_valid(now):
            return
        self._event("EKF Failsafe: changed to LAND Mode")
        self._enter(CopterMode.LAND, now, state)

    def _update_disarm(self, now: float, state: KinematicState) -> None:
        if not self.armed or self._taking_off:
            return
        if not state.on_ground:
            self._ground_since = math.nan
            return
        if math.isnan(self._ground_since):
            self._ground_since = now
        rested = now - self._ground_since
        if self._landing() and rested >= self.params.land_disarm_delay:
            self._disarm("landed")
        elif rested >= self.params.disarm_delay:
            self._disarm("auto disarm")

    def _arming_failure(self, now: float) -> str:
        """Why arming is refused now ('' if it is not)."""
        if now - self._boot < self.params.estimator_init_time:
            return "PreArm: AHRS not healthy"
        if self.mode in _NOT_ARMABLE:
            return "Arm: Mode not armable"
        if self.mode in MANUAL_MODES and not self.params.rc_available:
            return "PreArm: RC not found"
        if self.mode in POSITION_MODES and not self.local_position_valid(now):
            return "PreArm: Need Position Estimate"
        if self.mode in POSITION_MODES and self.origin is None:
            return "PreArm: EKF origin not set"
        if self._battery < self.params.battery_critical:
            return "PreArm: Battery below critical"
        return ""

    # --- helpers -----------------------------------------------------------------------------------------------

    def _enter(self, mode: CopterMode, now: float, state: KinematicState) -> None:
        p = np.asarray(state.position, dtype=np.float64)
        self._taking_off = False
        self._guided = None
        self._target = Setpoint.hold(p, state.yaw)
        if mode == CopterMode.RTL:
            self._rtl_phase = _RtlPhase.CLIMB
            self._goal = np.array([p[0], p[1], max(p[2], self.home_position[2] + self.params.rtl_altitude)])
        self._event(f"Mode {mode.name}")
        self.mode = mode
        self.mode_since = now

    def _hold_here(self, state: KinematicState) -> None:
        self._target = Setpoint.hold(np.asarray(state.position, dtype=np.float64), state.yaw)

    def _set_home(self, position: FloatArray) -> None:
        self.home_position = position.copy()
        self.home_version += 1

    def _disarm(self, why: str) -> None:
        self.armed = False
        self._taking_off = False
        self._guided = None
        self._target = None
        self._event(f"Disarming motors ({why})")

    def _event(self, text: str) -> None:
        self._events.append(text)


def _approach_and_slow(current: Setpoint, goal: FloatArray, speed: float, dt: float) -> Setpoint:
    """Move the carrot towards ``goal`` at up to ``speed`` (m/s), slowing to stop there at :data:`_DECELERATION`."""
    remaining = float(np.linalg.norm(goal - current.position))
    return approach(current, goal, min(speed, math.sqrt(2.0 * _DECELERATION * remaining)), dt)
