import argparse
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from rosbags.rosbag2 import StoragePlugin
from test_ov_bag import recording, write_ros2

from monospheres_daemon import wire
from monospheres_daemon.commands import replay
from monospheres_daemon.geometry import RigidTransform
from monospheres_daemon.vio import TrackingStatus, VioFrame
from monospheres_daemon.zenoh_config import loopback_endpoint, session_config
from vio_adapters import openvins
from vio_adapters.openvins_messages import cloud_message, odometry_message, to_cdr

REPO = Path(__file__).resolve().parents[2]
XYZ = np.random.default_rng(9).uniform(-3, 3, (40, 3)) + [6.0, 0.0, 0.0]


class Collector:
    """Subscribes to one vehicle's wire keys and decodes what arrives."""

    def __init__(self, session, vehicle_id, full_frame=43):
        self.keys = wire.keys(vehicle_id)
        self.frames, self.statuses, self.odometry = [], [], []
        self.drops = wire.DropCounter(logging.getLogger("test.collector"))
        self.got_frame = threading.Event()  # set on the first frame with both clouds (subscriptions propagate apart)
        self.full_frame = full_frame
        session.declare_subscriber(self.keys.all, self.on_sample)

    def on_sample(self, sample):
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        if key == self.keys.points:
            frame = self.drops.decode(key, wire.MessageType.VIO_FRAME, payload, 0.0)
            self.frames.append(frame)
            if frame is not None and len(frame) == self.full_frame:
                self.got_frame.set()
        elif key == self.keys.status:
            self.statuses.append(self.drops.decode(key, wire.MessageType.VIO_STATUS, payload, 0.0))
        elif key == self.keys.odometry:
            self.odometry.append(self.drops.decode(key, wire.MessageType.ODOMETRY, payload, 0.0))


def publish_openvins(session, prefix, until, garbage=False, timeout=15.0):
    """Publish OpenVINS-shaped CDR at 20 Hz (stamps on the wall clock) until ``until`` is set."""
    pubs = {t: session.declare_publisher(f"{prefix}ov_msckf/{t}") for t in ("odomimu", "points_slam", "points_msckf")}
    start = time.monotonic()
    while not until.is_set() and time.monotonic() - start < timeout:
        t = time.time()
        if garbage:
            pubs["odomimu"].put(b"\x00\x01\x00\x00garbage")
            pubs["points_slam"].put(to_cdr(odometry_message(t, RigidTransform())))  # wrong type on a cloud key
        pubs["odomimu"].put(to_cdr(odometry_message(t, RigidTransform.from_yaw(0.1, [1.0, 2.0, 1.0]))))
        pubs["points_slam"].put(to_cdr(cloud_message(t, XYZ)))
        pubs["points_msckf"].put(to_cdr(cloud_message(t, XYZ[:3] + 0.5)))
        until.wait(0.05)


def check_frames(frames):
    assert all(isinstance(f, VioFrame) for f in frames)
    full = [f for f in frames if len(f) == 43]
    assert full
    np.testing.assert_allclose(full[0].positions[:40], XYZ, atol=1e-5)
    np.testing.assert_allclose(full[0].positions[40:], XYZ[:3] + 0.5, atol=1e-5)


def test_adapter_shell_turns_bridge_keys_into_vio_frames(calibration, free_port):
    endpoint = loopback_endpoint(free_port())
    options = openvins.load_settings().vio
    with zenoh.open(session_config("peer", listen=[endpoint])) as daemon, \
         zenoh.open(session_config("peer", listen=[], connect=[endpoint])) as adapter_session:  # fmt: skip
        collector = Collector(daemon, "t1")
        adapter = openvins.OpenVinsAdapter(adapter_session, options, calibration, "t1")
        adapter.start()
        stop = threading.Event()
        loop = threading.Thread(target=adapter.run, args=(stop,))
        loop.start()
        try:
            publish_openvins(daemon, "", collector.got_frame, garbage=True)
        finally:
            stop.set()
            loop.join()
            adapter.close()
    assert collector.got_frame.is_set()
    check_frames(collector.frames)
    assert collector.statuses and collector.statuses[-1].status is TrackingStatus.OK
    assert collector.odometry and collector.drops.total() == 0
    bad = {topic for topic, reason in adapter.drops.counts if reason == "bad_cdr"}
    assert bad == {"ov_msckf/odomimu", "ov_msckf/points_slam"}  # garbage and an Odometry on a cloud key


