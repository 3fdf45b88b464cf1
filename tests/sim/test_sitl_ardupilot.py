"""The ArduCopter flavour of the SITL vehicle: the pure commander in simulated time, the MAVLink shell stepped by
the test over loopback, and the ``--autopilot ardupilot`` process entry."""

import math
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

from monospheres_daemon.commands.sitl import parse_params
from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.options import ConfigError
from monospheres_daemon.sim.ardupilot_modes import (
    ArduCopterCommander,
    ArduCopterParams,
    CopterMode,
    GlobalOrigin,
    arducopter_params_with,
)
from monospheres_daemon.sim.ardupilot_sitl_vehicle import ArduPilotSitlVehicle
from monospheres_daemon.sim.dynamics import MulticopterDynamics
from monospheres_daemon.sim.options import DynamicsOptions, SimOptions
from monospheres_daemon.sim.px4_modes import CommandResult, LandedState
from monospheres_daemon.sim.sitl_vehicle import SitlLinks

mav = mavutil.mavlink
ROOT = Path(__file__).resolve().parents[2]
DT = 0.02
ORIGIN = GlobalOrigin(47.397742, 8.545594, 488.0)


class Flight:
    """The ArduCopter commander flying the simulated multicopter in simulated time."""

    def __init__(self, **params):
        self.dyn = MulticopterDynamics(DynamicsOptions(disturbance_accel=0.0), np.zeros(3), 0.0)
        self.c = ArduCopterCommander(ArduCopterParams(**params), boot_time=0.0)
        self.t = 0.0
        self.state = self.dyn.state
        self.landed = [self.c.landed_state]

    def run(self, seconds, target=None):
        for _ in range(int(round(seconds / DT))):
            if target is not None:
                self.c.guided_target(target, self.t)
            sp = self.c.update(self.t, self.state)
            self.state = self.dyn.step(sp, DT)
            self.t += DT
            if self.landed[-1] != self.c.landed_state:
                self.landed.append(self.c.landed_state)

    def ready(self):
        """Estimator up, origin set, GUIDED."""
        self.run(1.1)
        assert self.c.set_origin(ORIGIN)
        assert self.c.set_mode(CopterMode.GUIDED, self.t, self.state) == CommandResult.ACCEPTED

    def airborne(self, altitude=2.0):
        self.ready()
        assert self.c.arm(self.t, self.state) == CommandResult.ACCEPTED
        assert self.c.takeoff(self.t, self.state, altitude) == CommandResult.ACCEPTED
        for _ in range(500):
            self.run(DT)
            if not self.c.taking_off:
                break
        assert self.state.position[2] == pytest.approx(altitude, abs=0.25)


def test_boots_in_stabilize_and_arms_only_with_position_origin_and_guided():
    f = Flight()
    c = f.c
    assert c.mode == CopterMode.STABILIZE and not c.armed and not c.home_set
    assert c.arm(f.t, f.state) == CommandResult.FAILED  # estimator not up
    assert c.set_mode(CopterMode.GUIDED, f.t, f.state) == CommandResult.FAILED  # no position yet
    f.run(1.1)
    assert c.arm(f.t, f.state) == CommandResult.FAILED  # STABILIZE without RC
    assert c.set_mode(CopterMode.ALT_HOLD, f.t, f.state) == CommandResult.FAILED  # manual mode without RC
    assert c.set_mode(CopterMode.AUTO, f.t, f.state) == CommandResult.FAILED  # no mission
    assert c.set_mode(CopterMode.RTL, f.t, f.state) == CommandResult.FAILED  # no home
    assert c.set_mode(CopterMode.GUIDED, f.t, f.state) == CommandResult.ACCEPTED  # a relative position will do
    assert c.arm(f.t, f.state) == CommandResult.FAILED  # but arming needs the EKF origin
    assert any("origin" in e for e in c.take_events())
    assert c.set_origin(ORIGIN)
    f.run(0.1)
    assert c.home_set and c.home_position == pytest.approx(np.zeros(3), abs=1e-6)  # home from the EKF
    assert c.arm(f.t, f.state) == CommandResult.ACCEPTED and c.armed
    assert c.set_mode(CopterMode.LAND, f.t, f.state) == CommandResult.ACCEPTED
    assert c.disarm(f.t, f.state) == CommandResult.ACCEPTED
    assert c.arm(f.t, f.state) == CommandResult.FAILED  # LAND is not armable


def test_rc_allows_manual_modes():
    f = Flight(rc_available=True)
    f.run(1.1)
    assert f.c.arm(f.t, f.state) == CommandResult.ACCEPTED  # STABILIZE with RC, no origin needed
    assert not f.c.home_set


