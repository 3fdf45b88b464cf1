"""Start, watch and restart the adapter's child processes (OpenVINS, zenoh-bridge-ros2dds).

Each child runs in its own process group; its stdout and stderr go line by line to the adapter's log. A child
that exits is restarted after a back-off that doubles from ``restart_delay`` up to ``max_restart_delay`` and
resets once the child has run for ``max_restart_delay``. :meth:`Supervisor.stop` ends every child by its PID
(SIGTERM to its group, SIGKILL after ``stop_timeout``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import subprocess
import threading
from collections.abc import Sequence
from dataclasses import dataclass

from vio_adapters.options import SupervisorOptions

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ChildSpec:
    name: str
    argv: tuple[str, ...]


class Backoff:
    """Restart delays (s): ``initial`` doubling to ``maximum``; a run of ``maximum`` seconds resets it."""

    def __init__(self, initial: float, maximum: float) -> None:
        self.initial = initial
        self.maximum = maximum
        self.delay = initial

    def after_exit(self, ran_for: float) -> float:
        """The delay before the next start, given how long the last run lasted (s)."""
        if ran_for >= self.maximum:
            self.delay = self.initial
        delay = self.delay
        self.delay = min(self.delay * 2, self.maximum)
        return delay


class _Child:
    def __init__(self, spec: ChildSpec, backoff: Backoff) -> None:
        self.spec = spec
        self.backoff = backoff
        self.process: subprocess.Popen[bytes] | None = None
        self.started_at = 0.0
        self.restart_at: float | None = 0.0
        self.reader: threading.Thread | None = None


class Supervisor:
    """Keeps the configured children running; call :meth:`poll` regularly with the current time (s)."""

    def __init__(self, children: Sequence[ChildSpec], options: SupervisorOptions) -> None:
        self.options = options
        self._children = [_Child(c, Backoff(options.restart_delay, options.max_restart_delay)) for c in children]

    @staticmethod
    def from_options(options: SupervisorOptions) -> Supervisor:
        specs = [
            ChildSpec(name, argv)
            for name, argv in (("openvins", options.openvins_command), ("zenoh-bridge", options.bridge_command))
            if argv
        ]
        return Supervisor(specs, options)

    @property
    def pids(self) -> dict[str, int]:
        return {c.spec.name: c.process.pid for c in self._children if c.process is not None}

    def poll(self, now: float) -> None:
        """Start children that are due and schedule restarts of the ones that exited."""
        for child in self._children:
            if child.process is not None:
                code = child.process.poll()
                if code is None:
                    continue
                if child.reader is not None:
                    child.reader.join(timeout=1.0)
                delay = child.backoff.after_exit(now - child.started_at)
                log.warning("%s exited with code %s; restarting in %.1f s", child.spec.name, code, delay)
                child.process = None
                child.restart_at = now + delay
            if child.restart_at is not None and now >= child.restart_at:
                self._start(child, now)

    def _start(self, child: _Child, now: float) -> None:
        try:
            child.process = subprocess.Popen(
                child.spec.argv,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        except OSError as e:
            delay = child.backoff.after_exit(0.0)
            log.error("cannot start %s (%s): %s; retrying in %.1f s", child.spec.name, child.spec.argv[0], e, delay)
            child.restart_at = now + delay
            return
        log.info("started %s (pid %d): %s", child.spec.name, child.process.pid, " ".join(child.spec.argv))
        child.started_at = now
        child.restart_at = None
        child.reader = threading.Thread(target=_forward_output, args=(child.spec.name, child.process), daemon=True)
        child.reader.start()

    def stop(self) -> None:
        """Stop every child: SIGTERM to its process group, SIGKILL after ``stop_timeout``."""
        for child in self._children:
            child.restart_at = None
            proc = child.process
            if proc is None:
                continue
            if proc.poll() is None:
                _signal_group(proc.pid, signal.SIGTERM)
                try:
                    proc.wait(timeout=self.options.stop_timeout)
                except subprocess.TimeoutExpired:
                    log.warning("%s (pid %d) ignored SIGTERM; killing it", child.spec.name, proc.pid)
                    _signal_group(proc.pid, signal.SIGKILL)
                    proc.wait()
            if child.reader is not None:
                child.reader.join(timeout=1.0)
            child.process = None


def _signal_group(pid: int, sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(pid, sig)  # the child leads its own session: its group id is its pid


def _forward_output(name: str, proc: subprocess.Popen[bytes]) -> None:
    child_log = logging.getLogger(f"{__name__}.{name}")
    assert proc.stdout is not None
    for line in proc.stdout:
        child_log.info("%s", line.decode("utf-8", "replace").rstrip())
    proc.stdout.close()
