"""The SITL vehicle over real MAVLink on loopback, stepped by the test (no real-time loop)."""

import math
import os
import socket

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

from monospheres_daemon.sim.options import SimOptions
from monospheres_daemon.sim.px4_modes import CommandResult, Px4Mode, Px4Params
from monospheres_daemon.sim.sitl_vehicle import SitlLinks, SitlVehicle

mav = mavutil.mavlink


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def udpout(port: int):
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    conn.port.bind(("127.0.0.1", 0))
    return conn


class Bench:
    """A SITL vehicle plus a companion peer (autopilot link), an operator peer (control link) and a truth listener."""

    def __init__(self, **params):
        self.links = SitlLinks(free_udp_port(), free_udp_port(), free_udp_port())
        self.companion = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{self.links.autopilot_port}", source_system=1, source_component=196
        )
        self.truth = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.links.truth_port}")
        self.operator = udpout(self.links.control_port)
        p = {"estimator_init_time": 0.0, **params}
        self.sitl = SitlVehicle(SimOptions(), Px4Params(**p), np.array([1.0, 2.0, 5.0]), 0.0, links=self.links)
        self.inbox = {self.companion: [], self.truth: [], self.operator: []}
        self.sitl.open()
        self.tick(5)
        assert self.take(self.companion, "HEARTBEAT")  # the companion has learnt the SITL's address
        self.operator.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self.tick(2)

    def tick(self, n=1):
        """Step the SITL; every peer reads what arrived (so no socket buffer overflows)."""
        for _ in range(n):
            self.sitl.tick()
            for peer, box in self.inbox.items():
                while (m := peer.recv_msg()) is not None:
                    box.append(m)

    def take(self, peer, kind):
        """The messages of ``kind`` that ``peer`` received since the last take."""
        box = self.inbox[peer]
        found = [m for m in box if m.get_type() == kind]
        box[:] = [m for m in box if m.get_type() != kind]
        return found

    def close(self):
        self.sitl.close()
        for c in (self.companion, self.truth, self.operator):
            c.close()

    def command(self, cmd, *params, peer=None, target=1, steps=20):
        peer = peer or self.companion
        p = list(params) + [0.0] * (7 - len(params))
        self.take(peer, "COMMAND_ACK")
        peer.mav.command_long_send(target, 1, cmd, 0, *p)
        for _ in range(steps):
            self.tick()
            acks = self.take(peer, "COMMAND_ACK")
            if acks:
                assert [a.command for a in acks] == [cmd]
                return acks[0].result
        return None

    def latest(self, peer, kind, steps=30):
        self.take(peer, kind)
        self.tick(steps)
        found = self.take(peer, kind)
        assert found, f"no {kind}"
        return found[-1]

    def set_mode(self, mode: Px4Mode, peer=None, steps=20):
        main, sub = mode.value
        return self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub, peer=peer,
                            steps=steps)

    def airborne(self):
        assert self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == CommandResult.ACCEPTED
        assert self.command(mav.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == CommandResult.ACCEPTED
        for _ in range(1000):
            self.tick()
            if self.sitl.commander.mode == Px4Mode.AUTO_LOITER:
                break
        self.tick(200)
        assert self.sitl.state.position[2] > 2.0


@pytest.fixture
def bench():
    b = Bench()
    yield b
    b.close()


def test_heartbeat_and_sys_status_look_like_px4(bench):
    hb = bench.latest(bench.companion, "HEARTBEAT", steps=110)
    assert hb.autopilot == mav.MAV_AUTOPILOT_PX4 and hb.type == mav.MAV_TYPE_QUADROTOR
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == Px4Mode.AUTO_LOITER.custom_mode
    st = bench.latest(bench.companion, "SYS_STATUS")
    needed = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
              | mav.MAV_SYS_STATUS_SENSOR_VISION_POSITION)
    for mask in (st.onboard_control_sensors_present, st.onboard_control_sensors_enabled,
                 st.onboard_control_sensors_health):
        assert mask & needed == needed
    pos = bench.latest(bench.companion, "LOCAL_POSITION_NED")
    assert (pos.x, pos.y, pos.z) == pytest.approx((2.0, 1.0, 0.0), abs=0.01)  # ENU (1, 2) on the ground


def test_every_command_gets_an_ack(bench):
    assert bench.command(mav.MAV_CMD_DO_SET_SERVO, 1, 1500) == CommandResult.UNSUPPORTED
    assert bench.command(31999, 1, 2, 3) == CommandResult.UNSUPPORTED
    assert bench.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99, 0) == CommandResult.DENIED
    assert bench.command(mav.MAV_CMD_DO_SET_MODE, 0, 4, 3) == CommandResult.UNSUPPORTED  # no custom-mode flag
    assert bench.command(mav.MAV_CMD_DO_SET_MODE, math.nan, math.nan, 0) == CommandResult.DENIED
    assert bench.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.5) == CommandResult.DENIED
    assert bench.command(mav.MAV_CMD_BATTERY_RESET, 0, 10) == CommandResult.UNSUPPORTED  # only on the control link
    assert bench.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == CommandResult.DENIED
    assert bench.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=42) is None  # not for this system
    assert bench.sitl.stats.commands_unsupported == 4
    assert not bench.sitl.commander.armed


