"""Telemetry out of the daemon: state, pose, map, path and events on zenoh, never blocking control.

The control loop only hands messages over (:meth:`TelemetryPublisher.offer`, a dictionary write under a
lock); a publisher thread encodes them and puts them on zenoh publishers declared with congestion control
DROP and a priority below the VIO input, so a slow or absent ground link drops telemetry instead of
stalling anything. State, pose, map and path are latest-value (an unsent one is replaced by the newer);
events are queued (the oldest are dropped beyond ``MAX_QUEUED_EVENTS``). :class:`RateGate` spaces the
offers at the configured rates.
"""

from __future__ import annotations

import collections
import logging
import threading
from typing import TYPE_CHECKING

from monospheres_daemon import wire
from monospheres_daemon.daemon_options import TelemetryRates
from monospheres_daemon.mapping.snapshot import MapSnapshot

if TYPE_CHECKING:
    import zenoh

log = logging.getLogger(__name__)

MAX_QUEUED_EVENTS = 200


class RateGate:
    """True at most once per ``period`` seconds of the time passed in."""

    def __init__(self, period: float) -> None:
        self.period = period
        self._next = -float("inf")

    def due(self, now: float) -> bool:
        if now < self._next:
            return False
        self._next = now + self.period
        return True


class TelemetryPublisher:
    """Publishes ``wire`` messages under ``monospheres/<vehicle_id>/telemetry/*`` from its own thread."""

    def __init__(self, session: zenoh.Session, keys: wire.WireKeys, rates: TelemetryRates) -> None:
        import zenoh

        self.rates = rates
        drop = zenoh.CongestionControl.DROP
        self._publishers = {
            "state": session.declare_publisher(keys.state, congestion_control=drop, priority=zenoh.Priority.DATA),
            "pose": session.declare_publisher(keys.pose, congestion_control=drop, priority=zenoh.Priority.DATA),
            "path": session.declare_publisher(keys.path, congestion_control=drop, priority=zenoh.Priority.DATA),
            "events": session.declare_publisher(keys.events, congestion_control=drop, priority=zenoh.Priority.DATA),
            "map": session.declare_publisher(keys.map, congestion_control=drop, priority=zenoh.Priority.DATA_LOW),
        }
        self._cv = threading.Condition()
        self._latest: dict[str, wire.Message] = {}
        self._events: collections.deque[wire.Event] = collections.deque(maxlen=MAX_QUEUED_EVENTS)
        self._stop = False
        self.sent = collections.Counter[str]()
        self.failed = collections.Counter[str]()
        self._thread = threading.Thread(target=self._run, name="telemetry", daemon=True)
        self._thread.start()

    def offer(self, kind: str, msg: wire.Message) -> None:
        """Hand ``msg`` to the publisher thread (``kind``: state, pose, map, path or events); never blocks long."""
        with self._cv:
            if kind == "events":
                assert isinstance(msg, wire.Event)
                self._events.append(msg)
            else:
                self._latest[kind] = msg
            self._cv.notify()

    def close(self) -> None:
        """Send what is pending, stop the thread and undeclare the publishers."""
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout=2.0)
        for pub in self._publishers.values():
            try:
                pub.undeclare()
            except Exception as e:  # the session may already be closed
                log.debug("undeclare failed: %s", e)

    def _run(self) -> None:
        while True:
            with self._cv:
                while not (self._latest or self._events or self._stop):
                    self._cv.wait()
                batch = list(self._latest.items()) + [("events", e) for e in self._events]
                self._latest.clear()
                self._events.clear()
                stop = self._stop
            for kind, msg in batch:
                self._put(kind, msg)
            if stop:
                return

    def _put(self, kind: str, msg: wire.Message) -> None:
        try:
            if isinstance(msg, MapSnapshot):
                payload = wire.encode(msg, max_obstacle_points=self.rates.map_max_obstacle_points)
            else:
                payload = wire.encode(msg)
            self._publishers[kind].put(payload)
            self.sent[kind] += 1
        except Exception as e:  # telemetry must never take the daemon down
            self.failed[kind] += 1
            if self.failed[kind] in (1, 10, 100) or self.failed[kind] % 1000 == 0:
                log.warning("telemetry %s not sent (%d failures): %s", kind, self.failed[kind], e)
