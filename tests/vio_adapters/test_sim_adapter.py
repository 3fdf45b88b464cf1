"""The simulated VIO adapter: truth conversion, pairing and rates (pure core), and the zenoh/MAVLink shell."""

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from scipy.spatial.transform import Rotation

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

from monospheres_daemon import wire
from monospheres_daemon.config import load_settings
from monospheres_daemon.geometry import RigidTransform, enu_to_ned, rotation_flu_enu_to_frd_ned
from monospheres_daemon.process_group import free_port
from monospheres_daemon.sim.options import camera_model
from monospheres_daemon.sim.sensor import SparseVioSensor
from monospheres_daemon.sim.world import load_world
from monospheres_daemon.vio import TrackingStatus
from monospheres_daemon.zenoh_config import loopback_endpoint, session_config
from vio_adapters.sim import SimVioAdapter, TruthLink, parse_truth_url
from vio_adapters.truth_vio import SimVio, truth_sample

ROOT = Path(__file__).resolve().parents[2]
SETTINGS = load_settings().sim


@pytest.fixture(scope="module")
def world():
    return load_world("small_room")


def make_core(world, **kw) -> SimVio:
    sensor = SparseVioSensor(world, camera_model(SETTINGS.camera), SETTINGS.sensor, seed=0)
    return SimVio(sensor, frame_rate=20.0, odometry_rate=50.0, **kw)


