"""ControlCore and mission_inputs: the daemon's decisions, stepped with explicit time."""

from __future__ import annotations

import math

import numpy as np

from monospheres_daemon.control.mission import Action, HoldReason, MissionOutput, MissionState
from monospheres_daemon.daemon_core import (
    ControlCore,
    Observation,
    PlanKind,
    VehicleCall,
    in_commanded_mode,
    mission_inputs,
)
from monospheres_daemon.geometry import Box
from monospheres_daemon.vehicle.telemetry import FlightMode, LandedState, VehicleTelemetry

ACTIONS = {MissionState.ARMING: Action.ARM, MissionState.TAKEOFF: Action.TAKEOFF,
           MissionState.EXPLORING: Action.FOLLOW_EXPLORATION, MissionState.STOPPED: Action.BRAKE_AND_REPLAN,
           MissionState.HOLD: Action.HOLD, MissionState.RETURNING: Action.FOLLOW_HOME_PATH,
           MissionState.LANDING: Action.LAND, MissionState.TAKEN_OVER: Action.STOP_COMMANDING,
           MissionState.ABORT: Action.STOP_COMMANDING, MissionState.IDLE: Action.NONE}


def out(state: MissionState, entered: bool = False, holds: frozenset = frozenset()) -> MissionOutput:
    return MissionOutput(state, ACTIONS[state], entered, hold_reasons=holds)


def test_one_shot_calls_retry_until_accepted_then_stop():
    core = ControlCore(retry_interval=1.0)
    assert core.decide(out(MissionState.ARMING, True), 0.0).call is VehicleCall.ARM
    core.call_started(VehicleCall.ARM, 0.0)
    assert core.decide(out(MissionState.ARMING), 0.1).call is None  # in flight
    core.call_finished(VehicleCall.ARM, False)
    assert core.decide(out(MissionState.ARMING), 0.5).call is None  # refused: wait for the retry interval
    assert core.decide(out(MissionState.ARMING), 1.1).call is VehicleCall.ARM
    core.call_started(VehicleCall.ARM, 1.1)
    core.call_finished(VehicleCall.ARM, True)
    assert core.decide(out(MissionState.ARMING), 5.0).call is None  # accepted once: never again in the state
    assert core.decide(out(MissionState.TAKEOFF, True), 5.1).call is VehicleCall.TAKEOFF


def test_offboard_starts_once_per_streaming_phase_and_is_never_restarted():
    core = ControlCore(retry_interval=0.5)
    d = core.decide(out(MissionState.EXPLORING, True), 0.0)
    assert d.call is VehicleCall.START_OFFBOARD and d.stream and d.reset_pilot
    assert d.plan is PlanKind.EXPLORE and d.follow is PlanKind.EXPLORE
    core.call_started(VehicleCall.START_OFFBOARD, 0.0)
    core.call_finished(VehicleCall.START_OFFBOARD, True)
    assert core.offboard
    for state, t in ((MissionState.STOPPED, 1.0), (MissionState.HOLD, 2.0), (MissionState.RETURNING, 3.0)):
        d = core.decide(out(state, True), t)
        assert d.call is None and d.stream and not d.reset_pilot


def test_hold_and_return_drop_the_path_and_route_paths():
    core = ControlCore(retry_interval=0.5)
    core.decide(out(MissionState.EXPLORING, True), 0.0)
    hold = core.decide(out(MissionState.HOLD, True, frozenset({HoldReason.VIO})), 1.0)
    assert hold.hold_pilot and hold.plan is None and hold.follow is None
    stuck = core.decide(out(MissionState.HOLD, False, frozenset({HoldReason.STUCK})), 1.1)
    assert not stuck.hold_pilot and stuck.plan is PlanKind.EXPLORE and stuck.follow is None
    home = core.decide(out(MissionState.RETURNING, True), 2.0)
    assert home.hold_pilot and home.plan is PlanKind.HOME and home.follow is PlanKind.HOME


def test_taken_over_sends_nothing_and_abort_asks_for_hold():
    core = ControlCore(retry_interval=0.5)
    core.decide(out(MissionState.EXPLORING, True), 0.0)
    d = core.decide(out(MissionState.TAKEN_OVER, True), 1.0)
    assert d.call is None and not d.stream and not core.streaming and not core.offboard
    core2 = ControlCore(retry_interval=0.5)
    core2.decide(out(MissionState.EXPLORING, True), 0.0)
    assert core2.decide(out(MissionState.ABORT, True), 1.0).call is VehicleCall.HOLD


def test_commanded_modes():
    assert in_commanded_mode(MissionState.EXPLORING, FlightMode.OFFBOARD)
    assert not in_commanded_mode(MissionState.EXPLORING, FlightMode.POSCTL)
    assert not in_commanded_mode(MissionState.HOLD, FlightMode.HOLD)  # the daemon holds in offboard
    assert in_commanded_mode(MissionState.TAKEOFF, FlightMode.TAKEOFF)
    assert not in_commanded_mode(MissionState.LANDING, FlightMode.RTL)
    assert in_commanded_mode(MissionState.IDLE, FlightMode.MANUAL)


def _obs(position: tuple[float, float, float], ground_z: float = 0.0) -> Observation:
    return Observation(True, 0.05, np.array(position), ground_z, 12.0, False, 3.0, False, True, True, 2)


def test_mission_inputs_from_observation_and_telemetry():
    box = Box(np.array([-5.0, -5.0, 0.0]), np.array([5.0, 5.0, 4.0]))
    t = VehicleTelemetry(connected=True, armed=True, flight_mode=FlightMode.OFFBOARD,
                         landed_state=LandedState.IN_AIR, local_position_ok=True, battery_remaining=0.5)
    i = mission_inputs(_obs((1.0, 2.0, 2.5), ground_z=0.5), t, MissionState.EXPLORING, box, 1.0)
    assert i.altitude == 2.0 and i.in_commanded_mode and i.healthy and not i.landed
    assert not i.geofence_breach and i.collision_stop and i.worker_restarts == 2 and i.home_path_length == 12.0
    outside = mission_inputs(_obs((4.5, 0.0, 2.0)), t, MissionState.EXPLORING, box, 1.0)
    assert outside.geofence_breach  # within the margin of the box wall
    unknown = mission_inputs(_obs((math.nan, 0.0, 0.0)), VehicleTelemetry(), MissionState.IDLE, box, 1.0)
    assert math.isnan(unknown.altitude) and not unknown.geofence_breach and unknown.landed
