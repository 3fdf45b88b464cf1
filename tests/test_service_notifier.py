import os
import socket
import uuid
from pathlib import Path

import pytest

from monospheres_daemon.service_notifier import ServiceNotifier


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def notify_socket(tmp_path: Path):
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    path = tmp_path / "notify"
    sock.bind(str(path))
    sock.settimeout(2.0)
    yield sock, str(path)
    sock.close()


def received(sock: socket.socket) -> list[str]:
    out = []
    sock.settimeout(0.2)
    try:
        while True:
            out.append(sock.recv(4096).decode())
    except TimeoutError:
        return out


def test_outside_systemd_every_call_is_a_no_op():
    n = ServiceNotifier.from_environment({})
    assert not n.enabled
    assert n.watchdog_interval_s is None
    assert [n.ready(), n.watchdog(), n.status("x"), n.stopping()] == [False] * 4
    assert n.failed_sends == 0


def test_ready_status_stopping_reach_the_socket(notify_socket):
    sock, path = notify_socket
    n = ServiceNotifier.from_environment({"NOTIFY_SOCKET": path})
    assert n.enabled
    assert n.ready() and n.status("exploring\n 12 spheres") and n.stopping()
    assert received(sock) == ["READY=1", "STATUS=exploring 12 spheres", "STOPPING=1"]
    n.close()


def test_watchdog_pings_at_half_the_timeout(notify_socket):
    sock, path = notify_socket
    clock = FakeClock()
    n = ServiceNotifier.from_environment({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "3000000"}, clock=clock)
    assert n.watchdog_interval_s == pytest.approx(1.5)
    ping_times = []
    for _ in range(200):  # a 50 Hz control loop for 4 s, calling watchdog() on every tick
        if n.watchdog():
            ping_times.append(clock.t)
        clock.t += 0.02
    assert received(sock) == ["WATCHDOG=1"] * len(ping_times)
    gaps = [b - a for a, b in zip(ping_times[:-1], ping_times[1:], strict=True)]
    assert len(gaps) >= 2
    assert all(1.5 - 1e-9 <= g <= 1.5 + 0.02 + 1e-9 for g in gaps)  # well inside systemd's 3 s timeout
    n.close()


def test_watchdog_messages_are_watchdog_1(notify_socket):
    sock, path = notify_socket
    clock = FakeClock()
    n = ServiceNotifier.from_environment({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000"}, clock=clock)
    assert n.watchdog()
    assert not n.watchdog()  # too soon
    clock.t += 0.5
    assert n.watchdog()
    assert received(sock) == ["WATCHDOG=1", "WATCHDOG=1"]
    n.close()


def test_abstract_socket_address():
    name = f"monospheres-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    try:
        n = ServiceNotifier.from_environment({"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "2000000"})
        assert n.ready() and n.watchdog()
        assert received(sock) == ["READY=1", "WATCHDOG=1"]
        n.close()
    finally:
        sock.close()


@pytest.mark.parametrize(
    ("env", "interval"),
    [
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())}, 1.0),
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid() + 1)}, None),  # meant for another process
        ({"WATCHDOG_USEC": "soon"}, None),
        ({"WATCHDOG_USEC": "0"}, None),
        ({}, None),
    ],
)
def test_watchdog_environment(notify_socket, env, interval):
    _, path = notify_socket
    n = ServiceNotifier.from_environment({"NOTIFY_SOCKET": path, **env})
    assert n.watchdog_interval_s == interval
    assert n.watchdog() is (interval is not None)
    n.close()


def test_relative_notify_socket_is_ignored():
    assert not ServiceNotifier.from_environment({"NOTIFY_SOCKET": "notify"}).enabled


def test_a_missing_socket_is_counted_not_raised(tmp_path: Path):
    n = ServiceNotifier.from_environment({"NOTIFY_SOCKET": str(tmp_path / "gone"), "WATCHDOG_USEC": "1000000"})
    assert not n.ready()
    assert not n.watchdog()
    assert n.failed_sends == 2
    n.close()
