import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from monospheres_daemon.control.mission import (
    Action,
    Command,
    HoldReason,
    MissionInputs,
    MissionState,
    MissionStateMachine,
)
from monospheres_daemon.control.options import MissionOptions

S = MissionState
A = Action
C = Command
OPTS = MissionOptions()
GROUND = MissionInputs(vio_tracking=True, vio_age_s=0.05, connected=True, healthy=True, armed=False, landed=True,
                       in_commanded_mode=True, altitude=0.0, position=(0.0, 0.0, 0.0), battery_remaining=1.0,
                       home_path_length=0.0, workers_alive=True)
AIR = dataclasses.replace(GROUND, armed=True, landed=False, altitude=1.5, position=(0.0, 0.0, 1.5))
NO_VIO = dataclasses.replace(AIR, vio_tracking=False)


def ground(**kw) -> MissionInputs:
    return dataclasses.replace(GROUND, **kw)


def air(**kw) -> MissionInputs:
    return dataclasses.replace(AIR, **kw)


def drive(name: str) -> tuple[MissionStateMachine, float]:
    """A machine brought into the named situation through real transitions; returns it and the last time."""
    sm = MissionStateMachine(OPTS)
    t = 0.0
    steps: list[MissionInputs] = []
    seq = {
        "IDLE": [],
        "PREFLIGHT": [ground(vio_tracking=False, command=C.START)],
        "ARMING": [ground(command=C.START), ground()],
    }
    takeoff = seq["ARMING"] + [ground(armed=True)]
    seq["TAKEOFF"] = takeoff
    exploring = takeoff + [air()]
    seq["EXPLORING"] = exploring
    seq["STOPPED"] = exploring + [air(collision_stop=True)]
    seq["HOLD_PAUSED"] = exploring + [air(command=C.PAUSE)]
    seq["HOLD_VIO"] = exploring + [NO_VIO]
    seq["HOLD_WORKER"] = exploring + [air(workers_alive=False)]
    seq["HOLD_STUCK"] = seq["STOPPED"] + [air()]
    seq["RETURNING"] = exploring + [air(exploration_done=True)]
    seq["STOPPED_RETURNING"] = seq["RETURNING"] + [air(collision_stop=True)]
    seq["HOLD_RETURNING"] = seq["RETURNING"] + [air(command=C.PAUSE)]
    seq["LANDING"] = exploring + [air(command=C.LAND)]
    seq["LANDED"] = seq["LANDING"] + [air(landed=True, altitude=0.0)]
    seq["TAKEN_OVER"] = exploring + [air(armed=False)]
    seq["ABORT"] = exploring + [air(command=C.ABORT)]
    steps = seq[name]
    gaps = {"HOLD_VIO": 1.5, "HOLD_STUCK": OPTS.stopped_timeout + 0.5}
    for k, inputs in enumerate(steps):
        t += gaps.get(name, 0.1) if k == len(steps) - 1 else 0.1
        sm.step(inputs, t)
    return sm, t


