import os
import threading
import time
from multiprocessing.connection import Connection

import pytest

from monospheres_daemon.worker_link import WorkerLink, serve


def slow_echo(request):
    kind, value = request
    if kind == "sleep":
        time.sleep(value)
    elif kind == "exit":
        os._exit(3)
    return value


def echo_worker(conn: Connection) -> None:
    serve(conn, slow_echo)


class Collector:
    def __init__(self):
        self.replies = []
        self.down = []
        self.event = threading.Event()

    def reply(self, r):
        self.replies.append(r)
        self.event.set()

    def on_down(self, reason):
        self.down.append(reason)
        self.event.set()

    def wait(self, timeout=20.0):
        assert self.event.wait(timeout), "no reply or down report"
        self.event.clear()


@pytest.fixture
def link():
    c = Collector()
    wl = WorkerLink("echo", echo_worker, (), c.reply, c.on_down, hang_timeout_s=0.5)
    wl.start()
    yield wl, c
    pid = wl.pid
    wl.stop()
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_reply_and_latest_value_mailbox(link):
    wl, c = link
    wl.submit(("value", -1))
    c.wait()
    wl.submit(("sleep", 0.3))
    while wl.counters.sent < 2:
        time.sleep(0.005)
    for i in range(5):  # arrive while busy: only the newest survives
        wl.submit(("value", i))
    deadline = time.monotonic() + 20
    while len(c.replies) < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert c.replies == [-1, 0.3, 4]
    assert wl.counters.replaced >= 3
    assert not c.down


def test_hung_worker_detected_within_timeout(link):
    wl, c = link
    wl.submit(("value", 1))
    c.wait()
    t0 = time.monotonic()
    wl.submit(("sleep", 30.0))
    c.wait()
    assert "hung" in c.down[0]
    assert time.monotonic() - t0 < 1.5


def test_dead_worker_detected_and_restarted(link):
    wl, c = link
    wl.submit(("value", 1))
    c.wait()
    old_pid = wl.pid
    t0 = time.monotonic()
    wl.kill_for_test()
    c.wait()
    assert "exited" in c.down[0] or "pipe closed" in c.down[0]
    assert time.monotonic() - t0 < 1.0
    wl.restart()
    assert wl.pid != old_pid
    wl.submit(("value", 7))
    c.wait()
    assert c.replies[-1] == 7
    assert wl.counters.restarts == 1
