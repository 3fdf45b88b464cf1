"""PX4's flight modes, arming and failsafes as a pure state machine, for the project's SITL vehicle.

:class:`Px4Commander` decides, from the commands it receives and the vehicle state passed in, which
mode the vehicle is in and which position setpoint the position controller tracks. Time is passed in
(``now``, seconds); there is no I/O. The behaviour follows PX4 (v1.14+) where it matters to a
companion computer:

- modes are PX4 navigation states, encoded in HEARTBEAT ``custom_mode = main << 16 | sub << 24``;
- arming needs a valid local position and a charged battery; an armed vehicle that never takes off
  disarms after ``COM_DISARM_PRFLT``, a landed one after ``COM_DISARM_LAND``;
- takeoff (AUTO.TAKEOFF) climbs at ``MPC_TKO_SPEED`` to ``MIS_TAKEOFF_ALT`` above home, then loiters;
  land (AUTO.LAND) descends at ``MPC_LAND_SPEED`` and disarms on the ground; RTL climbs to
  ``RTL_RETURN_ALT``, flies home and lands;
- OFFBOARD can only be entered while setpoints stream; ``COM_OF_LOSS_T`` after the last one the vehicle
  leaves OFFBOARD for HOLD and, ``COM_FAIL_ACT_T`` later, takes the loss action (RTL by default, as
  PX4 does without RC). Any mode change by the operator cancels the pending action.

World frame ENU (metres, m/s, rad); the MAVLink shell converts from and to NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum, IntEnum
from typing import Literal, Protocol

import numpy as np

from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.geometry import FloatArray
from monospheres_daemon.options import option


class Px4Mode(Enum):
    """PX4 navigation states reachable in the SITL vehicle; the value is (main mode, sub mode)."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    AUTO_TAKEOFF = (4, 2)
    AUTO_LOITER = (4, 3)
    AUTO_MISSION = (4, 4)
    AUTO_RTL = (4, 5)
    AUTO_LAND = (4, 6)
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def custom_mode(self) -> int:
        """The HEARTBEAT ``custom_mode`` of this mode."""
        main, sub = self.value
        return (main << 16) | (sub << 24)


#: PX4 main mode AUTO.
_AUTO = 4
#: Modes flown with RC sticks: they need a manual control input.
_MANUAL_MODES = frozenset({Px4Mode.MANUAL, Px4Mode.ALTCTL, Px4Mode.POSCTL, Px4Mode.ACRO, Px4Mode.STABILIZED})


def mode_from_px4(main: int, sub: int) -> Px4Mode | None:
    """The mode of DO_SET_MODE's (main, sub) pair; AUTO without a sub mode is LOITER; None if unknown."""
    if main == _AUTO and sub == 0:
        return Px4Mode.AUTO_LOITER
    for m in Px4Mode:
        if m.value == (main, sub) or (main != _AUTO and m.value[0] == main):
            return m
    return None