def test_malformed_datagrams_are_counted_and_ignored(bench):
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    raw.sendto(b"\xfd\x09\x00\x00\x00\x01\x01\x00\x00\x00garbage-with-bad-crc", ("127.0.0.1", bench.links.control_port))
    raw.sendto(bytes(range(256)), ("127.0.0.1", bench.links.control_port))
    raw.close()
    bench.tick(3)
    assert bench.sitl.stats.bad_data >= 1
    assert bench.set_mode(Px4Mode.AUTO_LOITER, peer=bench.operator) == CommandResult.ACCEPTED


def test_requested_messages_and_parameters(bench):
    bench.take(bench.companion, "HOME_POSITION")
    assert bench.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION) == CommandResult.ACCEPTED
    home = bench.take(bench.companion, "HOME_POSITION")[-1]
    assert (home.x, home.y, home.z) == pytest.approx((2.0, 1.0, 0.0), abs=0.01)
    assert bench.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == CommandResult.ACCEPTED
    version = bench.take(bench.companion, "AUTOPILOT_VERSION")[-1]
    assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert bench.command(mav.MAV_CMD_REQUEST_MESSAGE, 12345) == CommandResult.UNSUPPORTED
    bench.companion.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 4.0, mav.MAV_PARAM_TYPE_REAL32)
    value = bench.latest(bench.companion, "PARAM_VALUE", steps=3)
    assert value.param_id == "MIS_TAKEOFF_ALT" and value.param_value == pytest.approx(4.0)
    assert bench.sitl.commander.params.takeoff_altitude == pytest.approx(4.0)
    bench.companion.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", -3.0, mav.MAV_PARAM_TYPE_REAL32)
    assert bench.latest(bench.companion, "PARAM_VALUE", steps=3).param_value == pytest.approx(4.0)  # refused


def test_battery_injection_on_the_control_link(bench):
    assert bench.command(mav.MAV_CMD_BATTERY_RESET, 0, 12, peer=bench.operator) == CommandResult.ACCEPTED
    assert bench.command(mav.MAV_CMD_BATTERY_RESET, 0, 140, peer=bench.operator) == CommandResult.DENIED
    status = bench.latest(bench.companion, "BATTERY_STATUS", steps=110)
    assert status.battery_remaining == 12
    cells = [v for v in status.voltages if v != 65535]
    assert len(cells) == SimOptions().battery.cells and all(3000 < v < 4300 for v in cells)


def test_offboard_velocity_east_moves_east_and_the_truth_link_shows_it(bench):
    bench.airborne()
    start = bench.sitl.state.position.copy()
    assert bench.set_mode(Px4Mode.OFFBOARD) == CommandResult.TEMPORARILY_REJECTED  # no setpoints yet
    velocity_only = 0b110111000111  # ignore position, acceleration, yaw
    for i in range(300):
        bench.companion.mav.set_position_target_local_ned_send(
            0, 1, 1, mav.MAV_FRAME_LOCAL_NED, velocity_only, 0, 0, 0, 0.0, 1.0, 0.0, 0, 0, 0, 0, 0
        )
        bench.tick()
        if i == 5:
            assert bench.set_mode(Px4Mode.OFFBOARD, steps=1) == CommandResult.ACCEPTED
    moved = bench.sitl.state.position - start
    assert moved[0] > 1.5 and abs(moved[1]) < 0.2 and abs(moved[2]) < 0.2  # ENU x is east
    truth = bench.latest(bench.truth, "LOCAL_POSITION_NED", steps=2)
    assert truth.y == pytest.approx(bench.sitl.state.position[0], abs=0.05)  # NED y is east
    assert truth.vy > 0.5
    q = bench.latest(bench.truth, "ATTITUDE_QUATERNION", steps=2)
    assert (q.q1, q.q4) == pytest.approx((math.sqrt(0.5), math.sqrt(0.5)), abs=0.05)  # facing east: NED yaw +90 deg


def test_setpoints_in_other_frames_or_not_finite_are_dropped(bench):
    bench.companion.mav.set_position_target_local_ned_send(
        0, 1, 1, mav.MAV_FRAME_BODY_OFFSET_NED, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
    )
    bench.companion.mav.set_position_target_local_ned_send(
        0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0, math.nan, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
    )
    bench.tick(3)
    assert bench.sitl.stats.setpoints == 2 and bench.sitl.stats.setpoints_dropped == 2
    assert not bench.sitl.commander.offboard_signal_ok(bench.sitl.time)


def test_operator_mode_change_is_reported_in_the_heartbeat(bench):
    bench.airborne()
    assert bench.command(mav.MAV_CMD_NAV_LAND, peer=bench.operator) == CommandResult.ACCEPTED
    assert bench.latest(bench.companion, "HEARTBEAT", steps=110).custom_mode == Px4Mode.AUTO_LAND.custom_mode
    ext = bench.latest(bench.companion, "EXTENDED_SYS_STATE")
    assert ext.landed_state == mav.MAV_LANDED_STATE_LANDING


def test_odometry_input_is_counted(bench):
    for _ in range(3):
        bench.companion.mav.odometry_send(0, mav.MAV_FRAME_LOCAL_FRD, mav.MAV_FRAME_BODY_FRD, 0, 0, 0,
                                          [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, [math.nan] * 21, [math.nan] * 21)
    bench.tick(2)
    assert bench.sitl.stats.odometry == 3
