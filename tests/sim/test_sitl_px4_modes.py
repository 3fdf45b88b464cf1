import math

import numpy as np
import pytest

from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.sim.dynamics import MulticopterDynamics
from monospheres_daemon.sim.options import DynamicsOptions
from monospheres_daemon.sim.px4_modes import (
    CommandResult,
    LandedState,
    Px4Commander,
    Px4Mode,
    Px4Params,
    mode_from_custom_mode,
    mode_from_px4,
    params_with,
)

DT = 0.02


class Flight:
    """The commander flying the simulated multicopter in simulated time."""

    def __init__(self, **params):
        self.params = Px4Params(**params)
        self.dyn = MulticopterDynamics(DynamicsOptions(disturbance_accel=0.0), np.zeros(3), 0.0)
        self.c = Px4Commander(self.params, boot_time=0.0, home_position=np.zeros(3))
        self.t = 0.0
        self.state = self.dyn.state
        self.modes = [self.c.mode]
        self.landed = [self.c.landed_state]

    def run(self, seconds, setpoint=None):
        for _ in range(int(round(seconds / DT))):
            if setpoint is not None:
                self.c.offboard_setpoint(setpoint, self.t)
            sp = self.c.update(self.t, self.state)
            self.state = self.dyn.step(sp, DT)
            self.t += DT
            if self.c.mode != self.modes[-1]:
                self.modes.append(self.c.mode)
            if self.c.landed_state != self.landed[-1]:
                self.landed.append(self.c.landed_state)

    def until(self, predicate, limit, setpoint=None):
        start = self.t
        while not predicate():
            assert self.t - start < limit, f"not reached in {limit} s: mode {self.c.mode}, state {self.state}"
            self.run(DT, setpoint)
        return self.t - start

    def airborne(self, altitude=2.0):
        self.run(1.1)  # estimator initialised
        assert self.c.arm(self.t, self.state) == CommandResult.ACCEPTED
        assert self.c.takeoff(self.t, self.state, altitude) == CommandResult.ACCEPTED
        self.until(lambda: self.c.mode == Px4Mode.AUTO_LOITER, 10.0)
        self.run(3.0)


@pytest.mark.parametrize("mode", list(Px4Mode))
def test_custom_mode_round_trip(mode):
    assert mode_from_custom_mode(mode.custom_mode) == mode
    assert mode_from_px4(*mode.value) == mode


def test_unknown_modes_decode_to_none():
    assert mode_from_px4(99, 0) is None
    assert mode_from_px4(4, 42) is None
    assert mode_from_px4(4, 0) == Px4Mode.AUTO_LOITER


def test_arming_needs_local_position_and_battery():
    f = Flight(estimator_init_time=1.0)
    assert f.c.arm(0.5, f.state) == CommandResult.TEMPORARILY_REJECTED
    f.c.battery(0.05, 1.5, f.state)
    assert f.c.arm(1.5, f.state) == CommandResult.DENIED
    f.c.battery(0.8, 1.5, f.state)
    assert f.c.arm(1.5, f.state) == CommandResult.ACCEPTED
    assert f.c.armed


def test_takeoff_climbs_to_altitude_then_loiters():
    f = Flight()
    f.airborne(altitude=2.0)
    assert f.state.position[2] == pytest.approx(2.0, abs=0.1)
    assert f.modes == [Px4Mode.AUTO_LOITER, Px4Mode.AUTO_TAKEOFF, Px4Mode.AUTO_LOITER]
    assert f.landed == [LandedState.ON_GROUND, LandedState.TAKEOFF, LandedState.IN_AIR]
    assert f.c.takeoff(f.t, f.state, 3.0) == CommandResult.DENIED  # already flying


def test_takeoff_defaults_to_mis_takeoff_alt():
    f = Flight(takeoff_altitude=1.5)
    f.run(1.1)
    f.c.arm(f.t, f.state)
    f.c.takeoff(f.t, f.state, None)
    f.run(6.0)
    assert f.state.position[2] == pytest.approx(1.5, abs=0.1)


def test_land_descends_and_disarms():
    f = Flight(disarm_land_delay=1.0)
    f.airborne()
    assert f.c.land(f.t, f.state) == CommandResult.ACCEPTED
    f.until(lambda: not f.c.armed, 10.0)
    assert f.state.on_ground
    assert LandedState.LANDING in f.landed and f.landed[-1] == LandedState.ON_GROUND


def test_disarm_refused_in_air_and_armed_vehicle_disarms_without_takeoff():
    f = Flight(disarm_preflight_delay=2.0)
    f.airborne()
    assert f.c.disarm(f.t, f.state) == CommandResult.DENIED
    g = Flight(disarm_preflight_delay=2.0)
    g.run(1.1)
    g.c.arm(g.t, g.state)
    g.run(1.5)
    assert g.c.armed
    g.run(1.0)
    assert not g.c.armed


