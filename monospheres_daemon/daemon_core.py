"""The daemon's pure decisions: mission inputs from what it observed, and vehicle commands from the mission.

:func:`mission_inputs` turns one tick's observations (VIO, vehicle telemetry, planner and pilot flags) into
:class:`MissionInputs`; :class:`ControlCore` turns each :class:`MissionOutput` into what the shell does at
that tick: one background vehicle call at most (arm, take-off, offboard start, land, hold; retried every
``retry_interval`` seconds until accepted once in the state), whether to stream the pilot's setpoint, when
to reset or hold the pilot, and which planning requests the state wants. Time is passed in; no I/O.

Offboard is started once per streaming phase and never restarted by the daemon afterwards: if the pilot or
a failsafe switches the autopilot out of OFFBOARD, the mission sees the foreign mode and stops commanding
instead of fighting the pilot.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from monospheres_daemon.control.geofence import inside_fence
from monospheres_daemon.control.mission import Action, Command, HoldReason, MissionInputs, MissionOutput, MissionState
from monospheres_daemon.geometry import Box, FloatArray
from monospheres_daemon.vehicle.telemetry import FlightMode, LandedState, VehicleTelemetry

#: Autopilot modes that count as "the mode the daemon commanded" in each flying state.
_OFFBOARD_MODES = frozenset({FlightMode.OFFBOARD, FlightMode.GUIDED})
_COMMANDED_MODES: dict[MissionState, frozenset[FlightMode]] = {
    MissionState.TAKEOFF: frozenset({FlightMode.TAKEOFF, FlightMode.HOLD, FlightMode.READY, FlightMode.GUIDED}),
    MissionState.EXPLORING: _OFFBOARD_MODES,
    MissionState.STOPPED: _OFFBOARD_MODES,
    MissionState.HOLD: _OFFBOARD_MODES,
    MissionState.RETURNING: _OFFBOARD_MODES,
    MissionState.LANDING: frozenset({FlightMode.LAND}),
}
_STREAMING = frozenset({Action.FOLLOW_EXPLORATION, Action.BRAKE_AND_REPLAN, Action.HOLD, Action.FOLLOW_HOME_PATH})


class VehicleCall(enum.Enum):
    """One-shot vehicle commands, run in the background so they never block the control loop."""

    ARM = "arm"
    TAKEOFF = "takeoff"
    START_OFFBOARD = "start_offboard"
    LAND = "land"
    HOLD = "hold"


_ONE_SHOT_CALLS = {Action.ARM: VehicleCall.ARM, Action.TAKEOFF: VehicleCall.TAKEOFF, Action.LAND: VehicleCall.LAND}


class PlanKind(enum.Enum):
    EXPLORE = "explore"  # exploration planning ticks (paths to viewpoints)
    HOME = "home"  # return-home paths


def in_commanded_mode(state: MissionState, mode: FlightMode) -> bool:
    """Whether the autopilot's ``mode`` is the one the daemon commands in ``state`` (always true on the ground)."""
    expected = _COMMANDED_MODES.get(state)
    return expected is None or mode in expected


@dataclass(frozen=True)
class Observation:
    """What the daemon knows at one tick, besides the vehicle telemetry (world ENU, m, s)."""

    vio_tracking: bool
    vio_age_s: float
    position: FloatArray  # the vehicle position the mission and planner use
    ground_z: float  # world z of the take-off ground
    home_path_length: float
    exploration_done: bool
    path_stamp: float
    path_goal_reached: bool
    collision_stop: bool
    workers_alive: bool
    worker_restarts: int
    command: Command | None = None