SETUP_STATE = {
    "IDLE": S.IDLE, "PREFLIGHT": S.PREFLIGHT, "ARMING": S.ARMING, "TAKEOFF": S.TAKEOFF, "EXPLORING": S.EXPLORING,
    "STOPPED": S.STOPPED, "HOLD_PAUSED": S.HOLD, "HOLD_VIO": S.HOLD, "HOLD_WORKER": S.HOLD, "HOLD_STUCK": S.HOLD,
    "RETURNING": S.RETURNING, "STOPPED_RETURNING": S.STOPPED, "HOLD_RETURNING": S.HOLD, "LANDING": S.LANDING,
    "LANDED": S.LANDED, "TAKEN_OVER": S.TAKEN_OVER, "ABORT": S.ABORT,
}
NEW_PATH = "new_path"  # marker: path_stamp = now
# (setup, inputs, dt, expected state, expected action, accepted (None: no command))
TABLE = [
    ("IDLE", ground(), 1.0, S.IDLE, A.NONE, None),
    ("IDLE", ground(command=C.START), 0.1, S.PREFLIGHT, A.NONE, True),
    ("IDLE", ground(command=C.LAND), 0.1, S.IDLE, A.NONE, False),
    ("IDLE", ground(command=C.ABORT), 0.1, S.IDLE, A.NONE, False),
    ("PREFLIGHT", ground(), 0.1, S.ARMING, A.ARM, None),
    ("PREFLIGHT", ground(vio_tracking=False), 1.0, S.PREFLIGHT, A.NONE, None),
    ("PREFLIGHT", ground(healthy=False), 1.0, S.PREFLIGHT, A.NONE, None),
    ("PREFLIGHT", ground(workers_alive=False), 1.0, S.PREFLIGHT, A.NONE, None),
    ("PREFLIGHT", ground(vio_tracking=False), OPTS.preflight_timeout + 1, S.IDLE, A.NONE, None),
    ("PREFLIGHT", ground(vio_tracking=False, command=C.ABORT), 0.1, S.IDLE, A.NONE, True),
    ("PREFLIGHT", ground(vio_tracking=False, command=C.START), 0.1, S.PREFLIGHT, A.NONE, False),
    ("ARMING", ground(armed=True), 0.1, S.TAKEOFF, A.TAKEOFF, None),
    ("ARMING", ground(), 1.0, S.ARMING, A.ARM, None),
    ("ARMING", ground(), OPTS.arm_timeout + 1, S.IDLE, A.NONE, None),
    ("ARMING", ground(vio_age_s=5.0), 0.1, S.IDLE, A.NONE, None),
    ("ARMING", ground(connected=False), 0.1, S.IDLE, A.NONE, None),
    ("ARMING", ground(command=C.ABORT), 0.1, S.IDLE, A.NONE, True),
    ("ARMING", ground(armed=True, command=C.ABORT), 0.1, S.IDLE, A.DISARM, True),
    ("TAKEOFF", air(altitude=0.5), 1.0, S.TAKEOFF, A.TAKEOFF, None),
    ("TAKEOFF", air(altitude=1.35), 0.1, S.EXPLORING, A.FOLLOW_EXPLORATION, None),
    ("TAKEOFF", air(altitude=0.5), OPTS.takeoff_timeout + 1, S.LANDING, A.LAND, None),
    ("TAKEOFF", air(altitude=0.5, vio_tracking=False), 1.5, S.LANDING, A.LAND, None),
    ("TAKEOFF", air(altitude=0.5, battery_remaining=0.05), 0.1, S.LANDING, A.LAND, None),
    ("TAKEOFF", air(altitude=0.5, in_commanded_mode=False), 1.0, S.TAKEOFF, A.TAKEOFF, None),
    ("TAKEOFF", air(altitude=0.5, in_commanded_mode=False), OPTS.mode_switch_grace + 0.5, S.TAKEN_OVER,
     A.STOP_COMMANDING, None),
    ("TAKEOFF", air(altitude=0.5, command=C.LAND), 0.1, S.LANDING, A.LAND, True),
    ("TAKEOFF", air(altitude=0.5, command=C.PAUSE), 0.1, S.TAKEOFF, A.TAKEOFF, False),
    ("TAKEOFF", air(altitude=0.5, command=C.ABORT), 0.1, S.ABORT, A.STOP_COMMANDING, True),
    ("TAKEOFF", ground(armed=True, command=C.ABORT), 0.1, S.IDLE, A.DISARM, True),
    ("EXPLORING", air(), 0.1, S.EXPLORING, A.FOLLOW_EXPLORATION, None),
    ("EXPLORING", air(exploration_done=True), 0.1, S.RETURNING, A.FOLLOW_HOME_PATH, None),
    ("EXPLORING", air(), OPTS.mission_time_limit + 1, S.RETURNING, A.FOLLOW_HOME_PATH, None),
    ("EXPLORING", air(battery_remaining=0.2, home_path_length=200.0), 0.1, S.RETURNING, A.FOLLOW_HOME_PATH, None),
    ("EXPLORING", air(battery_remaining=0.2, home_path_length=0.0), 0.1, S.EXPLORING, A.FOLLOW_EXPLORATION, None),
    ("EXPLORING", air(battery_remaining=0.2, home_path_length=math.nan, position=(150.0, 0.0, 1.5)), 0.1,
     S.RETURNING, A.FOLLOW_HOME_PATH, None),
    ("EXPLORING", air(battery_remaining=math.nan), 0.1, S.EXPLORING, A.FOLLOW_EXPLORATION, None),
    ("EXPLORING", air(battery_remaining=0.08), 0.1, S.LANDING, A.LAND, None),
    ("EXPLORING", air(vio_tracking=False), 0.5, S.EXPLORING, A.FOLLOW_EXPLORATION, None),
    ("EXPLORING", air(vio_tracking=False), 1.5, S.HOLD, A.HOLD, None),
    ("EXPLORING", air(vio_age_s=2.0), 1.5, S.HOLD, A.HOLD, None),
    ("EXPLORING", air(vio_tracking=False), OPTS.vio_land_timeout + 1, S.LANDING, A.LAND, None),
    ("EXPLORING", air(workers_alive=False), 0.1, S.HOLD, A.HOLD, None),
    ("EXPLORING", air(worker_restarts=OPTS.max_worker_restarts + 1), 0.1, S.RETURNING, A.FOLLOW_HOME_PATH, None),
    ("EXPLORING", air(collision_stop=True), 0.1, S.STOPPED, A.BRAKE_AND_REPLAN, None),
    ("EXPLORING", air(geofence_breach=True), 0.1, S.RETURNING, A.FOLLOW_HOME_PATH, None),
    ("EXPLORING", air(in_commanded_mode=False), 1.0, S.EXPLORING, A.FOLLOW_EXPLORATION, None),
    ("EXPLORING", air(in_commanded_mode=False), OPTS.mode_switch_grace + 0.5, S.TAKEN_OVER, A.STOP_COMMANDING,
     None),
    ("EXPLORING", air(armed=False), 0.1, S.TAKEN_OVER, A.STOP_COMMANDING, None),
    ("EXPLORING", air(armed=False, landed=True), 0.1, S.LANDED, A.NONE, None),
    ("EXPLORING", air(connected=False), 1.0, S.EXPLORING, A.FOLLOW_EXPLORATION, None),
    ("EXPLORING", air(connected=False), OPTS.link_timeout + 0.5, S.TAKEN_OVER, A.STOP_COMMANDING, None),
    ("EXPLORING", air(command=C.PAUSE), 0.1, S.HOLD, A.HOLD, True),
    ("EXPLORING", air(command=C.RESUME), 0.1, S.EXPLORING, A.FOLLOW_EXPLORATION, False),
    ("EXPLORING", air(command=C.RETURN_HOME), 0.1, S.RETURNING, A.FOLLOW_HOME_PATH, True),
    ("EXPLORING", air(command=C.LAND), 0.1, S.LANDING, A.LAND, True),
    ("EXPLORING", air(command=C.ABORT), 0.1, S.ABORT, A.STOP_COMMANDING, True),
    ("EXPLORING", air(command=C.START), 0.1, S.EXPLORING, A.FOLLOW_EXPLORATION, False),
    ("STOPPED", air(), 1.0, S.STOPPED, A.BRAKE_AND_REPLAN, None),
    ("STOPPED", NEW_PATH, 0.5, S.EXPLORING, A.FOLLOW_EXPLORATION, None),
    ("STOPPED", air(), OPTS.stopped_timeout + 1, S.HOLD, A.HOLD, None),
    ("STOPPED", air(exploration_done=True), 0.1, S.RETURNING, A.FOLLOW_HOME_PATH, None),
    ("STOPPED", air(command=C.RETURN_HOME), 0.1, S.RETURNING, A.FOLLOW_HOME_PATH, True),
    ("STOPPED", air(command=C.PAUSE), 0.1, S.HOLD, A.HOLD, True),
    ("STOPPED", air(vio_tracking=False), 1.5, S.HOLD, A.HOLD, None),
    ("STOPPED_RETURNING", NEW_PATH, 0.5, S.RETURNING, A.FOLLOW_HOME_PATH, None),
    ("STOPPED_RETURNING", air(command=C.RETURN_HOME), 0.1, S.STOPPED, A.BRAKE_AND_REPLAN, False),
    ("HOLD_PAUSED", air(), 5.0, S.HOLD, A.HOLD, None),
    ("HOLD_PAUSED", air(command=C.RESUME), 0.1, S.EXPLORING, A.FOLLOW_EXPLORATION, True),
    ("HOLD_PAUSED", air(command=C.PAUSE), 0.1, S.HOLD, A.HOLD, True),
    ("HOLD_PAUSED", air(command=C.RETURN_HOME), 0.1, S.RETURNING, A.FOLLOW_HOME_PATH, True),
    ("HOLD_PAUSED", air(command=C.LAND), 0.1, S.LANDING, A.LAND, True),
    ("HOLD_PAUSED", air(battery_remaining=0.2, home_path_length=200.0), 0.1, S.RETURNING, A.FOLLOW_HOME_PATH,
     None),
    ("HOLD_PAUSED", air(), OPTS.mission_time_limit + 1, S.RETURNING, A.FOLLOW_HOME_PATH, None),
    ("HOLD_PAUSED", air(battery_remaining=0.05), 0.1, S.LANDING, A.LAND, None),
    ("HOLD_PAUSED", air(in_commanded_mode=False), OPTS.mode_switch_grace + 0.5, S.TAKEN_OVER, A.STOP_COMMANDING,
     None),
    ("HOLD_VIO", air(), 0.1, S.EXPLORING, A.FOLLOW_EXPLORATION, None),
    ("HOLD_VIO", NO_VIO, 1.0, S.HOLD, A.HOLD, None),
    ("HOLD_VIO", NO_VIO, OPTS.vio_land_timeout, S.LANDING, A.LAND, None),
    ("HOLD_VIO", dataclasses.replace(NO_VIO, command=C.RESUME), 0.1, S.HOLD, A.HOLD, True),
    ("HOLD_VIO", dataclasses.replace(NO_VIO, exploration_done=True), 0.1, S.HOLD, A.HOLD, None),
    ("HOLD_WORKER", air(), 0.1, S.EXPLORING, A.FOLLOW_EXPLORATION, None),
    ("HOLD_WORKER", air(workers_alive=False), 5.0, S.HOLD, A.HOLD, None),
    ("HOLD_WORKER", air(workers_alive=False, worker_restarts=OPTS.max_worker_restarts + 1), 0.1, S.HOLD, A.HOLD,
     None),
    ("HOLD_WORKER", air(worker_restarts=OPTS.max_worker_restarts + 1), 0.1, S.RETURNING, A.FOLLOW_HOME_PATH, None),
    ("HOLD_STUCK", NEW_PATH, 0.5, S.EXPLORING, A.FOLLOW_EXPLORATION, None),
    ("HOLD_STUCK", air(), 5.0, S.HOLD, A.HOLD, None),
    ("HOLD_STUCK", air(command=C.RESUME), 0.1, S.EXPLORING, A.FOLLOW_EXPLORATION, True),
    ("HOLD_RETURNING", air(command=C.RESUME), 0.1, S.RETURNING, A.FOLLOW_HOME_PATH, True),
    ("HOLD_RETURNING", air(command=C.RETURN_HOME), 0.1, S.HOLD, A.HOLD, False),
    ("HOLD_RETURNING", air(), OPTS.mission_time_limit + 1, S.HOLD, A.HOLD, None),
    ("RETURNING", air(), 0.1, S.RETURNING, A.FOLLOW_HOME_PATH, None),
    ("RETURNING", air(path_goal_reached=True), 0.1, S.LANDING, A.LAND, None),
    ("RETURNING", air(exploration_done=True, geofence_breach=True), 0.1, S.RETURNING, A.FOLLOW_HOME_PATH, None),
    ("RETURNING", air(collision_stop=True), 0.1, S.STOPPED, A.BRAKE_AND_REPLAN, None),
    ("RETURNING", air(vio_tracking=False), 1.5, S.HOLD, A.HOLD, None),
    ("RETURNING", air(workers_alive=False), 0.1, S.HOLD, A.HOLD, None),
    ("RETURNING", air(battery_remaining=0.05), 0.1, S.LANDING, A.LAND, None),
    ("RETURNING", air(command=C.RETURN_HOME), 0.1, S.RETURNING, A.FOLLOW_HOME_PATH, False),
    ("RETURNING", air(command=C.PAUSE), 0.1, S.HOLD, A.HOLD, True),
    ("RETURNING", air(command=C.LAND), 0.1, S.LANDING, A.LAND, True),
    ("RETURNING", air(in_commanded_mode=False), OPTS.mode_switch_grace + 0.5, S.TAKEN_OVER, A.STOP_COMMANDING,
     None),
    ("LANDING", air(altitude=0.7), 1.0, S.LANDING, A.LAND, None),
    ("LANDING", air(landed=True, altitude=0.0), 0.1, S.LANDED, A.DISARM, None),
    ("LANDING", air(landed=True, armed=False, altitude=0.0), 0.1, S.LANDED, A.NONE, None),
    ("LANDING", air(command=C.LAND), 0.1, S.LANDING, A.LAND, False),
    ("LANDING", air(command=C.RETURN_HOME), 0.1, S.LANDING, A.LAND, False),
    ("LANDING", air(command=C.ABORT), 0.1, S.ABORT, A.STOP_COMMANDING, True),
    ("LANDING", air(vio_tracking=False), 20.0, S.LANDING, A.LAND, None),
    ("LANDING", air(in_commanded_mode=False), OPTS.mode_switch_grace + 0.5, S.TAKEN_OVER, A.STOP_COMMANDING, None),
    ("LANDED", air(landed=True, altitude=0.0), 1.0, S.LANDED, A.DISARM, None),
    ("LANDED", ground(armed=False), 1.0, S.LANDED, A.NONE, None),
    ("LANDED", ground(command=C.START), 0.1, S.LANDED, A.NONE, False),
    ("LANDED", ground(command=C.RETURN_HOME), 0.1, S.LANDED, A.NONE, False),
    ("TAKEN_OVER", air(), 1.0, S.TAKEN_OVER, A.STOP_COMMANDING, None),
    ("TAKEN_OVER", air(command=C.LAND), 0.1, S.TAKEN_OVER, A.STOP_COMMANDING, False),
    ("TAKEN_OVER", ground(command=C.START), 0.1, S.TAKEN_OVER, A.STOP_COMMANDING, False),
    ("ABORT", air(), 1.0, S.ABORT, A.STOP_COMMANDING, None),
    ("ABORT", air(command=C.RESUME), 0.1, S.ABORT, A.STOP_COMMANDING, False),
]