def test_origin_is_taken_once_and_home_needs_it():
    f = Flight()
    f.run(1.1)
    assert f.c.set_home(None, f.state) == CommandResult.FAILED
    assert not f.c.set_origin(GlobalOrigin(95.0, 0.0, 0.0))
    assert f.c.set_origin(ORIGIN)
    assert not f.c.set_origin(GlobalOrigin(40.0, 8.0, 100.0))  # the EKF keeps its origin
    assert f.c.origin == ORIGIN
    p = ORIGIN.to_enu(ORIGIN.latitude + 1e-5, ORIGIN.longitude, ORIGIN.altitude + 2.0)
    assert p == pytest.approx([0.0, 1.113, 2.0], abs=0.01)  # 1e-5 deg of latitude is about 1.11 m north
    assert ORIGIN.to_global(p) == pytest.approx((ORIGIN.latitude + 1e-5, ORIGIN.longitude, ORIGIN.altitude + 2.0))
    assert f.c.set_home(p, f.state) == CommandResult.ACCEPTED and f.c.home_position == pytest.approx(p)
    assert f.c.set_home([math.nan] * 3, f.state) == CommandResult.DENIED


def test_takeoff_only_armed_landed_and_in_guided_then_holds_in_guided():
    f = Flight(takeoff_speed=2.0)
    f.ready()
    assert f.c.takeoff(f.t, f.state, 2.0) == CommandResult.FAILED  # not armed
    assert f.c.arm(f.t, f.state) == CommandResult.ACCEPTED
    assert f.c.takeoff(f.t, f.state, math.nan) == CommandResult.FAILED
    assert f.c.takeoff(f.t, f.state, 2.0) == CommandResult.ACCEPTED
    for _ in range(500):
        f.run(DT)
        if not f.c.taking_off:
            break
    assert f.c.mode == CopterMode.GUIDED and f.landed == [LandedState.ON_GROUND, LandedState.TAKEOFF,
                                                          LandedState.IN_AIR]
    assert f.state.position[2] == pytest.approx(2.0, abs=0.2)
    assert f.c.takeoff(f.t, f.state, 3.0) == CommandResult.FAILED  # flying
    f.run(3.0)
    assert f.state.position == pytest.approx([0.0, 0.0, 2.0], abs=0.1)  # holds


def test_guided_velocity_targets_time_out_after_three_seconds_and_the_vehicle_stops():
    f = Flight()
    f.airborne()
    c = f.c
    move = Setpoint([np.nan] * 3, [1.0, 0.0, 0.0], [np.nan] * 3, 0.0)  # velocity only: 1 m/s east
    assert c.guided_target(move, f.t)
    sent = f.t
    f.run(2.9)
    assert c.guided_timeouts == 0 and f.state.velocity[0] == pytest.approx(1.0, abs=0.15)
    f.run(0.2)
    assert c.guided_timeouts == 1 and f.t - sent > 3.0
    f.run(4.0)
    stopped = f.state.position.copy()
    f.run(2.0)
    assert np.linalg.norm(f.state.velocity) < 0.05 and f.state.position == pytest.approx(stopped, abs=0.1)
    assert c.mode == CopterMode.GUIDED  # ArduCopter stays in GUIDED
    assert 2.0 < stopped[0] < 4.0  # it flew east for about 3 s, then stopped


def test_guided_position_targets_do_not_time_out_and_other_modes_ignore_targets():
    f = Flight()
    f.airborne()
    goal = Setpoint([2.0, 1.0, 2.5], [np.nan] * 3, [np.nan] * 3, 0.0)  # position only
    assert f.c.guided_target(goal, f.t)
    f.run(8.0)
    assert f.c.guided_timeouts == 0 and f.state.position == pytest.approx([2.0, 1.0, 2.5], abs=0.1)
    assert not f.c.guided_target(Setpoint([np.nan] * 3, [np.nan] * 3, [np.nan] * 3, 0.0), f.t)  # nothing given
    assert f.c.set_mode(CopterMode.BRAKE, f.t, f.state) == CommandResult.ACCEPTED  # a pilot brakes
    ignored = f.c.ignored_targets
    f.run(2.0, target=Setpoint.hold([5.0, 1.0, 2.5], 0.0))
    assert f.c.ignored_targets == ignored + 100
    assert f.state.position == pytest.approx([2.0, 1.0, 2.5], abs=0.1)  # BRAKE holds


