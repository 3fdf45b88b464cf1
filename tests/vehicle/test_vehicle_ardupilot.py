"""The ArduPilot backend (pymavlink) against the SITL vehicle in ArduPilot flavour, over MAVLink on loopback."""

import asyncio
import math
import os
import socket
import threading
import time

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.geometry import RigidTransform
from monospheres_daemon.sim.ardupilot_modes import ArduCopterParams, CopterMode
from monospheres_daemon.sim.ardupilot_sitl_vehicle import ArduPilotSitlVehicle
from monospheres_daemon.sim.options import SimOptions
from monospheres_daemon.sim.sitl_vehicle import SitlLinks
from monospheres_daemon.vehicle.ardupilot import ArduPilotVehicle, pymavlink_address
from monospheres_daemon.vehicle.interface import Vehicle, VehicleCommandError, VehicleConnectionError, wait_for
from monospheres_daemon.vehicle.options import ArduPilotOptions, VehicleOptions
from monospheres_daemon.vehicle.telemetry import FlightMode, LandedState
from monospheres_daemon.vio import Odometry

pytestmark = pytest.mark.integration
mav = mavutil.mavlink
START = np.array([5.0, -3.0, 0.0])


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class RunningSitl:
    """The ArduCopter SITL vehicle in real time in a thread, an operator on its control port, a truth listener."""

    def __init__(self, **params):
        self.links = SitlLinks(free_udp_port(), free_udp_port(), free_udp_port())
        self.truth = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.links.truth_port}")
        p = {"land_speed": 1.0, "land_disarm_delay": 0.3, **params}
        self.sitl = ArduPilotSitlVehicle(SimOptions(), ArduCopterParams(**p), START, 0.0, links=self.links)
        self.sitl.open()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.sitl.run, args=(self.stop,), daemon=True)
        self.thread.start()
        self.operator = mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.links.control_port}", source_system=255)
        self.operator.port.bind(("127.0.0.1", 0))

    def operator_command(self, cmd, *params):
        p = list(params) + [0.0] * (7 - len(params))
        self.operator.mav.command_long_send(1, 1, cmd, 0, *p)
        ack = self.operator.recv_match(type="COMMAND_ACK", blocking=True, timeout=5.0)
        assert ack is not None and ack.command == cmd
        return ack.result

    def true_position_enu(self):
        """The latest true position from the truth link (its NED converted here, independently of the backend)."""
        while self.truth.recv_match(blocking=False) is not None:  # drop what queued up (the socket buffer fills)
            pass
        last = self.truth.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=2.0)
        assert last is not None
        return np.array([last.y, last.x, -last.z])

    def close(self):
        self.stop.set()
        self.thread.join(timeout=5.0)
        self.sitl.close()
        self.operator.close()
        self.truth.close()


@pytest.fixture
def sitl():
    s = RunningSitl()
    yield s
    s.close()


def options(s: RunningSitl, origin: bool = True, **kw) -> VehicleOptions:
    return VehicleOptions(backend="ardupilot", connection_url=f"udpin://127.0.0.1:{s.links.autopilot_port}",
                          ardupilot=ArduPilotOptions(set_ekf_origin=origin), **kw)


async def airborne(v: ArduPilotVehicle, altitude: float = 2.0):
    await v.connect()
    await v.wait_ready(10.0)
    await v.arm()
    await v.takeoff(altitude)
    return await wait_for(v, lambda t: t.landed_state == LandedState.IN_AIR and t.position[2] > altitude - 0.25,
                          10.0, "takeoff")