def ned_truth(t_enu: np.ndarray, r_enu_flu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position NED and quaternion w x y z of R_ned_frd for a world pose (the SITL's conversion)."""
    x, y, z, w = Rotation.from_matrix(rotation_flu_enu_to_frd_ned(r_enu_flu)).as_quat()
    return enu_to_ned(t_enu), np.array([w, x, y, z])


def feed(core: SimVio, t_ms: int, pos_enu, yaw: float, now: float, vel_enu=(0.0, 0.0, 0.0)) -> None:
    r = RigidTransform.from_yaw(yaw, np.zeros(3)).rotation
    p_ned, q = ned_truth(np.asarray(pos_enu, dtype=float), r)
    core.on_local_position(t_ms, p_ned, enu_to_ned(np.asarray(vel_enu, dtype=float)), now)
    core.on_attitude(t_ms, q, np.zeros(3), now)


# --- conversion -------------------------------------------------------------------------------------------


def test_truth_sample_inverts_the_autopilot_conversion():
    rng = np.random.default_rng(3)
    for _ in range(20):
        r = Rotation.random(random_state=rng).as_matrix()
        t = rng.uniform(-20, 20, 3)
        v = rng.uniform(-3, 3, 3)
        p_ned, q = ned_truth(t, r)
        s = truth_sample(1234, p_ned, enu_to_ned(v), q, np.zeros(3))
        assert s is not None and s.stamp == pytest.approx(1.234)
        np.testing.assert_allclose(s.T_world_body.translation, t, atol=1e-9)
        np.testing.assert_allclose(s.T_world_body.rotation, r, atol=1e-9)
        np.testing.assert_allclose(s.velocity, v, atol=1e-9)


def test_north_facing_level_vehicle_faces_world_y_and_yaw_rate_sign():
    # PX4 identity attitude: body x north, z down. In ENU that is body x along +y; a positive FRD yaw rate
    # (clockwise seen from above) is a negative ENU yaw rate.
    s = truth_sample(0, np.array([1.0, 2.0, -3.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.array([0, 0, 0.5]))
    assert s is not None
    np.testing.assert_allclose(s.T_world_body.translation, [2.0, 1.0, 3.0])
    np.testing.assert_allclose(s.T_world_body.rotation[:, 0], [0.0, 1.0, 0.0], atol=1e-12)
    assert s.yaw_rate == pytest.approx(-0.5)


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0, 0.0), (2.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0)])
def test_invalid_truth_is_refused(q):
    assert truth_sample(0, np.zeros(3), np.zeros(3), np.array(q), np.zeros(3)) is None
    assert truth_sample(0, np.array([0, math.inf, 0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3)) is None


# --- core -------------------------------------------------------------------------------------------------


def test_status_goes_initialising_ok_lost(world):
    core = make_core(world, lost_timeout=1.0)
    out = core.step(now=0.0)
    assert out.status is not None and out.status.status == TrackingStatus.INITIALISING
    feed(core, 1000, world.start_position, 0.0, now=0.1)
    out = core.step(now=0.1)
    assert out.status is not None and out.status.status == TrackingStatus.OK
    assert core.step(now=0.15).status is None  # unchanged and not yet time to repeat
    assert core.step(now=0.7).status.status == TrackingStatus.OK  # repeated every status_period
    lost = core.step(now=1.2).status
    assert lost is not None and lost.status == TrackingStatus.LOST
    assert lost.stamp == pytest.approx(1.0 + 1.1)  # VIO clock advanced by the silence
    feed(core, 3000, world.start_position, 0.0, now=1.3)
    assert core.step(now=1.3).status.status == TrackingStatus.OK


def test_rates_and_stamps_follow_the_truth_clock(world):
    core = make_core(world)
    frames, odometry = [], []
    start = world.start_position
    for k in range(200):  # 2 s of truth at 100 Hz, flying along +y at 1 m/s
        t_ms = 5000 + 10 * k
        feed(core, t_ms, start + [0.0, 0.01 * k, 0.0], 0.0, now=0.01 * k, vel_enu=(0.0, 1.0, 0.0))
        out = core.step(now=0.01 * k)
        odometry += out.odometry
        if out.frame is not None:
            frames.append(out.frame)
    assert len(frames) == 40 and len(odometry) == 100
    np.testing.assert_allclose(np.diff([f.stamp for f in frames]), 0.05, atol=1e-9)
    np.testing.assert_allclose(np.diff([o.stamp for o in odometry]), 0.02, atol=1e-9)
    last = odometry[-1]
    np.testing.assert_allclose(last.T_world_body.translation, start + [0.0, 1.98, 0.0], atol=1e-9)
    np.testing.assert_allclose(last.velocity, [0.0, 1.0, 0.0], atol=1e-9)
    f = frames[-1]
    expected_cam = RigidTransform.from_yaw(0.0, start + [0.0, 1.95, 0.0]) @ core.sensor.T_body_cam
    np.testing.assert_allclose(f.T_world_cam.matrix(), expected_cam.matrix(), atol=1e-9)
    assert len(f) > 20  # the flight sideways gave parallax: points with depth
    assert np.median(np.abs(world.signed_distance(f.positions))) < 0.5


def test_a_busy_adapter_skips_frames_instead_of_falling_behind(world):
    core = make_core(world)
    for k in range(50):  # 0.5 s of truth arrives in one burst
        feed(core, 10 * k, world.start_position, 0.0, now=0.0)
    out = core.step(now=0.0)
    assert out.frame is not None and out.frame.stamp == pytest.approx(0.49)
    assert len(out.odometry) == 25  # every due odometry sample still goes out


def test_out_of_order_dropped_and_reboot_accepted(world):
    core = make_core(world)
    feed(core, 20_000, world.start_position, 0.0, now=0.0)
    feed(core, 19_900, world.start_position, 0.0, now=0.0)  # late duplicate
    assert core.dropped["out_of_order"] == 1
    feed(core, 100, world.start_position, 0.0, now=0.1)  # autopilot rebooted
    out = core.step(now=0.1)
    assert core.dropped["autopilot_reboot"] == 1
    assert out.frame is not None and out.frame.stamp == pytest.approx(0.1)


def test_position_pairs_with_a_slightly_older_attitude_when_rates_differ(world):
    core = make_core(world, max_pairing_skew=0.05)
    r = np.eye(3)
    p_ned, q = ned_truth(world.start_position, r)
    core.on_attitude(980, q, np.zeros(3), 0.0)
    core.on_local_position(1000, p_ned, np.zeros(3), 0.0)  # waits for a newer attitude
    core.on_local_position(1020, p_ned, np.zeros(3), 0.0)  # none came: pair the first with the old one
    core.on_local_position(1200, p_ned, np.zeros(3), 0.0)  # 1020 vs 980: still within the skew
    core.on_local_position(1300, p_ned, np.zeros(3), 0.0)  # 1200 vs 980: too far apart, dropped
    assert core.samples == 2 and core.dropped["unpaired_position"] == 1


# --- shell ------------------------------------------------------------------------------------------------


def test_truth_url_parsing():
    assert parse_truth_url("udpin://127.0.0.1:14560") == ("127.0.0.1", 14560)
    for bad in ("udpout://127.0.0.1:14560", "udpin://224.0.0.1:14560", "udpin://255.255.255.255:1",
                "udpin://127.0.0.1", "udpbcast://127.0.0.1:1", "udpin://localhost:1"):
        with pytest.raises(ValueError):
            parse_truth_url(bad)


class TruthSender:
    """Sends LOCAL_POSITION_NED + ATTITUDE_QUATERNION to a port on 127.0.0.1, like the SITL's truth link."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1)
        self.conn.port.bind(("127.0.0.1", 0))

    def send(self, t_ms: int, pos_enu, yaw: float) -> None:
        p, q = ned_truth(np.asarray(pos_enu, dtype=float), RigidTransform.from_yaw(yaw, np.zeros(3)).rotation)
        self.conn.mav.local_position_ned_send(t_ms, *map(float, p), 0.0, 0.0, 0.0)
        self.conn.mav.attitude_quaternion_send(t_ms, *map(float, q), 0.0, 0.0, 0.0)

    def close(self) -> None:
        self.conn.close()


def test_shell_publishes_over_zenoh_and_stops_on_request(world):
    zport, uport = free_port(), free_port(socket.SOCK_DGRAM)
    listener = zenoh.open(session_config("peer", listen=[loopback_endpoint(zport)]))
    publisher = zenoh.open(session_config("peer", listen=[], connect=[loopback_endpoint(zport)]))
    keys = wire.keys("t1")
    got: dict[str, list] = {"odometry": [], "points": [], "status": []}
    lock = threading.Lock()

    def collect(name, kind):
        def cb(sample):
            with lock:
                got[name].append(wire.decode(kind, bytes(sample.payload.to_bytes())))
        return cb

    subs = [listener.declare_subscriber(keys.odometry, collect("odometry", wire.MessageType.ODOMETRY)),
            listener.declare_subscriber(keys.points, collect("points", wire.MessageType.VIO_FRAME)),
            listener.declare_subscriber(keys.status, collect("status", wire.MessageType.VIO_STATUS))]
    link = TruthLink("127.0.0.1", uport)
    sender = TruthSender(uport)
    adapter = SimVioAdapter(make_core(world), link, publisher, "t1")
    try:
        time.sleep(0.3)  # let the sessions connect
        for k in range(60):
            sender.send(1000 + 10 * k, world.start_position + [0.0, 0.01 * k, 0.0], 0.0)
            adapter.step(timeout=0.005)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and len(got["points"]) < 10:
            adapter.step(timeout=0.01)
        with lock:
            n_points, n_odometry = len(got["points"]), len(got["odometry"])
            statuses = [s.status for s in got["status"]]
        assert n_points >= 10 and n_odometry >= 25
        assert TrackingStatus.OK in statuses
        adapter.publishing.clear()  # what SIGUSR1 does
        time.sleep(0.2)
        with lock:
            before = sum(len(v) for v in got.values())
        for k in range(60, 80):
            sender.send(1000 + 10 * k, world.start_position, 0.0)
            adapter.step(timeout=0.005)
        time.sleep(0.3)
        with lock:
            assert sum(len(v) for v in got.values()) == before
    finally:
        adapter.close()
        for s in subs:
            s.undeclare()
        sender.close()
        link.close()
        publisher.close()
        listener.close()


@pytest.mark.integration
def test_process_starts_reports_ready_and_stops_on_sigterm():
    zport, uport = free_port(), free_port(socket.SOCK_DGRAM)
    proc = subprocess.Popen(
        [sys.executable, "-m", "vio_adapters.sim", "--world", "small_room", "--vehicle-id", "t2",
         "--zenoh-connect", loopback_endpoint(zport), "--truth-url", f"udpin://127.0.0.1:{uport}"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        deadline = time.monotonic() + 20.0
        lines = []
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            if "simulated VIO ready" in line or not line:
                break
        assert any("simulated VIO ready" in ln for ln in lines), lines
        proc.send_signal(signal.SIGUSR1)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10.0)
        assert proc.returncode == 0, out
        assert "no longer publishing" in out and "stopped after" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_bad_truth_url_refuses_to_start():
    proc = subprocess.run([sys.executable, "-m", "vio_adapters.sim", "--truth-url", "udpbcast://1.2.3.4:5"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60.0)
    assert proc.returncode == 2 and "refuses to start" in proc.stderr
