"""The PX4 backend (real MAVSDK 4.x) against the project's SITL vehicle over MAVLink on loopback."""

import asyncio
import math
import os
import socket
import threading

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.geometry import RigidTransform
from monospheres_daemon.sim.options import SimOptions
from monospheres_daemon.sim.px4_modes import Px4Mode, Px4Params
from monospheres_daemon.sim.sitl_vehicle import SitlLinks, SitlVehicle
from monospheres_daemon.vehicle.interface import Vehicle, VehicleCommandError, VehicleConnectionError, wait_for
from monospheres_daemon.vehicle.options import VehicleOptions
from monospheres_daemon.vehicle.px4 import Px4Vehicle
from monospheres_daemon.vehicle.telemetry import FlightMode, LandedState
from monospheres_daemon.vio import Odometry

pytestmark = pytest.mark.integration
mav = mavutil.mavlink


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class RunningSitl:
    """The SITL vehicle stepping in real time in a thread, plus an operator link to its control port."""

    def __init__(self, **params):
        self.links = SitlLinks(free_udp_port(), free_udp_port(), 0)
        self.sitl = SitlVehicle(SimOptions(), Px4Params(**params), np.array([5.0, -3.0, 0.0]), 0.0, links=self.links)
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

    def close(self):
        self.stop.set()
        self.thread.join(timeout=5.0)
        self.sitl.close()
        self.operator.close()


@pytest.fixture
def sitl():
    s = RunningSitl(disarm_land_delay=0.5, failsafe_action_delay=1.0, rtl_return_altitude=3.0)
    yield s
    s.close()


def options(s: RunningSitl, **kw) -> VehicleOptions:
    return VehicleOptions(connection_url=f"udpin://127.0.0.1:{s.links.autopilot_port}", **kw)


async def airborne(v: Px4Vehicle, altitude: float = 2.0):
    await v.connect()
    await v.wait_ready(10.0)
    await v.arm()
    await v.takeoff(altitude)
    return await wait_for(v, lambda t: t.flight_mode == FlightMode.HOLD and t.position[2] > altitude - 0.3, 15.0,
                          "takeoff")