def test_adapter_process_with_a_namespace_stops_on_sigterm(calibration_path, free_port, tmp_path):
    endpoint = loopback_endpoint(free_port())
    settings = tmp_path / "vehicle.yaml"
    settings.write_text(f"vio:\n  openvins:\n    calibration: {calibration_path}\n    key_prefix: /uav7\n")
    with zenoh.open(session_config("peer", listen=[endpoint])) as daemon:
        collector = Collector(daemon, "uav7")
        cmd = [sys.executable, "-m", "vio_adapters.openvins", "--config", str(settings), "--vehicle-id", "uav7",
               "--connect", endpoint]  # fmt: skip
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            publish_openvins(daemon, "uav7/", collector.got_frame, timeout=30.0)
        finally:
            os.kill(proc.pid, signal.SIGTERM)
            out, _ = proc.communicate(timeout=20)
    assert collector.got_frame.is_set(), out.decode()
    check_frames(collector.frames)
    assert proc.returncode == 0, out.decode()
    assert b"stopped after" in out


def adapter_args(**kw):
    parser = argparse.ArgumentParser()
    openvins.add_arguments(parser)
    argv = [f"--{k.replace('_', '-')}={v}" for k, v in kw.items()]
    return parser.parse_args(argv)


def test_adapter_refuses_to_start_without_a_valid_calibration(tmp_path, caplog):
    assert openvins.run(adapter_args()) == 2
    assert "no calibration" in caplog.text
    bad = tmp_path / "bad.yaml"
    bad.write_text("cam0: {}\n")
    assert openvins.run(adapter_args(calibration=bad)) == 2
    assert "T_cam_imu" in caplog.text


def test_replay_publishes_bag_frames_on_the_wire_keys(tmp_path, calibration_path, free_port):
    bag = tmp_path / "ov"
    write_ros2(bag, StoragePlugin.MCAP, recording())
    endpoint = loopback_endpoint(free_port())
    parser = argparse.ArgumentParser()
    replay.add_arguments(parser)
    with zenoh.open(session_config("peer", listen=[endpoint])) as daemon:
        collector = Collector(daemon, "rp", full_frame=29)
        args = parser.parse_args([str(bag), "--fast", "--vehicle-id", "rp", "--connect", endpoint,
                                  "--calibration", str(calibration_path)])  # fmt: skip
        for _ in range(20):  # the subscription needs a moment to reach the new session: replay until seen
            assert replay.run(args) == 0
            if collector.got_frame.wait(0.5):
                break
        time.sleep(0.2)
    assert collector.got_frame.is_set()
    assert collector.frames and all(len(f) == 29 for f in collector.frames)
    assert collector.odometry
    assert collector.drops.total() == 0


@pytest.mark.parametrize("rate", ["0", "-1"])
def test_replay_refuses_a_non_positive_rate(tmp_path, calibration_path, rate):
    parser = argparse.ArgumentParser()
    replay.add_arguments(parser)
    assert replay.run(parser.parse_args([str(tmp_path), f"--rate={rate}", "--calibration", str(calibration_path)])) == 2


def test_replay_of_a_missing_bag_fails_cleanly(tmp_path, calibration_path, free_port):
    parser = argparse.ArgumentParser()
    replay.add_arguments(parser)
    args = parser.parse_args([str(tmp_path / "none.bag"), "--fast", "--calibration", str(calibration_path),
                              "--connect", loopback_endpoint(free_port())])  # fmt: skip
    assert replay.run(args) == 2


def test_adapter_tells_systemd_ready_watchdog_and_stopping(calibration, free_port, tmp_path):
    import socket

    from monospheres_daemon.service_notifier import ServiceNotifier

    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(5.0)
    endpoint = loopback_endpoint(free_port())
    options = openvins.load_settings().vio
    try:
        with zenoh.open(session_config("peer", listen=[endpoint])) as session:
            adapter = openvins.OpenVinsAdapter(session, options, calibration, "t2")
            adapter.start()
            stop = threading.Event()
            notifier = ServiceNotifier(path, watchdog_usec=200_000)
            loop = threading.Thread(target=adapter.run, args=(stop, None, notifier))
            loop.start()
            messages = [sock.recv(256).decode() for _ in range(2)]
            stop.set()
            loop.join()
            adapter.close()
            sock.settimeout(0.5)
            while not messages[-1].startswith("STOPPING"):
                messages.append(sock.recv(256).decode())
    finally:
        sock.close()
    assert messages[0] == "READY=1"
    assert messages[1] == "WATCHDOG=1"
    assert messages[-1] == "STOPPING=1"