def test_targets_do_not_lift_a_landed_vehicle():
    f = Flight()
    f.ready()
    assert f.c.arm(f.t, f.state) == CommandResult.ACCEPTED
    f.run(2.0, target=Setpoint.hold([0.0, 0.0, 3.0], 0.0))
    assert f.state.on_ground  # ArduCopter needs NAV_TAKEOFF
    f.run(8.5)
    assert not f.c.armed  # DISARM_DELAY (10 s) resting armed on the ground


def test_land_disarms_on_touchdown_and_rtl_flies_home():
    f = Flight(rtl_altitude=3.0, land_speed=1.0)
    f.airborne()
    assert f.c.guided_target(Setpoint.hold([4.0, 0.0, 2.0], 0.0), f.t)
    f.run(4.0)
    assert f.c.set_mode(CopterMode.RTL, f.t, f.state) == CommandResult.ACCEPTED
    top = 0.0
    for _ in range(1000):
        f.run(0.1)
        top = max(top, f.state.position[2])
        if not f.c.armed:
            break
    assert not f.c.armed and f.state.on_ground
    assert top == pytest.approx(3.0, abs=0.3)  # RTL_ALT above home
    assert f.state.position[:2] == pytest.approx([0.0, 0.0], abs=0.3)
    assert LandedState.LANDING in f.landed


def test_battery_and_ekf_failsafes_change_the_mode():
    f = Flight(battery_low_action="rtl", battery_critical_action="land")
    f.airborne()
    f.c.battery(0.5, f.t, f.state)
    assert f.c.mode == CopterMode.GUIDED
    f.c.battery(0.15, f.t, f.state)
    assert f.c.mode == CopterMode.RTL
    f.c.battery(0.05, f.t, f.state)
    assert f.c.mode == CopterMode.LAND
    assert "Battery 1 is critical" in f.c.take_events()

    g = Flight(vision_required=True)
    g.run(1.1)
    assert not g.c.local_position_valid(g.t)  # no vision yet
    g.c.vision(g.t)
    assert g.c.local_position_valid(g.t) and g.c.set_origin(ORIGIN)
    assert g.c.set_mode(CopterMode.GUIDED, g.t, g.state) == CommandResult.ACCEPTED
    assert g.c.arm(g.t, g.state) == CommandResult.ACCEPTED
    assert g.c.takeoff(g.t, g.state, 2.0) == CommandResult.ACCEPTED
    for _ in range(100):
        g.c.vision(g.t)
        g.run(0.02)
    assert g.c.mode == CopterMode.GUIDED and not g.state.on_ground
    g.run(1.0)  # vision stops
    assert g.c.mode == CopterMode.LAND and g.c.vision_messages == 101


def test_parameters_by_arducopter_name_and_unit():
    p = arducopter_params_with(ArduCopterParams(), "WPNAV_SPEED_UP", 150.0)  # cm/s
    assert p is not None and p.takeoff_speed == pytest.approx(1.5)
    assert arducopter_params_with(ArduCopterParams(), "GUID_TIMEOUT", -1.0) is None
    assert arducopter_params_with(ArduCopterParams(), "NO_SUCH", 1.0) is None
    q = parse_params(["RTL_ALT=500", "initial_mode=LOITER", "rc_available=true"], "ardupilot")
    assert isinstance(q, ArduCopterParams) and q.rtl_altitude == pytest.approx(5.0) and q.initial_mode == "LOITER"
    assert q.rc_available
    with pytest.raises(ConfigError, match="GUID_TIMEOUT"):
        parse_params(["COM_OF_LOSS_T=1"], "ardupilot")  # a PX4 name