def test_full_flight_through_the_vehicle_interface(sitl):
    async def fly():
        v = Px4Vehicle(options(sitl))
        assert isinstance(v, Vehicle)
        try:
            t = await airborne(v, 2.0)
            assert t.landed_state == LandedState.IN_AIR and t.armed
            assert t.home_position == pytest.approx([5.0, -3.0, 0.0], abs=0.05)
            assert t.battery_voltage > 10.0 and 0.9 < t.battery_remaining <= 1.0
            with pytest.raises(VehicleCommandError) as err:
                await v.takeoff(3.0)  # already flying: PX4 denies
            assert err.value.command == "takeoff" and err.value.result == "COMMAND_DENIED"

            start = sitl.sitl.state.position.copy()
            goal = start + np.array([3.0, 0.0, 0.5])  # 3 m east, 0.5 m up (world ENU)
            await v.start_offboard(Setpoint.hold(start, t.yaw))
            await wait_for(v, lambda t: t.flight_mode == FlightMode.OFFBOARD, 3.0, "offboard")
            for _ in range(400):  # converges in about 5 s; generous for a loaded machine
                await v.send_setpoint(Setpoint.hold(goal, math.pi / 2))  # face north
                await asyncio.sleep(0.05)
                truth = sitl.sitl.state
                if np.linalg.norm(truth.position - goal) < 0.15 and abs(truth.yaw - math.pi / 2) < 0.02:
                    break
            await asyncio.sleep(0.3)  # telemetry catches up
            truth = sitl.sitl.state
            assert truth.position == pytest.approx(goal, abs=0.2)  # the simulated vehicle went east
            assert truth.yaw == pytest.approx(math.pi / 2, abs=0.1)
            t = v.telemetry()
            assert t.position == pytest.approx(truth.position, abs=0.1)  # telemetry back in ENU
            assert t.yaw == pytest.approx(truth.yaw, abs=0.05)
            assert t.attitude[:, 0] == pytest.approx([0.0, 1.0, 0.0], abs=0.1)  # body x points north

            await v.send_setpoint(Setpoint(goal, [math.nan] * 3, np.zeros(3), 0.0))
            assert v.dropped_setpoints == 1
            for i in range(5):
                await v.send_odometry(Odometry(i * 0.1, RigidTransform.from_yaw(0.0, truth.position)))
                await asyncio.sleep(0.03)
            await v.send_odometry(Odometry(1.0, RigidTransform.from_yaw(0.0, [math.nan] * 3)))
            assert v.dropped_odometry == 1

            main, sub = Px4Mode.AUTO_LOITER.value  # an operator switches to Hold
            assert sitl.operator_command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub) == 0
            await wait_for(v, lambda t: t.flight_mode == FlightMode.HOLD, 5.0, "operator's hold")
            assert sitl.operator_command(mav.MAV_CMD_BATTERY_RESET, 0, 15) == 0
            await wait_for(v, lambda t: abs(t.battery_remaining - 0.15) < 0.011, 8.0, "injected low battery")

            await v.land()
            # disarm (HEARTBEAT) and on-ground (EXTENDED_SYS_STATE) come in separate messages
            t = await wait_for(v, lambda t: not t.armed and t.landed_state == LandedState.ON_GROUND, 15.0,
                               "landing, disarm and the on-ground state")
            assert t.landed_state == LandedState.ON_GROUND and not t.armed
            assert sitl.sitl.state.position[:2] == pytest.approx(goal[:2], abs=0.3)
        finally:
            await v.close()
        assert sitl.sitl.stats.odometry >= 3
        assert sitl.sitl.stats.params_set >= 1  # MIS_TAKEOFF_ALT

    asyncio.run(fly())


def test_sitl_leaves_offboard_when_setpoints_stop(sitl):
    async def fly():
        v = Px4Vehicle(options(sitl))
        try:
            t = await airborne(v, 2.0)
            await v.start_offboard(Setpoint.hold(t.position, t.yaw))
            await wait_for(v, lambda t: t.flight_mode == FlightMode.OFFBOARD, 3.0, "offboard")
            await asyncio.sleep(0.5)
        finally:
            await v.close()  # the companion is gone: no more setpoints
        c = sitl.sitl.commander
        stopped = sitl.sitl.time
        while c.mode == Px4Mode.OFFBOARD and sitl.sitl.time - stopped < 5.0:
            await asyncio.sleep(0.02)
        assert c.mode == Px4Mode.AUTO_LOITER
        assert c.mode_since - c.last_offboard_setpoint == pytest.approx(1.0, abs=0.05)  # COM_OF_LOSS_T
        held_from = c.mode_since
        while c.mode == Px4Mode.AUTO_LOITER and sitl.sitl.time - held_from < 5.0:
            await asyncio.sleep(0.05)
        assert c.mode == Px4Mode.AUTO_RTL  # PX4's loss action without RC
        assert c.mode_since - held_from == pytest.approx(1.0, abs=0.05)  # COM_FAIL_ACT_T

        v2 = Px4Vehicle(options(sitl))  # a reconnecting companion sees the failsafe
        try:
            await v2.connect()
            await wait_for(v2, lambda t: t.flight_mode == FlightMode.RTL, 3.0, "RTL in telemetry")
        finally:
            await v2.close()

    asyncio.run(fly())


def test_no_autopilot_is_a_connection_error():
    async def connect():
        v = Px4Vehicle(VehicleOptions(connection_url=f"udpin://127.0.0.1:{free_udp_port()}", connect_timeout=0.5))
        with pytest.raises(VehicleConnectionError, match="no autopilot"):
            await v.connect()
        with pytest.raises(VehicleConnectionError, match="not connected"):
            await v.arm()
        assert not v.telemetry().connected

    asyncio.run(connect())
