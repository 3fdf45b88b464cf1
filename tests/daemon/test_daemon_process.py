"""``monospheres run`` as a process against the SITL vehicle: an earlier run's map is set aside, SIGTERM saves
the map and exits 0."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh
from daemon_harness import free_port

from monospheres_daemon import wire
from monospheres_daemon.config import load_settings
from monospheres_daemon.geometry import R_BODY_FLU_CAM, RigidTransform
from monospheres_daemon.mapping.sphere_map import SphereMap
from monospheres_daemon.sim.options import camera_model
from monospheres_daemon.sim.sensor import SparseVioSensor
from monospheres_daemon.sim.world import load_world
from monospheres_daemon.vio import TrackingStatus
from monospheres_daemon.zenoh_config import loopback_endpoint, session_config


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(5)


def test_sigterm_saves_the_map_and_exits_cleanly(tmp_path: Path):
    mav_port, zenoh_port = _free_udp_port(), free_port()
    config = tmp_path / "run.yaml"
    config.write_text(f"vehicle:\n  connection_url: udpin://127.0.0.1:{mav_port}\n"
                      f"daemon:\n  zenoh_listen: [{loopback_endpoint(zenoh_port)}]\n  checkpoint_period: 600.0\n")
    state_dir = tmp_path / "state"
    state_dir.mkdir()
    stale = state_dir / "map.npz"  # left by an earlier run, in another VIO session's world frame
    SphereMap(load_settings().mapping).save(stale)
    stale_bytes = stale.read_bytes()
    cli = [sys.executable, "-m", "monospheres_daemon.cli"]
    sitl = subprocess.Popen([*cli, "sitl", "--port", str(mav_port), "--control-port", "0", "--truth-port", "0"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    daemon = subprocess.Popen([*cli, "run", "--config", str(config), "--state-dir", str(state_dir)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    session = None
    try:
        session = zenoh.open(session_config("peer", listen=(), connect=(loopback_endpoint(zenoh_port),)))
        keys = wire.keys(wire.DEFAULT_VEHICLE_ID)
        counters: dict[str, int] = {}
        lock = threading.Lock()

        def on_state(sample: zenoh.Sample) -> None:
            msg = wire.decode(wire.MessageType.STATE, sample.payload.to_bytes())
            with lock:
                counters.update(msg.counters, mission_state=0 if msg.mission_state == "idle" else 1)

        def on_map(sample: zenoh.Sample) -> None:
            msg = wire.decode(wire.MessageType.MAP, sample.payload.to_bytes())
            with lock:
                counters["published_obstacle_points"] = len(msg.obstacle_points)

        sub = session.declare_subscriber(keys.state, on_state)
        map_sub = session.declare_subscriber(keys.map, on_map)
        settings = load_settings()
        sensor = SparseVioSensor(load_world("small_room"), camera_model(settings.sim.camera), settings.sim.sensor)
        stamp = 0.0
        deadline = time.monotonic() + 40.0
        while time.monotonic() < deadline:
            with lock:
                if counters.get("map_updates", 0) >= 3 and counters.get("published_obstacle_points", 0) > 0:
                    break
            stamp += 0.05
            body = RigidTransform.from_yaw(0.0, np.array([-6.0 + 0.2 * stamp, 0.0, 1.5]))
            session.put(keys.points, wire.encode(sensor.observe(body @ RigidTransform(R_BODY_FLU_CAM, np.zeros(3)),
                                                                stamp)))
            session.put(keys.status, wire.encode(wire.VioStatus(stamp, TrackingStatus.OK)))
            time.sleep(0.05)
        with lock:
            assert counters.get("map_updates", 0) >= 3, "the daemon did not map the published frames"
            assert counters.get("published_obstacle_points", 0) > 0, "the daemon's map has no obstacle points"
            assert counters["mission_state"] == 0  # no autostart: the mission waits for a command
        sub.undeclare()
        map_sub.undeclare()
        os.kill(daemon.pid, signal.SIGTERM)
        assert daemon.wait(20) == 0, daemon.stderr.read() if daemon.stderr else ""
        assert (state_dir / "map.previous.npz").read_bytes() == stale_bytes  # set aside, not loaded
        saved = SphereMap.load(state_dir / "map.npz", settings.mapping)
        assert saved.version >= 3
        assert len(saved.snapshot().obstacle_points) > 0
    finally:
        if session is not None:
            session.close()
        _stop(daemon)
        _stop(sitl)
