"""End to end in ArduPilot flavour: an ArduPilot-flavour SITL flight that explores a small world and lands home.

The SITL vehicle speaks as ArduCopter (GUIDED, EKF origin from the daemon) and the daemon flies its pymavlink
ArduPilot backend; the simulated VIO adapter and zenoh as in the PX4 flights; all processes on 127.0.0.1.
"""

import numpy as np
import pytest

from monospheres_daemon.sim.ardupilot_modes import CopterMode
from monospheres_daemon.sim.world import load_world
from monospheres_daemon.sitl_stack import Operator, SitlStack, StackSpec, TelemetryMonitor

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

WORLD = "small_room"
EXPLORE_SECONDS = 45.0
VEHICLE_RADIUS = 0.8  # mapping.vehicle_radius [m]


@pytest.fixture
def ardupilot_stack(tmp_path):
    """The stack in ArduPilot flavour with its operator and telemetry monitor; stopped and checked at teardown.

    The daemon keeps looking for viewpoints (small_room is mapped in about 10 s), so the mission time limit, not
    the map, sends it home."""
    spec = StackSpec(world=WORLD, out_dir=tmp_path, autopilot="ardupilot", mission_time_limit=EXPLORE_SECONDS,
                     overrides={"exploration": {"cycle": {"done_confirmations": 1000}}})
    stack = SitlStack(spec)
    operator: Operator | None = None
    monitor: TelemetryMonitor | None = None
    try:
        stack.start_vehicle_and_vio()
        operator = Operator(stack.ports.control, heartbeat_rate=10.0)
        stack.start_daemon()
        monitor = TelemetryMonitor(stack.zenoh_endpoints(), spec.vehicle_id)
        yield stack, operator, monitor
    finally:
        stack.stop()
        if monitor is not None:
            monitor.close()
        if operator is not None:
            operator.close()
    assert stack.group.running_pids() == []


def _wait_state(stack: SitlStack, monitor: TelemetryMonitor, states: tuple[str, ...], timeout: float) -> None:
    monitor.wait_for(lambda: monitor.mission_state() in states or not stack.alive("daemon"), timeout)
    if monitor.mission_state() not in states:
        pytest.fail(f"mission state {monitor.mission_state()!r}, expected {states} within {timeout:.0f} s\n"
                    f"{stack.group.children['daemon'].log_tail(30)}")


def test_ardupilot_flight_explores_a_small_world_and_lands_home(ardupilot_stack):
    stack, operator, monitor = ardupilot_stack
    _wait_state(stack, monitor, ("exploring",), timeout=120.0)
    assert operator.mode == CopterMode.GUIDED
    assert operator.position()[2] > 1.0  # airborne (ground at 0)
    _wait_state(stack, monitor, ("returning", "landing"), timeout=EXPLORE_SECONDS + 30.0)
    assert monitor.latest_map is not None and len(monitor.latest_map.sphere_radii) > 10
    _wait_state(stack, monitor, ("landed",), timeout=90.0)
    assert monitor.wait_for(operator.on_ground, 10.0)
    assert operator.mode == CopterMode.LAND
    assert monitor.wait_for(lambda: not operator.armed, 10.0)  # ArduCopter disarms after touchdown in LAND
    stamps, truth = operator.truth()
    assert truth[:, 2].max() > 1.0
    assert np.linalg.norm(truth[-1, :2] - truth[0, :2]) < 1.0
    world = load_world(WORLD)
    airborne = truth[truth[:, 2] - world.ground_height > VEHICLE_RADIUS]  # take-off and landing touch the ground
    assert len(airborne) > 0
    clearance = world.signed_distance(airborne)
    closest = int(np.argmin(clearance))
    assert clearance[closest] > VEHICLE_RADIUS, f"collision at {airborne[closest]}: {clearance[closest]:.2f} m"
    state = monitor.state()
    assert state is not None and state.counters.get("setpoints", 0) > 0
    assert stack.alive("daemon")