@pytest.mark.parametrize(("setup", "inputs", "dt", "state", "action", "accepted"), TABLE,
                         ids=[f"{c[0]}-{i}" for i, c in enumerate(TABLE)])
def test_transition_table(setup, inputs, dt, state, action, accepted):
    sm, t = drive(setup)
    assert sm.state is SETUP_STATE[setup]
    now = t + dt
    if inputs == NEW_PATH:
        inputs = air(path_stamp=now)
    out = sm.step(inputs, now)
    assert (out.state, out.action) == (state, action), out.events
    assert out.entered == (state is not SETUP_STATE[setup])
    if accepted is None:
        assert out.reply is None
    else:
        assert out.reply is not None and out.reply.accepted is accepted and out.reply.reason
    if out.entered:
        assert any(f"-> {state.name}" in e for e in out.events)


def test_every_state_is_covered_by_the_table():
    assert {c[3] for c in TABLE} == set(MissionState)
    assert {c[4] for c in TABLE} == set(Action)


def test_hold_reasons_accumulate_and_clear_one_by_one():
    sm, t = drive("HOLD_PAUSED")
    out = sm.step(air(workers_alive=False), t + 0.1)
    assert out.hold_reasons == {HoldReason.PAUSED, HoldReason.WORKER}
    out = sm.step(air(command=C.RESUME, workers_alive=False), t + 0.2)
    assert out.state is S.HOLD and out.reply.accepted and "worker" in out.reply.reason
    out = sm.step(air(), t + 0.3)
    assert out.state is S.EXPLORING and out.hold_reasons == frozenset()