def test_guided_flight_through_the_vehicle_interface(sitl):
    async def fly():
        v = ArduPilotVehicle(options(sitl))
        assert isinstance(v, Vehicle)
        try:
            await v.connect()
            assert v.ekf_origin == pytest.approx(ArduPilotOptions().ekf_origin, abs=1e-6)
            assert sitl.sitl.commander.origin is not None
            t = await v.wait_ready(10.0)
            assert t.flight_mode == FlightMode.STABILIZED and not t.armed  # ArduCopter boots in STABILIZE
            await v.arm()  # switches to GUIDED first
            t = await wait_for(v, lambda t: t.armed and t.flight_mode == FlightMode.GUIDED, 3.0, "armed in GUIDED")
            await v.takeoff(2.0)
            t = await wait_for(v, lambda t: t.landed_state == LandedState.IN_AIR and t.position[2] > 1.75, 10.0,
                               "takeoff")
            assert t.flight_mode == FlightMode.GUIDED  # ArduCopter takes off and then holds in GUIDED
            assert t.home_position == pytest.approx(START, abs=0.05)
            assert t.battery_voltage > 10.0 and 0.9 < t.battery_remaining <= 1.0
            with pytest.raises(VehicleCommandError) as err:
                await v.takeoff(3.0)  # already flying
            assert err.value.command == "takeoff" and err.value.result == "COMMAND_FAILED"

            start = sitl.true_position_enu()
            goal = start + np.array([3.0, 0.0, 0.5])  # 3 m east, 0.5 m up (world ENU)
            await v.start_offboard(Setpoint.hold(start, t.yaw))
            for _ in range(300):
                await v.send_setpoint(Setpoint.hold(goal, math.pi / 2))  # face north
                await asyncio.sleep(0.05)
                s = sitl.sitl.state
                if np.linalg.norm(s.position - goal) < 0.15 and abs(s.yaw - math.pi / 2) < 0.02:
                    break
            await asyncio.sleep(0.3)
            truth = sitl.true_position_enu()
            assert truth == pytest.approx(goal, abs=0.2)  # the vehicle went east, by the truth link
            t = v.telemetry()
            assert t.position == pytest.approx(truth, abs=0.1)
            assert t.yaw == pytest.approx(math.pi / 2, abs=0.05)
            assert t.attitude[:, 0] == pytest.approx([0.0, 1.0, 0.0], abs=0.1)  # body x points north

            await v.send_setpoint(Setpoint(goal, [math.nan] * 3, np.zeros(3), 0.0))
            assert v.dropped_setpoints == 1
            for i in range(5):
                await v.send_odometry(Odometry(i * 0.1, RigidTransform.from_yaw(0.0, truth)))
                await asyncio.sleep(0.03)
            await v.send_odometry(Odometry(1.0, RigidTransform.from_yaw(0.0, [math.nan] * 3)))
            assert v.dropped_odometry == 1

            await v.land()
            t = await wait_for(v, lambda t: not t.armed, 10.0, "landing and disarm")
            assert t.landed_state == LandedState.ON_GROUND and t.flight_mode == FlightMode.LAND
            assert sitl.true_position_enu()[:2] == pytest.approx(goal[:2], abs=0.3)
        finally:
            await v.close()
        assert sitl.sitl.stats.odometry >= 3 and sitl.sitl.commander.vision_messages >= 3
        assert sitl.sitl.stats.setpoints_dropped == 0
        assert v.bad_messages == 0 and not v.telemetry().connected

    asyncio.run(fly())


def test_resending_keeps_guided_alive_and_a_stalled_loop_lets_it_time_out(sitl):
    async def fly():
        v = ArduPilotVehicle(options(sitl))
        c = sitl.sitl.commander
        try:
            t = await airborne(v)
            p0 = t.position.copy()
            await v.start_offboard(Setpoint.hold(p0, t.yaw))
            carrot = p0 + np.array([0.5, 0.0, 0.0])
            await v.send_setpoint(Setpoint(carrot, [0.5, 0.0, 0.0], np.zeros(3), t.yaw))  # velocity feed-forward
            await asyncio.sleep(3.5)  # no new setpoint, but the loop runs: the backend re-sends
            assert c.guided_timeouts == 0 and c.mode == CopterMode.GUIDED
            moving = Setpoint(carrot, [0.5, 0.0, 0.0], np.zeros(3), t.yaw)
            await v.send_setpoint(moving)
            await asyncio.sleep(0.3)
            time.sleep(3.6)  # the daemon's loop stalls: nothing is re-sent, ArduPilot's 3 s timeout fires
            assert c.guided_timeouts == 1 and c.mode == CopterMode.GUIDED
            for _ in range(80):  # the feed-forward had carried it past the target: it comes back and stops
                await asyncio.sleep(0.05)
                if np.linalg.norm(sitl.sitl.state.velocity) < 0.03:
                    break
            assert np.linalg.norm(sitl.sitl.state.velocity) < 0.03
            assert sitl.true_position_enu() == pytest.approx(carrot, abs=0.1)  # holding at the last target position

            await asyncio.to_thread(v.emergency_hold)  # the watchdog, from another thread
            await wait_for(v, lambda t: t.flight_mode == FlightMode.HOLD, 3.0, "BRAKE")
            assert c.mode == CopterMode.BRAKE
            sent = sitl.sitl.stats.setpoints
            await asyncio.sleep(0.6)
            assert sitl.sitl.stats.setpoints == sent  # streaming ended with the hold
        finally:
            await v.close()

    asyncio.run(fly())


