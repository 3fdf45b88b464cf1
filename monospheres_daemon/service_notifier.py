"""systemd service notifications (sd_notify): READY, WATCHDOG, STATUS and STOPPING datagrams.

Under a ``Type=notify`` unit systemd passes ``NOTIFY_SOCKET`` (a path, or ``@name`` for an abstract
socket) and, with ``WatchdogSec=``, ``WATCHDOG_USEC``. Outside systemd every method is a no-op, so the
daemon calls them unconditionally. Sends are non-blocking and never raise: a failed send is counted and
logged (at most once per ``LOG_PERIOD_S``).
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Callable, Mapping

log = logging.getLogger(__name__)

#: Shortest time between two log lines about failed sends [s].
LOG_PERIOD_S = 10.0


class ServiceNotifier:
    """Sends sd_notify messages to ``address``; ``address=None`` makes every call a no-op.

    ``watchdog_usec`` is systemd's watchdog timeout (``WATCHDOG_USEC``) or None when the watchdog is off.
    ``clock`` is a monotonic clock in seconds, used only to rate-limit watchdog pings.
    """

    def __init__(
        self,
        address: str | bytes | None,
        watchdog_usec: int | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._address = address
        self._watchdog_usec = watchdog_usec if watchdog_usec and watchdog_usec > 0 else None
        self._clock = clock
        self._socket: socket.socket | None = None
        self._last_ping: float | None = None
        self._last_log: float | None = None
        self.failed_sends = 0

    @classmethod
    def from_environment(
        cls, environ: Mapping[str, str] | None = None, clock: Callable[[], float] = time.monotonic
    ) -> ServiceNotifier:
        """The notifier systemd asked for through ``NOTIFY_SOCKET``, ``WATCHDOG_USEC`` and ``WATCHDOG_PID``.

        A watchdog meant for another process (``WATCHDOG_PID`` not ours) or a malformed
        ``WATCHDOG_USEC`` leaves the watchdog off, as ``sd_watchdog_enabled`` does.
        """
        env = os.environ if environ is None else environ
        raw = env.get("NOTIFY_SOCKET", "")
        address: str | bytes | None
        if not raw:
            address = None
        elif raw.startswith("@"):
            address = b"\0" + raw[1:].encode()
        elif raw.startswith("/"):
            address = raw
        else:
            log.warning("ignoring NOTIFY_SOCKET=%r: neither a path nor an abstract '@' socket", raw)
            address = None
        return cls(address, _watchdog_usec(env), clock)

    @property
    def enabled(self) -> bool:
        """True when running under systemd with a notify socket."""
        return self._address is not None

    @property
    def watchdog_interval_s(self) -> float | None:
        """How often to ping the watchdog [s]: half of ``WATCHDOG_USEC``; None when the watchdog is off."""
        if self._address is None or self._watchdog_usec is None:
            return None
        return self._watchdog_usec / 2e6

    def ready(self) -> bool:
        """Tell systemd start-up is complete (``READY=1``); True if a datagram was sent."""
        return self.notify("READY=1")

    def watchdog(self) -> bool:
        """Ping the watchdog (``WATCHDOG=1``), at most once per :attr:`watchdog_interval_s`.

        Cheap enough to call on every control-loop tick; True if a ping was sent.
        """
        interval = self.watchdog_interval_s
        if interval is None:
            return False
        now = self._clock()
        if self._last_ping is not None and now - self._last_ping < interval:
            return False
        if self.notify("WATCHDOG=1"):
            self._last_ping = now
            return True
        return False

    def status(self, text: str) -> bool:
        """Set the one-line status shown by ``systemctl status`` (``STATUS=...``)."""
        return self.notify("STATUS=" + " ".join(text.split()))

    def stopping(self) -> bool:
        """Tell systemd the service is shutting down (``STOPPING=1``)."""
        return self.notify("STOPPING=1")

    def notify(self, message: str) -> bool:
        """Send one raw sd_notify message (newline-separated ``KEY=VALUE`` lines); True if sent."""
        if self._address is None:
            return False
        try:
            if self._socket is None:
                self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._socket.setblocking(False)
            self._socket.sendto(message.encode(), self._address)
        except OSError as e:
            self.failed_sends += 1
            now = self._clock()
            if self._last_log is None or now - self._last_log >= LOG_PERIOD_S:
                self._last_log = now
                log.warning("sd_notify %r failed (%d failures so far): %s", message[:40], self.failed_sends, e)
            return False
        return True

    def close(self) -> None:
        """Close the socket (later calls reopen it)."""
        if self._socket is not None:
            self._socket.close()
            self._socket = None


def _watchdog_usec(env: Mapping[str, str]) -> int | None:
    raw_usec = env.get("WATCHDOG_USEC", "")
    if not raw_usec:
        return None
    pid = env.get("WATCHDOG_PID", "")
    if pid and pid != str(os.getpid()):
        return None
    try:
        usec = int(raw_usec)
    except ValueError:
        log.warning("ignoring malformed WATCHDOG_USEC=%r", raw_usec)
        return None
    return usec if usec > 0 else None
