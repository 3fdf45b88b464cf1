"""The daemon in closed loop: fake vehicle + simulated VIO over real zenoh + real worker processes."""

from __future__ import annotations

import struct
import threading
import time

import numpy as np
import zenoh
from daemon_harness import DaemonRun, wait_until

from monospheres_daemon import wire
from monospheres_daemon.control.mission import HoldReason
from monospheres_daemon.vehicle.telemetry import FlightMode
from monospheres_daemon.zenoh_config import loopback_endpoint, session_config


def _explores(run: DaemonRun, timeout: float = 30.0) -> None:
    wait_until(lambda: run.state == "exploring", timeout, "EXPLORING")
    start = run.vehicle.true_state().position
    wait_until(lambda: np.linalg.norm(run.vehicle.true_state().position[:2] - start[:2]) > 0.5, 60.0,
               "the vehicle to move along an exploration path")


def _bad_payloads(good: bytes) -> list[bytes]:
    wrong_version = good[:4] + struct.pack("<H", wire.SCHEMA_VERSION + 1) + good[6:]
    return [b"", b"garbage", good[: len(good) // 2], good + b"\x00", wrong_version]


def test_explores_survives_bad_input_and_a_worker_crash_then_lands_without_vio(daemon_run):
    run = daemon_run()
    recorder = zenoh.open(session_config("peer", listen=(), connect=(loopback_endpoint(run.port),)))
    states: list[str] = []
    lock = threading.Lock()

    def on_state(sample: zenoh.Sample) -> None:
        msg = wire.decode(wire.MessageType.STATE, sample.payload.to_bytes())
        with lock:
            states.append(msg.mission_state)

    sub = recorder.declare_subscriber(run.daemon.keys.state, on_state)
    try:
        _explores(run)
        assert run.vehicle.calls[:3] == ["arm", "takeoff", "start_offboard"]
        assert run.daemon.counters["map_updates"] > 0 and run.daemon.counters["plans"] > 0
        assert run.daemon.snapshot is not None and len(run.daemon.snapshot.sphere_radii) > 0

        # Malformed, truncated, trailing, wrong-version payloads on every input key: counted, nothing breaks.
        state = run.vehicle.true_state()
        k = run.daemon.keys
        goods = {k.odometry: wire.encode(run.vio.sensor.odometry(state)),
                 k.points: wire.encode(run.vio.sensor.observe_state(state)),
                 k.status: wire.encode(wire.VioStatus(state.stamp, 1))}
        sent = 0
        for key, good in goods.items():
            for bad in _bad_payloads(good):
                run.vio.put_raw(key, bad)
                sent += 1
        wait_until(lambda: run.daemon.drops.total() >= sent, 5.0, "every bad payload counted")
        assert {key for key, _ in run.daemon.drops.counts} == set(goods)
        assert run.state in ("exploring", "stopped")

        # The mapping worker dies: the mission holds, the worker restarts, the mission resumes.
        old_pid = run.daemon.mapping.pid
        mark = len(run.history)
        run.daemon.mapping.kill_for_test()
        wait_until(lambda: run.seen("hold", mark, HoldReason.WORKER), 5.0, "a worker hold")
        wait_until(lambda: run.state in ("exploring", "stopped"), 20.0, "resuming after the restart")
        assert run.daemon.mapping.pid != old_pid
        assert run.daemon.telemetry_counters()["worker_restarts"] == 1
        updates = run.daemon.counters["map_updates"]
        wait_until(lambda: run.daemon.counters["map_updates"] > updates, 10.0, "map updates from the new worker")

        # VIO stops: hold at once, land after vio_land_timeout, disarmed on the ground.
        mark = len(run.history)
        run.vio.publishing.clear()
        wait_until(lambda: run.seen("hold", mark, HoldReason.VIO), 3.0, "a VIO hold")
        wait_until(lambda: run.seen("landing", mark), 5.0, "landing after the VIO timeout")
        wait_until(lambda: run.state == "landed", 10.0, "landed")
        assert run.vehicle.calls[-1] == "land" and not run.vehicle.armed
        assert run.error is None
        with lock:
            recorded = set(states)
        assert {"exploring", "hold", "landing"} <= recorded
    finally:
        sub.undeclare()
        recorder.close()


def test_stops_commanding_after_a_pilot_mode_change(daemon_run):
    run = daemon_run()
    _explores(run)
    run.vehicle.pilot_switches_to(FlightMode.POSCTL)
    wait_until(lambda: run.state == "taken_over", 5.0, "TAKEN_OVER")
    time.sleep(0.2)
    received = run.vehicle.setpoints_received
    time.sleep(0.5)
    assert run.vehicle.setpoints_received == received
    assert run.vehicle.mode == FlightMode.POSCTL
    assert "start_offboard" not in run.vehicle.calls[run.vehicle.calls.index("start_offboard") + 1:]
    assert run.vehicle.emergency_holds == 0


def test_watchdog_holds_the_vehicle_when_the_control_loop_stalls(daemon_run):
    run = daemon_run()
    _explores(run)
    assert run.vehicle.mode == FlightMode.OFFBOARD
    loop = run.daemon._loop
    assert loop is not None
    loop.call_soon_threadsafe(time.sleep, 1.0)  # a blocking call on the loop: no ticks, no setpoints
    wait_until(lambda: run.vehicle.emergency_holds == 1, 2.0, "an emergency hold during the stall")
    assert run.vehicle.mode == FlightMode.HOLD
    wait_until(lambda: run.state == "taken_over", 5.0, "the mission giving up control after the hold")
    assert run.daemon.watchdog.trips == 1