def test_pilot_and_failsafe_mode_changes_are_detected_and_respected():
    s = RunningSitl(battery_low_action="rtl", rtl_altitude=3.0)

    async def fly():
        v = ArduPilotVehicle(options(s))
        try:
            t = await airborne(v)
            await v.start_offboard(Setpoint.hold(t.position, t.yaw))
            await asyncio.sleep(0.5)  # GUIDED seen in telemetry
            assert s.operator_command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                      CopterMode.LOITER) == mav.MAV_RESULT_ACCEPTED
            await wait_for(v, lambda t: t.flight_mode == FlightMode.HOLD, 3.0, "the pilot's LOITER")
            await asyncio.sleep(0.5)
            sent = s.sitl.stats.setpoints
            await asyncio.sleep(0.6)
            assert s.sitl.stats.setpoints == sent  # the backend stopped re-sending
            assert s.sitl.commander.mode == CopterMode.LOITER  # and did not take GUIDED back

            assert s.operator_command(mav.MAV_CMD_BATTERY_RESET, 0, 15) == mav.MAV_RESULT_ACCEPTED
            await wait_for(v, lambda t: t.flight_mode == FlightMode.RTL, 3.0, "low-battery RTL")
            await wait_for(v, lambda t: abs(t.battery_remaining - 0.15) < 0.011, 3.0, "injected low battery")
        finally:
            await v.close()

    try:
        asyncio.run(fly())
    finally:
        s.close()


def test_refusals_are_command_errors(sitl):
    async def fly():
        v = ArduPilotVehicle(options(sitl, origin=False))
        try:
            await v.connect()
            await v.wait_ready(10.0)
            with pytest.raises(VehicleCommandError) as err:
                await v.arm()  # GUIDED is fine, arming without an EKF origin is not
            assert err.value.command == "arm" and err.value.result == "COMMAND_FAILED"
            assert sitl.sitl.commander.mode == CopterMode.GUIDED
            with pytest.raises(VehicleCommandError) as err:
                await v.takeoff(2.0)  # not armed
            assert err.value.result == "COMMAND_FAILED"
            with pytest.raises(VehicleCommandError) as err:
                await v.return_to_launch()  # no home without an origin
            assert err.value.command == "return_to_launch"
            with pytest.raises(VehicleCommandError, match="INVALID_ARGUMENT"):
                await v.takeoff(math.nan)
            with pytest.raises(VehicleCommandError, match="INVALID_ARGUMENT"):
                await v.start_offboard(Setpoint.hold([0.0, 0.0, math.nan], 0.0))
        finally:
            await v.close()

    asyncio.run(fly())


class SilentAutopilot:
    """A peer that only sends ArduPilot heartbeats (and junk when told): commands go unanswered."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        self.conn.port.bind(("127.0.0.1", 0))
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop.is_set():
            self.conn.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                         mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CopterMode.GUIDED, 0)
            self.stop.wait(0.2)

    def junk(self):
        self.conn.write(b"\xfd\x09\x00\x00\x00\x01\x01\x00\x00\x00garbage!!")  # bad CRC
        self.conn.write(os.urandom(40))
        msg = self.conn.mav.local_position_ned_encode(0, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.conn.write(msg.pack(self.conn.mav))  # valid frame, unusable values

    def close(self):
        self.stop.set()
        self.thread.join(timeout=2.0)
        self.conn.close()


def test_unanswered_commands_time_out_and_malformed_mavlink_is_counted():
    port = free_udp_port()
    peer = SilentAutopilot(port)

    async def run():
        v = ArduPilotVehicle(VehicleOptions(backend="ardupilot", connection_url=f"udpin://127.0.0.1:{port}",
                                            command_timeout=0.5))
        try:
            await v.connect()  # rate requests time out: logged, not fatal
            assert v.telemetry().flight_mode == FlightMode.GUIDED
            with pytest.raises(VehicleCommandError) as err:
                await v.arm()
            assert err.value.result == "TIMEOUT"
            with pytest.raises(VehicleCommandError, match="TIMEOUT"):
                await asyncio.to_thread(v.emergency_hold)
            peer.junk()
            await asyncio.sleep(0.5)
            assert v.bad_messages >= 3
            assert v.telemetry().connected and not np.isfinite(v.telemetry().position).any()
        finally:
            await v.close()

    try:
        asyncio.run(run())
    finally:
        peer.close()


def test_no_autopilot_and_bad_urls_are_connection_errors():
    async def connect():
        v = ArduPilotVehicle(VehicleOptions(connection_url=f"udpin://127.0.0.1:{free_udp_port()}", connect_timeout=0.3))
        with pytest.raises(VehicleConnectionError, match="no autopilot"):
            await v.connect()
        with pytest.raises(VehicleConnectionError, match="not connected"):
            await v.arm()
        assert not v.telemetry().connected

    asyncio.run(connect())
    for url in ("udpbcast:127.0.0.1:14550", "mcast:", "udpin", "serial:///dev/ttyS0:fast"):
        with pytest.raises(VehicleConnectionError, match="unsupported"):
            pymavlink_address(url)
    assert pymavlink_address("udpin://127.0.0.1:14540") == ("udpin:127.0.0.1:14540", {})
    assert pymavlink_address("udpout:127.0.0.1:14550") == ("udpout:127.0.0.1:14550", {})
    assert pymavlink_address("serial:///dev/ttyAMA0:921600") == ("/dev/ttyAMA0", {"baud": 921600})
