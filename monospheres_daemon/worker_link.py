"""The parent side of one worker process: a latest-value mailbox, replies, liveness and restarts.

A worker is a process that answers one request at a time. The parent never queues requests: while the
worker is busy, a new request replaces the pending one (the newest VIO frame wins, stale ones are
dropped and counted). One thread per link does the blocking pipe I/O, so pickling a large map never
blocks the asyncio loop; replies reach the caller through ``on_reply`` (called on that thread; the
daemon hands them to its loop with ``call_soon_threadsafe``).

Liveness: the worker is *down* when its process exits, and *hung* when a request stays unanswered
longer than ``hang_timeout_s``. Either is reported through ``on_down`` and the link stops; the
supervisor decides whether to :meth:`restart`.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

log = logging.getLogger(__name__)

WorkerTarget = Callable[..., None]


@dataclass
class LinkCounters:
    """What happened on a link (for telemetry and the benchmark)."""

    sent: int = 0
    replies: int = 0
    replaced: int = 0
    restarts: int = 0


class WorkerLink:
    """Runs ``target(conn, *args)`` in a spawned process and exchanges request/reply pairs with it."""

    def __init__(
        self,
        name: str,
        target: WorkerTarget,
        args: tuple[Any, ...],
        on_reply: Callable[[Any], None],
        on_down: Callable[[str], None],
        hang_timeout_s: float = 1.0,
        startup_timeout_s: float = 30.0,
    ) -> None:
        self.name = name
        self._target = target
        self._args = args
        self._on_reply = on_reply
        self._on_down = on_down
        self.hang_timeout_s = hang_timeout_s
        self.startup_timeout_s = startup_timeout_s
        self.counters = LinkCounters()
        self._ctx = mp.get_context("spawn")
        self._cv = threading.Condition()
        self._pending: Any = None
        self._has_pending = False
        self._stop = False
        self._process: mp.process.BaseProcess | None = None
        self._conn: Connection | None = None
        self._thread: threading.Thread | None = None
        self._down_reported = False

    @property
    def pid(self) -> int | None:
        return self._process.pid if self._process is not None else None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive() and not self._down_reported

    def start(self) -> None:
        parent, child = self._ctx.Pipe(duplex=True)
        env_before = os.environ.get("OPENBLAS_NUM_THREADS")
        os.environ["OPENBLAS_NUM_THREADS"] = "1"  # one BLAS thread per worker (3.5x faster on 2 cores)
        try:
            self._process = self._ctx.Process(
                target=self._target, args=(child, *self._args), name=f"monospheres-{self.name}", daemon=True
            )
            self._process.start()
        finally:
            if env_before is None:
                os.environ.pop("OPENBLAS_NUM_THREADS", None)
            else:
                os.environ["OPENBLAS_NUM_THREADS"] = env_before
        child.close()
        self._conn = parent
        self._stop = False
        self._down_reported = False
        self._thread = threading.Thread(target=self._run, name=f"link-{self.name}", daemon=True)
        self._thread.start()

    def submit(self, request: Any) -> None:
        """Queue ``request``; it replaces a request that is still waiting to be sent."""
        with self._cv:
            if self._has_pending:
                self.counters.replaced += 1
            self._pending = request
            self._has_pending = True
            self._cv.notify()

    def stop(self, timeout_s: float = 3.0) -> None:
        """Ask the worker to exit, then terminate and kill it by PID if it does not."""
        with self._cv:
            self._stop = True
            self._cv.notify()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
        proc = self._process
        if proc is not None and proc.is_alive():
            proc.terminate()
            proc.join(timeout_s)
            if proc.is_alive():
                proc.kill()
                proc.join(timeout_s)
        if self._conn is not None:
            self._conn.close()
        self._conn = None

    def restart(self) -> None:
        self.stop()
        self.counters.restarts += 1
        with self._cv:
            self._has_pending = False
            self._pending = None
        self.start()

    def kill_for_test(self) -> None:
        """SIGKILL the worker process (tests and fault injection)."""
        if self._process is not None and self._process.pid is not None:
            os.kill(self._process.pid, 9)

    def _report_down(self, reason: str) -> None:
        if not self._down_reported:
            self._down_reported = True
            log.warning("worker %s down: %s", self.name, reason)
            self._on_down(reason)

    def _run(self) -> None:
        conn, proc = self._conn, self._process
        assert conn is not None and proc is not None
        if not self._wait_ready(conn, proc):
            return
        while True:
            with self._cv:
                while not self._has_pending and not self._stop:
                    self._cv.wait(timeout=0.1)
                    if not proc.is_alive():
                        self._report_down(f"process exited with code {proc.exitcode}")
                        return
                if self._stop:
                    with contextlib.suppress(OSError, EOFError):
                        conn.send(None)
                    return
                request, self._pending, self._has_pending = self._pending, None, False
            try:
                conn.send(request)
                self.counters.sent += 1
                sent_at = time.monotonic()
                while not conn.poll(0.05):
                    if self._stop:
                        return
                    if not proc.is_alive():
                        self._report_down(f"process exited with code {proc.exitcode}")
                        return
                    if time.monotonic() - sent_at > self.hang_timeout_s:
                        self._report_down(f"no reply within {self.hang_timeout_s:.1f} s (hung)")
                        return
                reply = conn.recv()
            except (OSError, EOFError) as e:
                self._report_down(f"pipe closed: {e!r}")
                return
            self.counters.replies += 1
            self._on_reply(reply)

    def _wait_ready(self, conn: Connection, proc: mp.process.BaseProcess) -> bool:
        deadline = time.monotonic() + self.startup_timeout_s
        while time.monotonic() < deadline:
            if self._stop:
                return False
            try:
                if conn.poll(0.05):
                    hello = conn.recv()
                    if hello == "ready":
                        return True
                    self._report_down(f"unexpected start message {hello!r}")
                    return False
            except (OSError, EOFError) as e:
                self._report_down(f"pipe closed during start: {e!r}")
                return False
            if not proc.is_alive():
                self._report_down(f"process exited during start with code {proc.exitcode}")
                return False
        self._report_down(f"not ready within {self.startup_timeout_s:.0f} s")
        return False


def serve(conn: Connection, handle: Callable[[Any], Any]) -> None:
    """Worker-side loop: announce readiness, then answer requests until ``None`` or a closed pipe."""
    conn.send("ready")
    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):
            return
        if request is None:
            return
        conn.send(handle(request))
