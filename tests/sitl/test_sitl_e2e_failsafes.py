"""End to end, one flight per failure: the daemon SIGKILLed, VIO going silent, a pilot taking over.

SITL vehicle + simulated VIO adapter + daemon (real MAVSDK, real zenoh) as processes on 127.0.0.1.
"""

import os
import signal
import time

import psutil
import pytest

from monospheres_daemon.sim.px4_modes import Px4Mode

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]


def test_daemon_killed_in_flight_vehicle_leaves_offboard_and_nothing_is_left(sitl_flight):
    flight = sitl_flight()
    flight.wait_exploring()
    assert flight.operator.mode == Px4Mode.OFFBOARD
    daemon = flight.stack.group.children["daemon"]
    tree = psutil.Process(daemon.pid).children(recursive=True)
    assert len(tree) >= 2  # the mapping and exploration workers (and multiprocessing's resource tracker)
    killed_at = time.monotonic()
    os.kill(daemon.pid, signal.SIGKILL)
    assert flight.monitor.wait_for(lambda: flight.operator.mode not in (Px4Mode.OFFBOARD, None), 4.0)
    left_at = next(t for t, mode in flight.operator.mode_changes if t >= killed_at and mode != Px4Mode.OFFBOARD)
    assert left_at - killed_at < 2.0  # COM_OF_LOSS_T = 1 s, heartbeats at 10 Hz on the operator link
    assert flight.operator.mode == Px4Mode.AUTO_LOITER  # PX4: hold first, the failsafe action after COM_FAIL_ACT_T
    gone, alive = psutil.wait_procs(tree, timeout=10.0)
    assert alive == [], f"the daemon's children outlived it: {[p.pid for p in alive]}"
    assert flight.stack.alive("sitl") and flight.stack.alive("vio")


def test_vio_stops_publishing_vehicle_holds_then_lands(sitl_flight):
    flight = sitl_flight(overrides={"mission": {"vio_land_timeout": 4.0}})
    flight.wait_exploring()
    stopped_at = time.monotonic()
    flight.stack.group.signal("vio", signal.SIGUSR1)
    flight.wait_state("hold", timeout=5.0)
    held = flight.operator.position()
    flight.wait_state("landing", "landed", timeout=15.0)
    states = flight.states_since(stopped_at)
    assert states.index("hold") < min(states.index(s) for s in ("landing", "landed") if s in states)
    assert abs(flight.operator.position()[:2] - held[:2]).max() < 1.5  # it landed where it held
    flight.wait_state("landed", timeout=20.0)
    assert flight.stack.alive("daemon")


def test_pilot_switches_out_of_offboard_daemon_stops_commanding_and_reports(sitl_flight):
    flight = sitl_flight()
    flight.wait_exploring()
    flight.operator.set_mode(Px4Mode.AUTO_LOITER)
    flight.wait_state("taken_over", timeout=10.0)
    assert any("taken over" in t.lower() or "mode" in t.lower() for t in flight.monitor.event_texts()[-5:]), \
        flight.monitor.event_texts()[-5:]
    setpoints = flight.counter("setpoints")
    time.sleep(3.0)
    assert flight.operator.mode == Px4Mode.AUTO_LOITER  # nobody switched it back
    assert flight.counter("setpoints") == setpoints  # the daemon sends nothing any more
    assert flight.stack.alive("daemon")