def mode_from_custom_mode(custom_mode: int) -> Px4Mode | None:
    """Decode a HEARTBEAT ``custom_mode``."""
    return mode_from_px4((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


class CommandResult(IntEnum):
    """MAV_RESULT values."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class LandedState(IntEnum):
    """MAV_LANDED_STATE values."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


LossAction = Literal["hold", "rtl", "land"]
LowBatteryAction = Literal["warning", "rtl", "land"]


@dataclass(frozen=True)
class Px4Params:
    """The PX4 parameters the SITL vehicle honours (PX4 names in the docs, PX4 defaults unless noted)."""

    takeoff_altitude: float = option(2.5, lo=0.1, hi=100.0, unit="m", doc="MIS_TAKEOFF_ALT, above home")
    takeoff_speed: float = option(1.5, lo=0.1, hi=10.0, unit="m/s", doc="MPC_TKO_SPEED")
    altitude_acceptance: float = option(0.8, lo=0.05, hi=10.0, unit="m", doc="NAV_MC_ALT_RAD")
    land_speed: float = option(0.7, lo=0.1, hi=5.0, unit="m/s", doc="MPC_LAND_SPEED")
    cruise_speed: float = option(5.0, lo=0.1, hi=20.0, unit="m/s", doc="MPC_XY_CRUISE, RTL horizontal speed")
    rtl_return_altitude: float = option(10.0, lo=0.0, hi=500.0, unit="m",
                                        doc="RTL_RETURN_ALT above home (PX4 default 60 m; indoor-sized here)")
    offboard_loss_timeout: float = option(1.0, lo=0.1, hi=60.0, unit="s", doc="COM_OF_LOSS_T")
    failsafe_action_delay: float = option(5.0, lo=0.0, hi=60.0, unit="s", doc="COM_FAIL_ACT_T: hold before acting")
    offboard_loss_action: LossAction = option("rtl", doc="after the delay: hold | rtl | land (PX4 without RC: rtl)")
    disarm_land_delay: float = option(2.0, lo=0.1, hi=60.0, unit="s", doc="COM_DISARM_LAND")
    disarm_preflight_delay: float = option(10.0, lo=0.1, hi=600.0, unit="s", doc="COM_DISARM_PRFLT")
    estimator_init_time: float = option(1.0, lo=0.0, hi=60.0, unit="s", doc="local position invalid until then")
    battery_critical: float = option(0.07, lo=0.0, hi=1.0, doc="BAT_CRIT_THR (fraction)")
    battery_emergency: float = option(0.05, lo=0.0, hi=1.0, doc="BAT_EMERGEN_THR (fraction)")
    low_battery_action: LowBatteryAction = option("warning", doc="COM_LOW_BAT_ACT: warning | rtl | land")
    rc_available: bool = option(False, doc="an RC link is present (manual modes can be entered)")


#: PX4 parameter names of the numeric :class:`Px4Params` fields, as answered over the parameter protocol.
PX4_PARAM_NAMES: dict[str, str] = {
    "MIS_TAKEOFF_ALT": "takeoff_altitude",
    "MPC_TKO_SPEED": "takeoff_speed",
    "NAV_MC_ALT_RAD": "altitude_acceptance",
    "MPC_LAND_SPEED": "land_speed",
    "MPC_XY_CRUISE": "cruise_speed",
    "RTL_RETURN_ALT": "rtl_return_altitude",
    "COM_OF_LOSS_T": "offboard_loss_timeout",
    "COM_FAIL_ACT_T": "failsafe_action_delay",
    "COM_DISARM_LAND": "disarm_land_delay",
    "COM_DISARM_PRFLT": "disarm_preflight_delay",
    "BAT_CRIT_THR": "battery_critical",
    "BAT_EMERGEN_THR": "battery_emergency",
}


class KinematicState(Protocol):
    """What the commander reads from the simulated vehicle (world ENU)."""

    @property
    def position(self) -> FloatArray: ...
    @property
    def velocity(self) -> FloatArray: ...
    @property
    def yaw(self) -> float: ...
    @property
    def on_ground(self) -> bool: ...


class _RtlPhase(Enum):
    CLIMB = "climb"
    RETURN = "return"
    LAND = "land"


class Px4Commander:
    """PX4's commander + navigator for one multicopter. See the module docstring for the behaviour.

    Args:
        params: the parameters (replace them later with :meth:`set_params`).
        boot_time: time of boot (s); the local position becomes valid ``estimator_init_time`` later.
        home_position: initial home (world ENU, m); PX4 sets home again at every arming.
    """

    def __init__(self, params: Px4Params, boot_time: float, home_position: FloatArray) -> None:
        self.params = params
        self._boot = boot_time
        self.mode = Px4Mode.AUTO_LOITER
        #: Time of the latest mode change (s).
        self.mode_since = boot_time
        self.armed = False
        self.home_position = np.asarray(home_position, dtype=np.float64).reshape(3).copy()
        #: Incremented whenever home changes (the shell then sends HOME_POSITION).
        self.home_version = 0
        self.landed_state = LandedState.ON_GROUND
        self._last_t: float | None = None
        self._armed_at = math.nan
        self._took_off = False
        self._ground_since = math.nan
        self._target: Setpoint | None = None  # hold / takeoff / land / RTL carrot
        self._goal = np.zeros(3)
        self._rtl_phase = _RtlPhase.CLIMB
        self._offboard_sp: Setpoint | None = None
        self._offboard_t = -math.inf
        self._failsafe_at = math.nan
        self._battery = 1.0
        self._battery_level = 0  # 0 ok, 1 critical, 2 emergency
        self._events: list[str] = []
        #: Offboard setpoints received, and setpoints dropped because they were not usable.
        self.offboard_setpoints = 0
        self.dropped_setpoints = 0

    # --- queries -----------------------------------------------------------------------------------------

    def local_position_valid(self, now: float) -> bool:
        return now - self._boot >= self.params.estimator_init_time

    @property
    def last_offboard_setpoint(self) -> float:
        """Time of the latest offboard setpoint (s); -inf before the first."""
        return self._offboard_t

    def offboard_signal_ok(self, now: float) -> bool:
        return now - self._offboard_t <= self.params.offboard_loss_timeout

    @property
    def failsafe_pending(self) -> bool:
        return not math.isnan(self._failsafe_at)

    def take_events(self) -> list[str]:
        """Messages for the operator since the last call (sent as STATUSTEXT)."""
        events, self._events = self._events, []
        return events

    def set_params(self, params: Px4Params) -> None:
        self.params = params

    # --- commands --------------------------------------------------------------------------------------------

    def arm(self, now: float, state: KinematicState) -> CommandResult:
        if self.armed:
            return CommandResult.ACCEPTED
        if not self.local_position_valid(now):
            self._event("Arming denied: no local position")
            return CommandResult.TEMPORARILY_REJECTED
        if self._battery < self.params.battery_critical:
            self._event("Arming denied: battery critically low")
            return CommandResult.DENIED
        if self.mode == Px4Mode.OFFBOARD and not self.offboard_signal_ok(now):
            self._event("Arming denied: no offboard signal")
            return CommandResult.DENIED
        manual_without_rc = self.mode in _MANUAL_MODES and not self.params.rc_available
        if self.mode in (Px4Mode.AUTO_LAND, Px4Mode.AUTO_RTL) or manual_without_rc:
            self._event(f"Arming denied: not possible in {self.mode.name}")
            return CommandResult.DENIED
        self.armed = True
        self._armed_at = now
        self._took_off = False
        self._ground_since = math.nan
        self.home_position = np.asarray(state.position, dtype=np.float64).copy()
        self.home_version += 1
        if self.mode == Px4Mode.AUTO_LOITER:
            self._hold_here(state)
        self._event("Armed")
        return CommandResult.ACCEPTED

    def disarm(self, now: float, state: KinematicState, force: bool = False) -> CommandResult:
        if not self.armed:
            return CommandResult.ACCEPTED
        if not state.on_ground and not force:
            self._event("Disarming denied: not landed")
            return CommandResult.DENIED
        self._disarm("commanded")
        return CommandResult.ACCEPTED

    def set_mode(self, mode: Px4Mode, now: float, state: KinematicState) -> CommandResult:
        """An operator's or the companion's mode request (DO_SET_MODE)."""
        if mode == self.mode:
            self._failsafe_at = math.nan
            return CommandResult.ACCEPTED
        if mode in _MANUAL_MODES and not self.params.rc_available:
            self._event(f"Switching to {mode.name} not possible: no RC")
            return CommandResult.TEMPORARILY_REJECTED
        if not self.local_position_valid(now) and mode not in _MANUAL_MODES:
            return CommandResult.TEMPORARILY_REJECTED
        if mode == Px4Mode.OFFBOARD and not self.offboard_signal_ok(now):
            self._event("Switching to Offboard not possible: no offboard signal")
            return CommandResult.TEMPORARILY_REJECTED
        if mode == Px4Mode.AUTO_MISSION:
            self._event("Switching to Mission not possible: no mission")
            return CommandResult.TEMPORARILY_REJECTED
        if mode == Px4Mode.AUTO_TAKEOFF:
            return self.takeoff(now, state, None)
        self._enter(mode, now, state)
        return CommandResult.ACCEPTED

    def takeoff(self, now: float, state: KinematicState, altitude_above_home: float | None) -> CommandResult:
        """AUTO.TAKEOFF to ``altitude_above_home`` (m; None or NaN: ``MIS_TAKEOFF_ALT``)."""
        if not self.local_position_valid(now):
            return CommandResult.TEMPORARILY_REJECTED
        if not state.on_ground:
            self._event("Takeoff denied: already flying")
            return CommandResult.DENIED
        alt = self.params.takeoff_altitude
        if altitude_above_home is not None and math.isfinite(altitude_above_home):
            alt = altitude_above_home
        if alt <= 0.0:
            return CommandResult.DENIED
        p = np.asarray(state.position, dtype=np.float64)
        self._goal = np.array([p[0], p[1], self.home_position[2] + alt])
        self._target = Setpoint.hold(p, state.yaw)
        self._enter(Px4Mode.AUTO_TAKEOFF, now, state)
        return CommandResult.ACCEPTED

    def land(self, now: float, state: KinematicState) -> CommandResult:
        if not self.local_position_valid(now):
            return CommandResult.TEMPORARILY_REJECTED
        self._enter(Px4Mode.AUTO_LAND, now, state)
        return CommandResult.ACCEPTED

    def return_to_launch(self, now: float, state: KinematicState) -> CommandResult:
        if not self.local_position_valid(now):
            return CommandResult.TEMPORARILY_REJECTED
        self._enter(Px4Mode.AUTO_RTL, now, state)
        return CommandResult.ACCEPTED

    def offboard_setpoint(self, sp: Setpoint, now: float) -> bool:
        """A SET_POSITION_TARGET_LOCAL_NED, in ENU, NaN in the components its type_mask ignores.

        Returns False (and counts it) when it carries no usable component.
        """
        usable = np.isfinite(sp.position).any() or np.isfinite(sp.velocity).any() or np.isfinite(sp.acceleration).any()
        if not usable:
            self.dropped_setpoints += 1
            return False
        self._offboard_sp = sp
        self._offboard_t = now
        self.offboard_setpoints += 1
        return True

    def battery(self, remaining: float, now: float, state: KinematicState) -> None:
        """The battery's state of charge (0..1); crossing a threshold warns and may trigger the action."""
        self._battery = remaining
        level = 2 if remaining < self.params.battery_emergency else 1 if remaining < self.params.battery_critical else 0
        if level <= self._battery_level:
            self._battery_level = min(self._battery_level, level)
            return
        self._battery_level = level
        self._event("Battery level critical" if level == 1 else "Battery level emergency")
        action = self.params.low_battery_action
        if not self.armed or state.on_ground or action == "warning":
            return
        if action == "land" or level == 2:
            if self.mode != Px4Mode.AUTO_LAND:
                self._enter(Px4Mode.AUTO_LAND, now, state)
        elif self.mode not in (Px4Mode.AUTO_RTL, Px4Mode.AUTO_LAND):
            self._enter(Px4Mode.AUTO_RTL, now, state)

    # --- the navigator ---------------------------------------------------------------------------------------

    def update(self, now: float, state: KinematicState) -> Setpoint | None:
        """Advance the mode logic to ``now`` and return the position controller's setpoint.

        None means no control input: the vehicle rests on the ground (disarmed).
        """
        dt = 0.0 if self._last_t is None else max(0.0, now - self._last_t)
        self._last_t = now
        self._update_failsafe(now, state)
        self._update_landing(now, state)
        if not self.armed:
            self.landed_state = LandedState.ON_GROUND if state.on_ground else LandedState.IN_AIR
            return None
        if not state.on_ground and state.position[2] > self.home_position[2] + 0.3:
            self._took_off = True
        sp = self._mode_setpoint(now, dt, state)
        self.landed_state = self._landed_state(state)
        return sp

    def _mode_setpoint(self, now: float, dt: float, state: KinematicState) -> Setpoint:
        p = np.asarray(state.position, dtype=np.float64)
        if self.mode == Px4Mode.OFFBOARD and self._offboard_sp is not None:
            return self._offboard_sp
        if self.mode == Px4Mode.AUTO_TAKEOFF:
            assert self._target is not None
            self._target = _approach(self._target, self._goal, self.params.takeoff_speed, dt)
            if abs(p[2] - self._goal[2]) < self.params.altitude_acceptance:
                self._event("Takeoff complete")
                self.mode = Px4Mode.AUTO_LOITER
                self.mode_since = now
                self._target = Setpoint.hold(self._goal, self._target.yaw)
            return self._target
        if self.mode == Px4Mode.AUTO_LAND:
            return self._descend(state)
        if self.mode == Px4Mode.AUTO_RTL:
            return self._rtl(dt, state)
        if self._target is None:
            self._hold_here(state)
        assert self._target is not None
        return self._target

    def _rtl(self, dt: float, state: KinematicState) -> Setpoint:
        p = np.asarray(state.position, dtype=np.float64)
        assert self._target is not None
        if self._rtl_phase == _RtlPhase.CLIMB:
            self._target = _approach(self._target, self._goal, self.params.takeoff_speed, dt)
            if abs(p[2] - self._goal[2]) < self.params.altitude_acceptance:
                self._rtl_phase = _RtlPhase.RETURN
                self._goal = np.array([self.home_position[0], self.home_position[1], self._goal[2]])
            return self._target
        if self._rtl_phase == _RtlPhase.RETURN:
            self._target = _approach(self._target, self._goal, self.params.cruise_speed, dt)
            if np.linalg.norm(p[:2] - self._goal[:2]) < 1.0 and np.allclose(self._target.position, self._goal):
                self._rtl_phase = _RtlPhase.LAND
                self._target = Setpoint.hold(self._goal, self._target.yaw)
            return self._target
        return self._descend(state)

    def _descend(self, state: KinematicState) -> Setpoint:
        assert self._target is not None
        xy = self._target.position[:2]
        return Setpoint(
            np.array([xy[0], xy[1], np.nan]),
            np.array([0.0, 0.0, -self.params.land_speed]),
            np.zeros(3),
            self._target.yaw,
        )

    def _landed_state(self, state: KinematicState) -> LandedState:
        if state.on_ground:
            return LandedState.ON_GROUND
        if self.mode == Px4Mode.AUTO_TAKEOFF:
            return LandedState.TAKEOFF
        if self.mode == Px4Mode.AUTO_LAND or (self.mode == Px4Mode.AUTO_RTL and self._rtl_phase == _RtlPhase.LAND):
            return LandedState.LANDING
        return LandedState.IN_AIR

    def _update_failsafe(self, now: float, state: KinematicState) -> None:
        if self.mode == Px4Mode.OFFBOARD and not self.offboard_signal_ok(now):
            self._event("Failsafe: offboard signal lost, holding")
            self._enter(Px4Mode.AUTO_LOITER, now, state)
            if self.armed and not state.on_ground and self.params.offboard_loss_action != "hold":
                self._failsafe_at = now + self.params.failsafe_action_delay
            return
        if self.failsafe_pending and now >= self._failsafe_at:
            action = self.params.offboard_loss_action
            self._failsafe_at = math.nan
            self._event(f"Failsafe: offboard signal lost, {action}")
            self._enter(Px4Mode.AUTO_RTL if action == "rtl" else Px4Mode.AUTO_LAND, now, state)

    def _update_landing(self, now: float, state: KinematicState) -> None:
        if not self.armed:
            return
        if not state.on_ground:
            self._ground_since = math.nan
            return
        if math.isnan(self._ground_since):
            self._ground_since = now
        if self._took_off and now - self._ground_since >= self.params.disarm_land_delay:
            self._disarm("landed")
        elif not self._took_off and now - self._armed_at >= self.params.disarm_preflight_delay:
            self._disarm("no takeoff")

    # --- helpers -----------------------------------------------------------------------------------------------

    def _enter(self, mode: Px4Mode, now: float, state: KinematicState) -> None:
        self._failsafe_at = math.nan
        p = np.asarray(state.position, dtype=np.float64)
        if mode == Px4Mode.AUTO_LOITER or mode in _MANUAL_MODES:
            self._hold_here(state)
        elif mode == Px4Mode.AUTO_LAND:
            self._target = Setpoint.hold(p, state.yaw)
        elif mode == Px4Mode.AUTO_RTL:
            self._rtl_phase = _RtlPhase.CLIMB
            climb_to = max(p[2], self.home_position[2] + self.params.rtl_return_altitude)
            self._goal = np.array([p[0], p[1], climb_to])
            self._target = Setpoint.hold(p, state.yaw)
        if mode != self.mode:
            self._event(f"Mode {mode.name}")
            self.mode_since = now
        self.mode = mode

    def _hold_here(self, state: KinematicState) -> None:
        self._target = Setpoint.hold(state.position, state.yaw)

    def _disarm(self, why: str) -> None:
        self.armed = False
        self._failsafe_at = math.nan
        self._target = None
        self._event(f"Disarmed ({why})")

    def _event(self, text: str) -> None:
        self._events.append(text)


def _approach(current: Setpoint, goal: FloatArray, speed: float, dt: float) -> Setpoint:
    """Move the carrot ``current`` towards ``goal`` at ``speed`` (m/s) for ``dt`` s, with velocity feed-forward."""
    delta = goal - current.position
    dist = float(np.linalg.norm(delta))
    step = speed * dt
    if dist <= step or dist < 1e-9:
        return Setpoint.hold(goal, current.yaw)
    direction = delta / dist
    return Setpoint(current.position + direction * step, direction * speed, np.zeros(3), current.yaw)


def params_with(params: Px4Params, name: str, value: float) -> Px4Params | None:
    """``params`` with the PX4 parameter ``name`` set to ``value``; None for an unknown name or bad value."""
    field_name = PX4_PARAM_NAMES.get(name)
    if field_name is None or not math.isfinite(value):
        return None
    meta = Px4Params.__dataclass_fields__[field_name].metadata
    if (meta["lo"] is not None and value < meta["lo"]) or (meta["hi"] is not None and value > meta["hi"]):
        return None
    return replace(params, **{field_name: float(value)})
