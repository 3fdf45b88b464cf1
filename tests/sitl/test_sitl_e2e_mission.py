"""End to end: take off, explore small_room, survive garbage input and a killed mapping worker (one shared
flight), and, in a flight of its own, lose the mapping worker, then return home on an injected low battery
and land near the take-off point.

SITL vehicle + simulated VIO adapter + daemon (real MAVSDK, real zenoh) as processes on 127.0.0.1.
The shared-flight tests run in file order on one module-scoped flight.
"""

import os
import signal
import struct
import time

import numpy as np
import psutil
import pytest
import zenoh

from monospheres_daemon import wire
from monospheres_daemon.geometry import CameraModel, RigidTransform
from monospheres_daemon.ground_station_commands import decode_reply
from monospheres_daemon.vio import Odometry, TrackingStatus, VioFrame
from monospheres_daemon.zenoh_config import loopback_endpoint, session_config

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

EXPLORE_SECONDS = 60.0


@pytest.fixture(scope="module")
def flight(shared_sitl_flight):
    return shared_sitl_flight


def test_takes_off_and_explores(flight):
    flight.wait_exploring()
    assert flight.monitor.wait_for(lambda: flight.monitor.latest_map is not None
                                   and len(flight.monitor.latest_map.sphere_radii) > 0, 20.0)
    z = flight.operator.position()[2]
    assert z > 1.0  # airborne (ground at 0)
    assert flight.operator.mode is not None and flight.operator.mode.name == "OFFBOARD"


def _bad_payloads(good: bytes) -> list[bytes]:
    wrong_version = bytearray(good)
    struct.pack_into("<H", wrong_version, 4, wire.SCHEMA_VERSION + 1)
    bad_magic = b"XXXX" + good[4:]
    return [b"", b"\x00", b"garbage" * 10, good[: len(good) // 2], good[:-1], good + b"\x00", bytes(wrong_version),
            bad_magic]


def _valid_messages() -> dict[str, bytes]:
    cam = CameraModel("pinhole", 64, 48, 50.0, 50.0, 32.0, 24.0)
    frame = VioFrame(1.0, RigidTransform(), cam, np.arange(3), np.ones((3, 3)), np.full(3, 0.1))
    odom = Odometry(1.0, RigidTransform(), np.zeros(3), np.zeros(3), np.eye(6))
    status = wire.VioStatus(1.0, TrackingStatus.OK, "ok")
    return {"points": wire.encode(frame), "odometry": wire.encode(odom), "status": wire.encode(status)}


def test_malformed_truncated_and_wrong_version_inputs_are_dropped_and_the_flight_goes_on(flight):
    flight.wait_exploring()
    keys = wire.keys(flight.stack.spec.vehicle_id)
    dropped_before, setpoints_before = flight.counter("vio_dropped"), flight.counter("setpoints")
    session = zenoh.open(session_config("peer", listen=[], connect=[loopback_endpoint(flight.stack.ports.zenoh)]))
    sent = 0
    try:
        time.sleep(0.5)
        good = _valid_messages()
        # Every payload is wrong for its key: bad bytes, or a valid message of another type.
        per_key = {
            keys.points: _bad_payloads(good["points"]) + [good["odometry"], good["status"]],
            keys.odometry: _bad_payloads(good["odometry"]) + [good["points"]],
            keys.status: _bad_payloads(good["status"]) + [good["odometry"]],
        }
        for _ in range(5):
            for key, payloads in per_key.items():
                for p in payloads:
                    session.put(key, p)
                    sent += 1
            time.sleep(0.05)
        replies = []
        for payload in (b"{not json", b'{"version": 99}', b"\xff\xfe"):
            for reply in session.get(f"{keys.cmd}/pause", payload=payload, timeout=3.0):
                replies.append(decode_reply(reply.ok.payload.to_bytes())[2])
        for reply in session.get(f"{keys.cmd}/self_destruct", payload=b"", timeout=3.0):
            replies.append(decode_reply(reply.ok.payload.to_bytes())[2])
    finally:
        session.close()
    assert len(replies) == 4 and not any(r.accepted for r in replies)
    assert flight.monitor.wait_for(lambda: flight.counter("vio_dropped") - dropped_before >= sent, 5.0), \
        (flight.counter("vio_dropped") - dropped_before, sent)
    time.sleep(1.0)
    assert flight.stack.alive("daemon")
    assert flight.monitor.mission_state() in ("exploring", "stopped")
    assert flight.counter("setpoints") > setpoints_before


def _mapping_worker(daemon_pid: int) -> psutil.Process:
    """The daemon's first spawned worker (the daemon starts the mapping worker before the exploration one)."""
    workers = [p for p in psutil.Process(daemon_pid).children()
               if "spawn_main" in " ".join(p.cmdline()) and "resource_tracker" not in " ".join(p.cmdline())]
    assert len(workers) == 2, [p.cmdline() for p in workers]
    return min(workers, key=lambda p: (p.create_time(), p.pid))


def _kill_the_mapping_worker_and_wait_for_exploring(flight) -> None:
    restarts_before = flight.counter("worker_restarts")
    restarted_before = sum("mapping worker restarted" in t for t in flight.monitor.event_texts())
    worker = _mapping_worker(flight.stack.group.children["daemon"].pid)
    killed_at = time.monotonic()
    os.kill(worker.pid, signal.SIGKILL)
    assert flight.monitor.wait_for(
        lambda: sum("mapping worker restarted" in t for t in flight.monitor.event_texts()) > restarted_before, 30.0
    ), flight.monitor.event_texts()[-10:]
    assert "hold" in flight.states_since(killed_at)
    assert any("mapping worker down" in t for t in flight.monitor.event_texts())
    flight.wait_state("exploring", timeout=20.0)
    assert flight.counter("worker_restarts") == restarts_before + 1
    assert not worker.is_running()
    updates = flight.counter("map_updates")
    assert flight.monitor.wait_for(lambda: flight.counter("map_updates") > updates, 10.0)


def test_killed_mapping_worker_holds_restarts_and_exploration_resumes(flight):
    flight.wait_exploring()
    _kill_the_mapping_worker_and_wait_for_exploring(flight)


def test_returns_home_on_low_battery_after_a_mapping_worker_restart_and_lands_near_the_take_off_point(sitl_flight):
    # a flight of its own: a re-run of a test on the shared flight would find it landed already
    flight = sitl_flight(overrides={"exploration": {"cycle": {"done_confirmations": 1000}}})
    flight.wait_exploring()
    time.sleep(10.0)  # a map worth checkpointing
    _kill_the_mapping_worker_and_wait_for_exploring(flight)  # the way home is planned on the restarted map
    remaining = EXPLORE_SECONDS - (time.monotonic() - flight.exploring_at)
    if remaining > 0:
        time.sleep(remaining)
    assert flight.monitor.mission_state() in ("exploring", "stopped")
    area = flight.monitor.latest_map
    assert area is not None and len(area.sphere_radii) > 10
    flight.operator.set_battery(14.0)
    flight.wait_state("returning", "landing", timeout=15.0)
    flight.wait_state("landed", timeout=90.0)
    stamps, truth = flight.operator.truth()
    assert truth[:, 2].max() > 1.0
    state = flight.monitor.state()
    assert np.linalg.norm(truth[-1, :2] - truth[0, :2]) < 1.0, (
        f"landed at {truth[-1]}; counters {state.counters if state else None}; "
        f"events {flight.monitor.event_texts()[-12:]}")
    assert any("battery" in t.lower() for t in flight.monitor.event_texts())