def mission_inputs(obs: Observation, t: VehicleTelemetry, state: MissionState, bounds: Box,
                   geofence_margin: float) -> MissionInputs:
    """The mission inputs for ``obs`` and telemetry ``t`` while the mission is in ``state``."""
    p = np.asarray(obs.position, dtype=np.float64).reshape(3)
    finite = bool(np.isfinite(p).all())
    landed = t.landed_state == LandedState.ON_GROUND or (t.landed_state == LandedState.UNKNOWN and not t.armed)
    altitude = float(p[2] - obs.ground_z) if finite and math.isfinite(obs.ground_z) else math.nan
    return MissionInputs(
        vio_tracking=obs.vio_tracking,
        vio_age_s=obs.vio_age_s,
        connected=t.connected,
        healthy=t.connected and t.local_position_ok,
        armed=t.armed,
        landed=landed,
        in_commanded_mode=in_commanded_mode(state, t.flight_mode),
        altitude=altitude,
        position=(float(p[0]), float(p[1]), float(p[2])),
        battery_remaining=t.battery_remaining,
        home_path_length=obs.home_path_length,
        exploration_done=obs.exploration_done,
        path_stamp=obs.path_stamp,
        path_goal_reached=obs.path_goal_reached,
        collision_stop=obs.collision_stop,
        geofence_breach=finite and not inside_fence(p, bounds, geofence_margin),
        workers_alive=obs.workers_alive,
        worker_restarts=obs.worker_restarts,
        command=obs.command,
    )


@dataclass(frozen=True)
class ControlDecision:
    """What the shell does at one tick.

    Attributes:
        call: start this vehicle call now (in the background), or None.
        stream: send the pilot's setpoint for this tick.
        reset_pilot: reset the pilot from the vehicle state first (a streaming phase begins).
        hold_pilot: drop the pilot's path and brake to a hold.
        plan: planning requests the state wants.
        follow: planner paths of this kind go to the pilot (None: keep them away from it).
    """

    call: VehicleCall | None = None
    stream: bool = False
    reset_pilot: bool = False
    hold_pilot: bool = False
    plan: PlanKind | None = None
    follow: PlanKind | None = None


class ControlCore:
    """Per-state bookkeeping of one-shot calls and of the offboard phase."""

    def __init__(self, retry_interval: float) -> None:
        self.retry_interval = retry_interval
        self.offboard = False  # offboard accepted in the current streaming phase
        self.streaming = False
        self._state: MissionState | None = None
        self._accepted: set[VehicleCall] = set()
        self._tried_at: dict[VehicleCall, float] = {}
        self._in_flight: set[VehicleCall] = set()

    def decide(self, out: MissionOutput, now: float) -> ControlDecision:
        entered = out.entered or out.state is not self._state
        if out.state is not self._state:
            self._state = out.state
            self._accepted.clear()
            self._tried_at.clear()
        a = out.action
        if a not in _STREAMING:
            self.streaming = False
            self.offboard = False
            call = _ONE_SHOT_CALLS.get(a)
            if a is Action.STOP_COMMANDING and out.state is MissionState.ABORT:
                call = VehicleCall.HOLD
            return ControlDecision(call=self._due(call, now))
        reset = not self.streaming
        self.streaming = True
        call = None if self.offboard else self._due(VehicleCall.START_OFFBOARD, now)
        if a is Action.HOLD:
            stuck = HoldReason.STUCK in out.hold_reasons
            return ControlDecision(call, True, reset, entered, PlanKind.EXPLORE if stuck else None, None)
        if a is Action.FOLLOW_HOME_PATH:
            return ControlDecision(call, True, reset, entered, PlanKind.HOME, PlanKind.HOME)
        return ControlDecision(call, True, reset, False, PlanKind.EXPLORE, PlanKind.EXPLORE)

    def call_started(self, call: VehicleCall, now: float) -> None:
        self._in_flight.add(call)
        self._tried_at[call] = now

    def call_finished(self, call: VehicleCall, accepted: bool) -> None:
        """Record the autopilot's answer to ``call`` (an offboard start counts for the whole streaming phase)."""
        self._in_flight.discard(call)
        if accepted:
            self._accepted.add(call)
            if call is VehicleCall.START_OFFBOARD and self.streaming:
                self.offboard = True

    def _due(self, call: VehicleCall | None, now: float) -> VehicleCall | None:
        if call is None or call in self._accepted or call in self._in_flight:
            return None
        if now - self._tried_at.get(call, -math.inf) < self.retry_interval:
            return None
        return call