def test_offboard_needs_a_setpoint_stream():
    f = Flight()
    f.airborne()
    assert f.c.set_mode(Px4Mode.OFFBOARD, f.t, f.state) == CommandResult.TEMPORARILY_REJECTED
    target = Setpoint.hold(np.array([3.0, -2.0, 2.5]), math.pi / 2)
    f.run(0.2, target)
    assert f.c.set_mode(Px4Mode.OFFBOARD, f.t, f.state) == CommandResult.ACCEPTED
    f.run(8.0, target)
    assert f.state.position == pytest.approx(target.position, abs=0.1)
    assert f.state.yaw == pytest.approx(math.pi / 2, abs=0.05)


def test_offboard_loss_holds_then_returns_and_lands_at_home():
    f = Flight(offboard_loss_timeout=1.0, failsafe_action_delay=2.0, rtl_return_altitude=3.0, disarm_land_delay=0.5)
    f.airborne()
    target = Setpoint.hold(np.array([4.0, 0.0, 2.0]), 0.0)
    f.run(0.2, target)
    f.c.set_mode(Px4Mode.OFFBOARD, f.t, f.state)
    f.run(5.0, target)
    lost = f.until(lambda: f.c.mode != Px4Mode.OFFBOARD, 5.0)
    assert f.c.mode == Px4Mode.AUTO_LOITER
    assert 0.9 <= lost <= 1.1
    assert f.c.failsafe_pending
    held = f.until(lambda: f.c.mode != Px4Mode.AUTO_LOITER, 5.0)
    assert f.c.mode == Px4Mode.AUTO_RTL
    assert 1.9 <= held <= 2.1
    f.until(lambda: not f.c.armed, 30.0)
    assert np.linalg.norm(f.state.position[:2]) < 0.5
    assert f.state.on_ground


def test_operator_mode_change_cancels_the_failsafe_action():
    f = Flight(failsafe_action_delay=1.0)
    f.airborne()
    target = Setpoint.hold(np.array([0.0, 0.0, 2.0]), 0.0)
    f.run(0.2, target)
    f.c.set_mode(Px4Mode.OFFBOARD, f.t, f.state)
    f.run(1.0, target)
    f.until(lambda: f.c.mode == Px4Mode.AUTO_LOITER, 3.0)
    assert f.c.set_mode(Px4Mode.AUTO_LOITER, f.t, f.state) == CommandResult.ACCEPTED
    f.run(3.0)
    assert f.c.mode == Px4Mode.AUTO_LOITER and not f.c.failsafe_pending


def test_manual_modes_need_rc():
    f = Flight()
    f.airborne()
    assert f.c.set_mode(Px4Mode.POSCTL, f.t, f.state) == CommandResult.TEMPORARILY_REJECTED
    g = Flight(rc_available=True)
    g.airborne()
    assert g.c.set_mode(Px4Mode.POSCTL, g.t, g.state) == CommandResult.ACCEPTED
    assert g.c.set_mode(Px4Mode.AUTO_MISSION, g.t, g.state) == CommandResult.TEMPORARILY_REJECTED


def test_rtl_climbs_before_flying_home():
    f = Flight(rtl_return_altitude=4.0)
    f.airborne(altitude=2.0)
    target = Setpoint.hold(np.array([6.0, 0.0, 2.0]), 0.0)
    f.run(0.2, target)
    f.c.set_mode(Px4Mode.OFFBOARD, f.t, f.state)
    f.run(8.0, target)
    assert f.c.return_to_launch(f.t, f.state) == CommandResult.ACCEPTED
    f.until(lambda: f.state.position[2] > 3.3, 5.0)
    assert f.state.position[0] > 5.0  # still above the offboard target: climbed first


def test_critical_battery_triggers_the_configured_action():
    f = Flight(low_battery_action="rtl")
    f.airborne()
    f.c.battery(0.06, f.t, f.state)
    assert f.c.mode == Px4Mode.AUTO_RTL
    assert any("critical" in e for e in f.c.take_events())
    f.c.battery(0.04, f.t, f.state)
    assert f.c.mode == Px4Mode.AUTO_LAND
    g = Flight()  # default: warning only
    g.airborne()
    g.c.battery(0.06, g.t, g.state)
    assert g.c.mode == Px4Mode.AUTO_LOITER


def test_unusable_offboard_setpoint_is_dropped():
    f = Flight()
    nan = np.full(3, np.nan)
    assert not f.c.offboard_setpoint(Setpoint(nan, nan, nan, math.nan), 1.0)
    assert f.c.dropped_setpoints == 1 and f.c.offboard_setpoints == 0
    assert not f.c.offboard_signal_ok(1.0)


def test_params_with_checks_name_and_range():
    p = Px4Params()
    assert params_with(p, "MIS_TAKEOFF_ALT", 4.0).takeoff_altitude == 4.0
    assert params_with(p, "MIS_TAKEOFF_ALT", -1.0) is None
    assert params_with(p, "MIS_TAKEOFF_ALT", math.nan) is None
    assert params_with(p, "NO_SUCH_PARAM", 1.0) is None