# --- the MAVLink shell, stepped by the test -------------------------------------------------------------------------


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Bench:
    """The ArduCopter SITL vehicle plus a companion peer (autopilot link) and an operator peer (control link)."""

    def __init__(self, **params):
        self.links = SitlLinks(free_udp_port(), free_udp_port(), free_udp_port())
        self.companion = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.links.autopilot_port}",
                                                    source_system=1, source_component=191)
        self.truth = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.links.truth_port}")
        self.operator = mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.links.control_port}", source_system=255)
        self.operator.port.bind(("127.0.0.1", 0))
        p = {"estimator_init_time": 0.0, **params}
        self.sitl = ArduPilotSitlVehicle(SimOptions(), ArduCopterParams(**p), np.array([1.0, 2.0, 0.0]), 0.0,
                                         links=self.links)
        self.inbox = {self.companion: [], self.truth: [], self.operator: []}
        self.sitl.open()
        self.tick(5)
        self.operator.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self.tick(2)

    def tick(self, n=1):
        for _ in range(n):
            self.sitl.tick()
            for peer, box in self.inbox.items():
                while (m := peer.recv_msg()) is not None:
                    box.append(m)

    def take(self, peer, kind):
        box = self.inbox[peer]
        found = [m for m in box if m.get_type() == kind]
        box[:] = [m for m in box if m.get_type() != kind]
        return found

    def latest(self, peer, kind, steps=30):
        self.take(peer, kind)
        self.tick(steps)
        found = self.take(peer, kind)
        return found[-1] if found else None

    def command(self, cmd, *params, peer=None):
        peer = peer or self.companion
        p = list(params) + [0.0] * (7 - len(params))
        self.take(peer, "COMMAND_ACK")
        peer.mav.command_long_send(1, 1, cmd, 0, *p)
        self.tick(3)
        acks = self.take(peer, "COMMAND_ACK")
        assert [a.command for a in acks] == [cmd]
        return acks[0].result

    def set_origin(self):
        self.companion.mav.set_gps_global_origin_send(1, int(ORIGIN.latitude * 1e7), int(ORIGIN.longitude * 1e7),
                                                      int(ORIGIN.altitude * 1000), 0)
        self.tick(3)

    def close(self):
        self.sitl.close()
        for c in self.inbox:
            c.close()


@pytest.fixture
def bench():
    b = Bench()
    yield b
    b.close()


def test_shell_speaks_arducopter(bench):
    hb = bench.latest(bench.companion, "HEARTBEAT", steps=110)
    assert hb.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == mav.MAV_TYPE_QUADROTOR
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.custom_mode == mav.COPTER_MODE_STABILIZE
    ekf = bench.latest(bench.companion, "EKF_STATUS_REPORT", steps=60)
    assert ekf.flags & mav.EKF_POS_HORIZ_REL and not ekf.flags & mav.EKF_POS_HORIZ_ABS  # no origin yet
    assert bench.latest(bench.companion, "GLOBAL_POSITION_INT", steps=30) is None
    assert bench.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION) == mav.MAV_RESULT_FAILED
    pos = bench.latest(bench.companion, "LOCAL_POSITION_NED")
    assert (pos.x, pos.y, pos.z) == pytest.approx((2.0, 1.0, 0.0), abs=0.01)  # ENU (1, 2)

    bench.set_origin()
    origin = bench.take(bench.companion, "GPS_GLOBAL_ORIGIN")
    assert origin and origin[-1].latitude == int(ORIGIN.latitude * 1e7)
    ekf = bench.latest(bench.companion, "EKF_STATUS_REPORT", steps=60)
    assert ekf.flags & mav.EKF_POS_HORIZ_ABS
    home = bench.latest(bench.companion, "HOME_POSITION", steps=210)
    assert (home.x, home.y, home.z) == pytest.approx((2.0, 1.0, 0.0), abs=0.01)
    gp = bench.latest(bench.companion, "GLOBAL_POSITION_INT")
    assert gp.lat / 1e7 == pytest.approx(ORIGIN.to_global(np.array([1.0, 2.0, 0.0]))[0], abs=1e-7)

    assert bench.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99) == mav.MAV_RESULT_FAILED
    assert bench.command(mav.MAV_CMD_DO_SET_MODE, 0, 4) == mav.MAV_RESULT_UNSUPPORTED
    assert bench.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, math.nan) == \
        mav.MAV_RESULT_DENIED
    assert bench.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0) == mav.MAV_RESULT_FAILED  # not armed
    assert bench.command(mav.MAV_CMD_DO_SET_SERVO, 1, 1500) == mav.MAV_RESULT_UNSUPPORTED
    bench.operator.mav.set_mode_send(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mav.COPTER_MODE_GUIDED)  # a GCS
    bench.tick(3)
    assert bench.sitl.commander.mode == CopterMode.GUIDED
    assert bench.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert bench.latest(bench.companion, "HEARTBEAT", steps=110).base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert bench.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.5) == mav.MAV_RESULT_ACCEPTED
    states = set()
    for _ in range(300):
        bench.tick()
        states.update(m.landed_state for m in bench.take(bench.companion, "EXTENDED_SYS_STATE"))
    assert mav.MAV_LANDED_STATE_TAKEOFF in states and bench.sitl.state.position[2] == pytest.approx(1.5, abs=0.2)