def test_home_reached_needs_a_step_on_the_home_path():
    sm, t = drive("EXPLORING")
    out = sm.step(air(exploration_done=True, path_goal_reached=True), t + 0.1)
    assert out.state is S.RETURNING
    assert sm.step(air(path_goal_reached=True), t + 0.2).state is S.LANDING


def test_full_mission_with_explicit_time():
    sm = MissionStateMachine(OPTS)
    t = 0.0
    log = []
    script = [ground(command=C.START), ground(), ground(armed=True), air(altitude=0.4), air(),
              air(collision_stop=True), "path", air(), air(exploration_done=True), air(),
              air(path_goal_reached=True), air(altitude=0.5), air(landed=True, altitude=0.0),
              ground(armed=False)]
    for inputs in script:
        t += 0.5
        out = sm.step(air(path_stamp=t) if inputs == "path" else inputs, t)
        log.append(out.state)
    assert log == [S.PREFLIGHT, S.ARMING, S.TAKEOFF, S.TAKEOFF, S.EXPLORING, S.STOPPED, S.EXPLORING, S.EXPLORING,
                   S.RETURNING, S.RETURNING, S.LANDING, S.LANDING, S.LANDED, S.LANDED]


def test_invalid_and_backwards_time_is_survived():
    sm, t = drive("EXPLORING")
    out = sm.step(air(), math.nan)
    assert out.state is S.EXPLORING and any("invalid time" in e for e in out.events)
    assert sm.step(air(), t - 100.0).state is S.EXPLORING


floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1.0, 300.0))
random_inputs = st.builds(
    MissionInputs,
    vio_tracking=st.booleans(), vio_age_s=floats, connected=st.booleans(), healthy=st.booleans(),
    armed=st.booleans(), landed=st.booleans(), in_commanded_mode=st.booleans(), altitude=floats,
    position=st.tuples(floats, floats, floats), battery_remaining=floats, home_path_length=floats,
    exploration_done=st.booleans(), path_stamp=floats, path_goal_reached=st.booleans(),
    collision_stop=st.booleans(), geofence_breach=st.booleans(), workers_alive=st.booleans(),
    worker_restarts=st.integers(-5, 50), command=st.one_of(st.none(), st.sampled_from(Command)),
)
likely = st.one_of(
    random_inputs,
    st.sampled_from([ground(), ground(command=C.START), ground(armed=True), air(), air(collision_stop=True),
                     air(path_goal_reached=True), air(exploration_done=True), air(landed=True), NO_VIO]),
    st.builds(lambda c: air(command=c), st.sampled_from(Command)),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 40.0), likely), min_size=1, max_size=40))
def test_no_sequence_raises_or_commands_after_a_takeover(sequence):
    sm = MissionStateMachine(OPTS)
    t = 0.0
    final = None
    started = False
    for dt, inputs in sequence:
        t += dt
        out = sm.step(inputs, t)
        started |= inputs.command is Command.START
        if not started:
            assert out.action is A.NONE
        if out.state in (S.TAKEN_OVER, S.ABORT):
            final = final or out.state
        if final is not None:
            assert out.state is final and out.action is A.STOP_COMMANDING
        if out.action is A.ARM:
            assert out.state is S.ARMING
        if inputs.command is not None:
            assert out.reply is not None and out.reply.command is inputs.command
