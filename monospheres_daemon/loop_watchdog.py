"""A watchdog thread for the daemon's control loop: emergency hold when the loop stops beating.

MAVSDK re-sends the last setpoint by itself (about 20 Hz) even when Python stalls, so the autopilot's
offboard-loss failsafe never sees a frozen daemon: a stale setpoint would keep flying. While armed (the
daemon streams offboard setpoints), the control loop calls :meth:`LoopWatchdog.beat` every tick; if no beat
arrives for ``stall_s`` seconds the thread calls ``on_stall(silence_s)`` once (the daemon's thread-safe
emergency hold) and waits for the next beat before it can fire again.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

log = logging.getLogger(__name__)


class LoopWatchdog:
    """Checks the control loop's heartbeat from its own thread (``clock``: monotonic seconds)."""

    def __init__(self, stall_s: float, on_stall: Callable[[float], None],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.stall_s = stall_s
        self._on_stall = on_stall
        self._clock = clock
        self._lock = threading.Lock()
        self._last_beat = clock()
        self._armed = False
        self._fired = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.trips = 0

    def beat(self, armed: bool) -> None:
        """Called by the control loop every tick; ``armed``: a stall would leave a stale setpoint flying."""
        with self._lock:
            self._last_beat = self._clock()
            self._armed = armed
            self._fired = False

    def check(self) -> float | None:
        """Fire ``on_stall`` if the armed loop has been silent longer than ``stall_s``; the silence (s) or None."""
        with self._lock:
            silence = self._clock() - self._last_beat
            if not self._armed or self._fired or silence <= self.stall_s:
                return None
            self._fired = True
            self.trips += 1
        log.error("control loop silent for %.2f s while streaming setpoints: emergency hold", silence)
        try:
            self._on_stall(silence)
        except Exception:
            log.exception("emergency hold failed")
        return silence

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="loop-watchdog", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def _run(self) -> None:
        period = min(self.stall_s / 4.0, 0.05)
        while not self._stop.wait(period):
            self.check()
