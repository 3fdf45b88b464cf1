"""Child processes that are started together, waited for, and always stopped by PID.

Each child runs in its own session (its PID is its process-group id), with stdout and stderr appended to
``<log_dir>/<name>.log``. Readiness is a regular expression on that log. :meth:`ProcessGroup.stop` sends
SIGTERM to the child (so it can stop its own workers in order), waits, then SIGKILLs the child's process group
and every descendant recorded by PID (a worker that left the group is still found through psutil).
:meth:`ProcessGroup.stop_all` stops the children in reverse start order; the group is a context manager, so
nothing is left running when the caller fails.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import signal
import socket
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import psutil

log = logging.getLogger(__name__)


class ChildStartError(RuntimeError):
    """A child exited or did not become ready; the message names it and ends with its log's last lines."""


@dataclass
class Child:
    """One started process."""

    name: str
    argv: tuple[str, ...]
    proc: subprocess.Popen[bytes]
    log_path: Path
    started_at: float
    _log_file: IO[bytes] | None = field(default=None, repr=False)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def log_tail(self, lines: int = 20) -> str:
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])


class ProcessGroup:
    """Starts named children with their output in ``log_dir``; stops them all on exit."""

    def __init__(self, log_dir: Path, env: Mapping[str, str] | None = None, stop_timeout: float = 5.0) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = dict(os.environ if env is None else env)
        self.stop_timeout = stop_timeout
        self.children: dict[str, Child] = {}
        #: Every process ever seen in a child's tree (PID -> create time), for the final check.
        self.seen: dict[int, float] = {}

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()

    def start(self, name: str, argv: Sequence[str], env: Mapping[str, str] | None = None,
              cwd: Path | None = None) -> Child:
        """Start ``argv`` as ``name`` (a name not running already)."""
        if name in self.children and self.children[name].alive():
            raise ValueError(f"{name} is already running (pid {self.children[name].pid})")
        log_path = self.log_dir / f"{name}.log"
        log_file = log_path.open("ab")
        proc = subprocess.Popen(
            list(argv), stdin=subprocess.DEVNULL, stdout=log_file, stderr=subprocess.STDOUT,
            env={**self.env, **(env or {})}, cwd=cwd, start_new_session=True,
        )
        child = Child(name, tuple(argv), proc, log_path, time.monotonic(), log_file)
        self.children[name] = child
        self._remember([proc.pid])
        log.debug("started %s (pid %d): %s", name, proc.pid, " ".join(argv))
        return child

    def wait_ready(self, name: str, pattern: str, timeout: float) -> None:
        """Wait until the child's log matches ``pattern``.

        Raises:
            ChildStartError: the child exited first or ``timeout`` s passed.
        """
        child = self.children[name]
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while True:
            with contextlib.suppress(OSError):
                if regex.search(child.log_path.read_text(errors="replace")):
                    return
            if not child.alive():
                raise ChildStartError(f"{name} exited with {child.proc.returncode} before it was ready:\n"
                                      f"{child.log_tail()}")
            if time.monotonic() > deadline:
                raise ChildStartError(f"{name} not ready after {timeout:.0f} s:\n{child.log_tail()}")
            time.sleep(0.05)

    def descendants(self, name: str) -> list[psutil.Process]:
        """The child's running descendants (remembered in :attr:`seen`)."""
        try:
            found = psutil.Process(self.children[name].pid).children(recursive=True)
        except psutil.Error:
            return []
        self._remember([p.pid for p in found])
        return found

    def _remember(self, pids: list[int]) -> None:
        for pid in pids:
            with contextlib.suppress(psutil.Error):
                self.seen.setdefault(pid, psutil.Process(pid).create_time())

    def signal(self, name: str, sig: signal.Signals) -> None:
        """Send ``sig`` to the child itself (not its group)."""
        child = self.children[name]
        if child.alive():
            os.kill(child.pid, sig)

    def stop(self, name: str, timeout: float | None = None) -> int | None:
        """SIGTERM the child (it stops its own children), then SIGKILL its group and every descendant still
        running after ``timeout`` s; returns the child's exit code."""
        child = self.children[name]
        timeout = self.stop_timeout if timeout is None else timeout
        tree = self.descendants(name)
        if child.alive():
            with contextlib.suppress(ProcessLookupError):
                os.kill(child.pid, signal.SIGTERM)
            try:
                child.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                log.warning("%s (pid %d) ignored SIGTERM for %.1f s: SIGKILL", name, child.pid, timeout)
        _signal_group(child.pid, signal.SIGKILL)
        for p in tree:  # a descendant that moved to its own session is not in the group
            with contextlib.suppress(psutil.Error):
                p.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            child.proc.wait(timeout)
        psutil.wait_procs(tree, timeout=timeout)
        if child._log_file is not None:
            child._log_file.close()
            child._log_file = None
        return child.proc.returncode

    def stop_all(self, timeout: float | None = None) -> dict[str, int | None]:
        """Stop every child, last started first; returns their exit codes."""
        return {name: self.stop(name, timeout) for name in reversed(list(self.children))}

    def running_pids(self) -> list[int]:
        """Remembered processes that still run (same PID and start time, zombies excluded)."""
        out = []
        for pid, created in sorted(self.seen.items()):
            with contextlib.suppress(psutil.Error):
                p = psutil.Process(pid)
                if p.create_time() == created and p.status() != psutil.STATUS_ZOMBIE:
                    out.append(pid)
        return out


def _signal_group(pid: int, sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pid, sig)


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port on 127.0.0.1 that is free now (``socket.SOCK_STREAM`` for TCP, ``SOCK_DGRAM`` for UDP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
