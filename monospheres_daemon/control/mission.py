"""The mission state machine: pure, stepped with explicit time (seconds, any monotonic epoch).

Every step takes a :class:`MissionInputs` snapshot of what the daemon knows and returns the state, the
action the daemon should be carrying out in it (level-triggered: repeat or keep it up while it is
returned; ``entered`` marks the first step of a state for one-shot commands), events for telemetry and
the reply to a command given in that step.

Order inside a step: automatic transitions first (takeover, battery, VIO, workers, limits, progress),
then the command, accepted or refused by the state that results. Once the autopilot leaves the
commanded mode (pilot or failsafe took over), the link is lost in flight or the vehicle is disarmed in the
air, the machine ends in TAKEN_OVER and only ever answers STOP_COMMANDING; ABORT likewise.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from monospheres_daemon.control.options import MissionOptions


class MissionState(enum.Enum):
    IDLE = "idle"
    PREFLIGHT = "preflight"
    ARMING = "arming"
    TAKEOFF = "takeoff"
    EXPLORING = "exploring"
    STOPPED = "stopped"
    HOLD = "hold"
    RETURNING = "returning"
    LANDING = "landing"
    LANDED = "landed"
    TAKEN_OVER = "taken_over"
    ABORT = "abort"


class Action(enum.Enum):
    """What the daemon does while the state lasts."""

    NONE = "none"  # send nothing
    ARM = "arm"  # request arming (retry at the daemon's own interval)
    TAKEOFF = "takeoff"  # autopilot take-off to MissionOptions.takeoff_altitude
    FOLLOW_EXPLORATION = "follow_exploration"  # stream tracker setpoints along exploration paths (offboard)
    BRAKE_AND_REPLAN = "brake_and_replan"  # tracker.brake(), ask the planner for a new path
    HOLD = "hold"  # stream a hold setpoint at the braked position (offboard)
    FOLLOW_HOME_PATH = "follow_home_path"  # stream tracker setpoints along the return-home path
    LAND = "land"  # autopilot land mode
    DISARM = "disarm"  # request disarming (on the ground)
    STOP_COMMANDING = "stop_commanding"  # stop streaming and send nothing more: the autopilot has control


class Command(enum.Enum):
    START = "start"
    PAUSE = "pause"
    RESUME = "resume"
    RETURN_HOME = "return_home"
    LAND = "land"
    ABORT = "abort"


class HoldReason(enum.Enum):
    PAUSED = "paused"  # by command; cleared by resume
    VIO = "vio"  # VIO lost or stale; cleared when it is back
    WORKER = "worker"  # a worker process is down; cleared when all are alive
    STUCK = "stuck"  # no collision-free path after a stop; cleared by resume or a new path


_FLYING = frozenset({MissionState.TAKEOFF, MissionState.EXPLORING, MissionState.STOPPED, MissionState.HOLD,
                     MissionState.RETURNING, MissionState.LANDING})
_TERMINAL = frozenset({MissionState.TAKEN_OVER, MissionState.ABORT})
_CRUISING = frozenset({MissionState.EXPLORING, MissionState.STOPPED, MissionState.RETURNING})
_LEVEL_ACTION = {
    MissionState.IDLE: Action.NONE,
    MissionState.PREFLIGHT: Action.NONE,
    MissionState.ARMING: Action.ARM,
    MissionState.TAKEOFF: Action.TAKEOFF,
    MissionState.EXPLORING: Action.FOLLOW_EXPLORATION,
    MissionState.STOPPED: Action.BRAKE_AND_REPLAN,
    MissionState.HOLD: Action.HOLD,
    MissionState.RETURNING: Action.FOLLOW_HOME_PATH,
    MissionState.LANDING: Action.LAND,
    MissionState.LANDED: Action.NONE,
    MissionState.TAKEN_OVER: Action.STOP_COMMANDING,
    MissionState.ABORT: Action.STOP_COMMANDING,
}


@dataclass(frozen=True)
class MissionInputs:
    """Everything the daemon knows at one step. Defaults mean "nothing known" (no VIO, no vehicle).

    Units: seconds, metres (world ENU), fractions in [0, 1]. Non-finite numbers count as unknown.
    """

    vio_tracking: bool = False  # the VIO reports tracking
    vio_age_s: float = math.inf  # age of the newest VIO frame
    connected: bool = False  # vehicle link alive
    healthy: bool = False  # autopilot reports ready to arm (sensors, estimator)
    armed: bool = False
    landed: bool = True  # autopilot's landed state (on ground)
    in_commanded_mode: bool = False  # the autopilot is in the mode the daemon commanded for this state
    altitude: float = math.nan  # height above the take-off point
    position: tuple[float, float, float] = (math.nan, math.nan, math.nan)  # world position
    battery_remaining: float = math.nan  # remaining charge fraction
    home_path_length: float = math.nan  # length of the current planned path home
    exploration_done: bool = False  # no viewpoint left
    path_stamp: float = -math.inf  # time the current path (exploration or home) was planned
    path_goal_reached: bool = False  # the tracker reached the current path's goal
    collision_stop: bool = False  # live-cloud check hit this step
    geofence_breach: bool = False  # the vehicle left the exploration box (shrunk by its margin)
    workers_alive: bool = False  # mapping and exploration workers up
    worker_restarts: int = 0  # worker restarts since the daemon started
    command: Command | None = None


@dataclass(frozen=True)
class CommandReply:
    command: Command
    accepted: bool
    reason: str


@dataclass(frozen=True)
class MissionOutput:
    state: MissionState
    action: Action
    entered: bool  # the state was entered at this step
    events: tuple[str, ...] = ()
    reply: CommandReply | None = None
    hold_reasons: frozenset[HoldReason] = field(default_factory=frozenset)


def _finite(x: float) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


class MissionStateMachine:
    """See the module docstring; one instance per mission (LANDED, TAKEN_OVER and ABORT are final)."""

    def __init__(self, options: MissionOptions) -> None:
        self.options = options
        self.state = MissionState.IDLE
        self.hold_reasons: set[HoldReason] = set()
        self.resume_state = MissionState.EXPLORING
        self._now = -math.inf
        self._entered_at = -math.inf
        self._takeoff_at: float | None = None
        self._vio_ok_at = -math.inf
        self._link_ok_at = -math.inf
        self._mode_ok_at = -math.inf
        self._home: tuple[float, float, float] | None = None
        self._armed_by_us = False
        self._events: list[str] = []

    # ------------------------------------------------------------------------------------------ step
    def step(self, inputs: MissionInputs, now: float) -> MissionOutput:
        """Advance to ``now`` with ``inputs``; never raises for any inputs (bad numbers are unknowns)."""
        self._events = []
        if not _finite(now):
            self._events.append(f"invalid time {now!r} ignored")
            now = self._now if _finite(self._now) else 0.0
        self._now = max(now, self._now)
        before = self.state
        self._track(inputs)
        self._automatic(inputs)
        reply = None if inputs.command is None else self._command(inputs.command, inputs)
        if self.state is MissionState.IDLE and not inputs.armed:
            self._armed_by_us = False
        return MissionOutput(self.state, self._action(inputs), self.state is not before, tuple(self._events), reply,
                             frozenset(self.hold_reasons))

    # ------------------------------------------------------------------------------------ bookkeeping
    def _go(self, state: MissionState, reason: str) -> None:
        if state is self.state:
            return
        self._events.append(f"{self.state.name} -> {state.name}: {reason}")
        if state in (MissionState.HOLD, MissionState.STOPPED) and self.state in (
                MissionState.EXPLORING, MissionState.RETURNING):
            self.resume_state = self.state
        if state is not MissionState.HOLD:
            self.hold_reasons.clear()
        self.state = state
        self._entered_at = self._now
        self._mode_ok_at = self._now

    def _hold(self, reason: HoldReason, why: str) -> None:
        self.hold_reasons.add(reason)
        self._go(MissionState.HOLD, why)

    def _track(self, i: MissionInputs) -> None:
        if i.vio_tracking and _finite(i.vio_age_s) and i.vio_age_s <= self.options.vio_max_age:
            self._vio_ok_at = self._now
        if i.connected:
            self._link_ok_at = self._now
        if i.in_commanded_mode:
            self._mode_ok_at = self._now

    def _vio_lost_for(self) -> float:
        return self._now - self._vio_ok_at

    def _ready(self, i: MissionInputs) -> list[str]:
        missing = []
        if self._vio_lost_for() > 0.0:
            missing.append("VIO not tracking")
        if not i.connected:
            missing.append("vehicle not connected")
        elif not i.healthy:
            missing.append("vehicle not healthy")
        if not i.workers_alive:
            missing.append("workers down")
        return missing

    # ----------------------------------------------------------------------------------- energy model
    def _energy_needed_wh(self, i: MissionInputs) -> float:
        """Energy (Wh) to fly home along the home path (or the detoured straight line) and land."""
        o = self.options
        length = i.home_path_length
        if not (_finite(length) and length >= 0.0):
            p = i.position
            if self._home is None or not all(_finite(c) for c in p):
                return math.nan
            length = o.home_detour_factor * math.dist(p, self._home)
        altitude = i.altitude if _finite(i.altitude) and i.altitude > 0.0 else 0.0
        seconds = length / o.return_speed + altitude / o.descent_speed
        return seconds * o.cruise_power_w / 3600.0

    def _battery(self, i: MissionInputs) -> str | None:
        """'land' / 'return' with the reason appended, or None."""
        o = self.options
        remaining = i.battery_remaining
        if not _finite(remaining):
            return None
        if remaining <= o.battery_land_floor:
            return f"land:battery {remaining:.0%} at or below the {o.battery_land_floor:.0%} floor"
        needed = self._energy_needed_wh(i)
        left = remaining * o.battery_capacity_wh
        if _finite(needed) and left - needed <= o.battery_reserve * o.battery_capacity_wh:
            return f"return:battery {left:.1f} Wh left, {needed:.1f} Wh needed home + {o.battery_reserve:.0%} reserve"
        return None

    # ------------------------------------------------------------------------------- automatic rules
    def _automatic(self, i: MissionInputs) -> None:
        o = self.options
        s = self.state
        elapsed = self._now - self._entered_at
        if s in _FLYING and self._taken_over(i):
            return
        if s is MissionState.PREFLIGHT:
            missing = self._ready(i)
            if not missing and i.landed:
                self._armed_by_us = True
                self._go(MissionState.ARMING, "preflight checks passed")
            elif elapsed > o.preflight_timeout:
                self._go(MissionState.IDLE, "preflight checks failed: " + ", ".join(missing or ["not on ground"]))
        elif s is MissionState.ARMING:
            missing = self._ready(i)
            if missing:
                self._go(MissionState.IDLE, "arming cancelled: " + ", ".join(missing))
            elif i.armed:
                self._takeoff_at = self._now
                p = i.position
                self._home = (float(p[0]), float(p[1]), float(p[2])) if all(_finite(c) for c in p) else None
                self._go(MissionState.TAKEOFF, "armed")
            elif elapsed > o.arm_timeout:
                self._go(MissionState.IDLE, f"arming timed out after {o.arm_timeout:g} s")
        elif s is MissionState.TAKEOFF:
            battery = self._battery(i)
            if battery is not None and battery.startswith("land:"):
                self._go(MissionState.LANDING, battery[5:])
            elif self._vio_lost_for() > o.vio_timeout:
                self._go(MissionState.LANDING, f"VIO lost for {self._vio_lost_for():.1f} s during take-off")
            elif _finite(i.altitude) and i.altitude >= o.takeoff_altitude - o.takeoff_tolerance:
                self._go(MissionState.EXPLORING, f"take-off altitude {i.altitude:.2f} m reached")
            elif elapsed > o.takeoff_timeout:
                self._go(MissionState.LANDING, f"take-off timed out after {o.takeoff_timeout:g} s")
        elif s in _CRUISING or s is MissionState.HOLD:
            self._cruising(i)
        elif s is MissionState.LANDING and i.landed:
            self._go(MissionState.LANDED, "landed")

    def _taken_over(self, i: MissionInputs) -> bool:
        o = self.options
        if self._now - self._link_ok_at > o.link_timeout:
            self._go(MissionState.TAKEN_OVER, f"vehicle link lost for more than {o.link_timeout:g} s")
        elif i.connected and not i.armed:
            if i.landed:
                self._go(MissionState.LANDED, "disarmed on the ground")
                return True
            self._go(MissionState.TAKEN_OVER, "disarmed in the air")
        elif i.connected and self._now - self._mode_ok_at > o.mode_switch_grace:
            self._go(MissionState.TAKEN_OVER, "autopilot left the commanded mode (pilot or failsafe took over)")
        return self.state in _TERMINAL

    def _cruising(self, i: MissionInputs) -> None:
        o = self.options
        battery = self._battery(i)
        vio_lost = self._vio_lost_for()
        if battery is not None and battery.startswith("land:"):
            self._go(MissionState.LANDING, battery[5:])
            return
        if vio_lost > o.vio_land_timeout:
            self._go(MissionState.LANDING, f"VIO lost for {vio_lost:.1f} s")
            return
        home_reason = None
        if battery is not None:
            home_reason = battery[7:]
        elif self._takeoff_at is not None and self._now - self._takeoff_at > o.mission_time_limit:
            home_reason = f"mission time limit {o.mission_time_limit:g} s"
        elif i.worker_restarts > o.max_worker_restarts:
            home_reason = f"{i.worker_restarts} worker restarts (limit {o.max_worker_restarts})"
        elif self.state is not MissionState.RETURNING and self.resume_state is not MissionState.RETURNING:
            if i.exploration_done:
                home_reason = "exploration done"
            elif i.geofence_breach:
                home_reason = "geofence breached"
        if home_reason is not None:
            self._return_home(home_reason)
        faults = {HoldReason.VIO: vio_lost > o.vio_timeout, HoldReason.WORKER: not i.workers_alive}
        if self.state is MissionState.HOLD:
            for reason, active in faults.items():
                if not active:
                    self.hold_reasons.discard(reason)
        for reason, active in faults.items():
            if active and reason not in self.hold_reasons:
                why = f"VIO lost for {vio_lost:.1f} s" if reason is HoldReason.VIO else "worker down"
                self._hold(reason, why)
        s = self.state
        if s is MissionState.HOLD:
            if HoldReason.STUCK in self.hold_reasons and i.path_stamp > self._entered_at:
                self.hold_reasons.discard(HoldReason.STUCK)
            if not self.hold_reasons:
                self._go(self.resume_state, "hold cleared")
        elif i.collision_stop and s is not MissionState.STOPPED:
            self._go(MissionState.STOPPED, "collision stop")
        elif s is MissionState.STOPPED:
            if i.path_stamp > self._entered_at and not i.collision_stop:
                self._go(self.resume_state, "new path after the stop")
            elif self._now - self._entered_at > o.stopped_timeout:
                self._hold(HoldReason.STUCK, f"no new path within {o.stopped_timeout:g} s of the stop")
        elif s is MissionState.RETURNING and i.path_goal_reached and self._entered_at < self._now:
            self._go(MissionState.LANDING, "home reached")

    def _return_home(self, reason: str) -> None:
        """Go home; from HOLD, resume into RETURNING once faults clear (pause and stuck are dropped)."""
        if self.state is MissionState.HOLD:
            if self.resume_state is MissionState.RETURNING:
                return
            self._events.append(f"return home after the hold: {reason}")
            self.resume_state = MissionState.RETURNING
            self.hold_reasons -= {HoldReason.PAUSED, HoldReason.STUCK}
            if not self.hold_reasons:
                self._go(MissionState.RETURNING, reason)
        else:
            self._go(MissionState.RETURNING, reason)

    # ---------------------------------------------------------------------------------------- commands
    def _command(self, command: Command, i: MissionInputs) -> CommandReply:
        s = self.state
        name = s.name
        if command is Command.START:
            if s is MissionState.IDLE:
                self._go(MissionState.PREFLIGHT, "start command")
                return CommandReply(command, True, "preflight checks")
            return CommandReply(command, False, f"start only from IDLE (state {name})")
        if command is Command.ABORT:
            if s in (MissionState.PREFLIGHT, MissionState.ARMING) or (s is MissionState.TAKEOFF and i.landed):
                self._go(MissionState.IDLE, "abort command")
                return CommandReply(command, True, "back to IDLE")
            if s in _FLYING:
                self._go(MissionState.ABORT, "abort command")
                return CommandReply(command, True, "stopped commanding; the autopilot has control")
            return CommandReply(command, False, f"nothing to abort in {name}")
        if s in _TERMINAL:
            return CommandReply(command, False, f"the autopilot has control (state {name})")
        if s not in _FLYING:
            return CommandReply(command, False, f"not flying (state {name})")
        if command is Command.LAND:
            if s is MissionState.LANDING:
                return CommandReply(command, False, "already landing")
            self._go(MissionState.LANDING, "land command")
            return CommandReply(command, True, "landing")
        if s in (MissionState.TAKEOFF, MissionState.LANDING):
            return CommandReply(command, False, f"{command.value} not possible during {name}")
        if command is Command.RETURN_HOME:
            if s is MissionState.RETURNING or (
                    s in (MissionState.HOLD, MissionState.STOPPED) and self.resume_state is MissionState.RETURNING):
                return CommandReply(command, False, "already returning")
            self._return_home("return-home command")
            return CommandReply(command, True, "returning home")
        if command is Command.PAUSE:
            already = s is MissionState.HOLD
            self._hold(HoldReason.PAUSED, "pause command")
            return CommandReply(command, True, "already holding" if already else "holding")
        if s is not MissionState.HOLD:
            return CommandReply(command, False, f"not holding (state {name})")
        self.hold_reasons -= {HoldReason.PAUSED, HoldReason.STUCK}
        if self.hold_reasons:
            waiting = ", ".join(sorted(r.value for r in self.hold_reasons))
            return CommandReply(command, True, f"resumes when clear: {waiting}")
        self._go(self.resume_state, "resume command")
        return CommandReply(command, True, f"resuming {self.resume_state.name}")

    # ------------------------------------------------------------------------------------------ output
    def _action(self, i: MissionInputs) -> Action:
        s = self.state
        if s is MissionState.LANDED or s is MissionState.IDLE:
            return Action.DISARM if i.armed and i.landed and self._armed_by_us else Action.NONE
        return _LEVEL_ACTION[s]