def test_shell_set_home_and_position_targets(bench):
    bench.set_origin()
    bench.sitl.commander.set_mode(CopterMode.GUIDED, bench.sitl.time, bench.sitl.state)
    lat, lon, alt = ORIGIN.to_global(np.array([3.0, 4.0, 0.0]))
    bench.companion.mav.command_int_send(1, 1, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 0,
                                         int(round(lat * 1e7)), int(round(lon * 1e7)), alt)
    bench.tick(3)
    assert bench.take(bench.companion, "COMMAND_ACK")[-1].result == mav.MAV_RESULT_ACCEPTED
    assert bench.sitl.commander.home_position == pytest.approx([3.0, 4.0, 0.0], abs=0.02)
    assert bench.command(mav.MAV_CMD_DO_SET_HOME, 1) == mav.MAV_RESULT_ACCEPTED  # here
    assert bench.sitl.commander.home_position == pytest.approx([1.0, 2.0, 0.0], abs=0.02)

    c, stats = bench.sitl.commander, bench.sitl.stats
    send = bench.companion.mav.set_position_target_local_ned_send
    frame = mav.MAV_FRAME_LOCAL_NED
    send(0, 1, 1, frame, 0, 1, 2, -3, 0, 0, 0, 0, 0, 0, 0.5, 0)  # all given
    send(0, 1, 1, frame, 0b111111000, 1, 2, -3, 0, 0, 0, 0, 0, 0, 0.5, 0)  # position only
    send(0, 1, 1, frame, 0b111000111, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0)  # velocity only
    send(0, 1, 1, frame, 0b111111100, 1, 2, -3, 0, 0, 0, 0, 0, 0, 0, 0)  # partial position axes: dropped
    send(0, 1, 1, mav.MAV_FRAME_BODY_OFFSET_NED, 0, 1, 2, -3, 0, 0, 0, 0, 0, 0, 0, 0)  # other frame: dropped
    send(0, 1, 1, frame, 0, math.nan, 2, -3, 0, 0, 0, 0, 0, 0, 0, 0)  # non-finite: dropped
    bench.tick(3)
    assert stats.setpoints == 6 and stats.setpoints_dropped == 3 and c.guided_targets == 3
    c.set_mode(CopterMode.LOITER, bench.sitl.time, bench.sitl.state)
    send(0, 1, 1, frame, 0, 1, 2, -3, 0, 0, 0, 0, 0, 0, 0.5, 0)  # not GUIDED: ignored
    bench.tick(3)
    assert c.guided_targets == 3 and c.ignored_targets == 1 and stats.setpoints_dropped == 4


def test_shell_counts_vision_and_malformed_data_and_answers_parameters(bench):
    bench.companion.mav.vision_position_estimate_send(0, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0)
    bench.companion.mav.odometry_send(0, mav.MAV_FRAME_LOCAL_FRD, mav.MAV_FRAME_BODY_FRD, 0, 0, 0, [1, 0, 0, 0],
                                      0, 0, 0, 0, 0, 0, [math.nan] * 21, [math.nan] * 21)
    bench.companion.write(b"\xfd\x05garbage-that-is-not-mavlink")
    bench.tick(3)
    assert bench.sitl.stats.odometry == 2 and bench.sitl.commander.vision_messages == 2
    assert bench.sitl.stats.bad_data >= 1
    bench.companion.mav.param_set_send(1, 1, b"GUID_TIMEOUT", 2.0, mav.MAV_PARAM_TYPE_REAL32)
    bench.tick(3)
    assert bench.sitl.commander.params.guided_timeout == 2.0
    assert [m.param_id for m in bench.take(bench.companion, "PARAM_VALUE")] == ["GUID_TIMEOUT"]
    bench.companion.mav.param_request_read_send(1, 1, b"RTL_ALT", -1)
    bench.tick(3)
    value = bench.take(bench.companion, "PARAM_VALUE")[-1]
    assert value.param_id == "RTL_ALT" and value.param_value == pytest.approx(1000.0)  # cm
    bench.companion.mav.param_request_list_send(1, 1)
    bench.tick(3)
    assert len(bench.take(bench.companion, "PARAM_VALUE")) == 6


def test_process_entry_speaks_arducopter_and_stops_on_sigterm():
    port = free_udp_port()
    companion = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    proc = subprocess.Popen(
        [sys.executable, "-m", "monospheres_daemon.sim.sitl_vehicle", "--autopilot", "ardupilot", "--port", str(port),
         "--control-port", "0", "--truth-port", "0", "--param", "GUID_TIMEOUT=2"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        hb = companion.recv_match(type="HEARTBEAT", blocking=True, timeout=10.0)
        assert hb is not None and hb.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert hb.custom_mode == mav.COPTER_MODE_STABILIZE
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10.0)
        assert proc.returncode == 0, out
        assert "stopped" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        companion.close()
