"""The SITL vehicle as its own process: started by the CLI entry, stopped cleanly by SIGTERM."""

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_process_streams_px4_heartbeats_and_stops_on_sigterm():
    port, truth_port = free_udp_port(), free_udp_port()
    companion = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    truth = mavutil.mavlink_connection(f"udpin:127.0.0.1:{truth_port}")
    proc = subprocess.Popen(
        [sys.executable, "-m", "monospheres_daemon.sim.sitl_vehicle", "--port", str(port), "--control-port", "0",
         "--truth-port", str(truth_port), "--start", "2", "3", "--yaw", "1.0", "--param", "COM_OF_LOSS_T=0.5"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        hb = companion.recv_match(type="HEARTBEAT", blocking=True, timeout=10.0)
        assert hb is not None and hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        pos = truth.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=5.0)
        assert pos is not None and (pos.x, pos.y) == pytest.approx((3.0, 2.0), abs=0.01)  # ENU (2, 3)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10.0)
        assert proc.returncode == 0, out
        assert "stopped" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        companion.close()
        truth.close()


def test_bad_parameter_is_a_configuration_error():
    proc = subprocess.run(
        [sys.executable, "-m", "monospheres_daemon.sim.sitl_vehicle", "--param", "NO_SUCH=1"],
        cwd=ROOT, capture_output=True, text=True, timeout=30.0,
    )
    assert proc.returncode == 2 and "NO_SUCH" in proc.stderr
