"""The OpenVINS adapter process: OpenVINS topics (via zenoh-bridge-ros2dds) in, monospheres VIO messages out.

    python -m vio_adapters.openvins --config my.yaml [--calibration kalibr_imucam_chain.yaml] [--vehicle-id uav1]
    monospheres vio openvins ...   (the same)

The zenoh shell around :class:`OpenVinsFrameAssembler`: subscribes to the CDR topics
(``<key_prefix>/ov_msckf/odomimu``, ``.../points_slam``, ``.../points_msckf``), publishes
``monospheres/<vehicle_id>/vio/odometry``, ``vio/points`` and ``vio/status``, and optionally supervises the
OpenVINS and bridge processes. Zenoh callbacks only enqueue; one loop thread decodes, assembles and publishes.
"""

from __future__ import annotations

import argparse
import logging
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType

import zenoh

from monospheres_daemon import wire
from monospheres_daemon.config import load_settings
from monospheres_daemon.options import ConfigError
from monospheres_daemon.service_notifier import ServiceNotifier
from monospheres_daemon.zenoh_config import ADAPTER_CONFIG, load_config
from vio_adapters.calibration import CalibrationError, CameraCalibration, load_kalibr
from vio_adapters.openvins_assembler import (
    CLOUD_TYPE,
    ODOMETRY_TYPE,
    CdrError,
    OpenVinsFrameAssembler,
    deserialize_cdr,
    topic_key,
)
from vio_adapters.options import VioAdapterOptions
from vio_adapters.supervisor import Supervisor

log = logging.getLogger("vio_adapters.openvins")

_QUEUE_SIZE = 256


class OpenVinsAdapter:
    """Subscribes to the OpenVINS keys on ``session`` and republishes as wire messages for ``vehicle_id``.

    ``clock`` gives the receive time (s, monotonic). Call :meth:`step` in a loop (or :meth:`run`).
    """

    def __init__(
        self,
        session: zenoh.Session,
        options: VioAdapterOptions,
        calibration: CameraCalibration,
        vehicle_id: str,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.session = session
        self.options = options
        self.clock = clock
        self.keys = wire.keys(vehicle_id)
        self.drops = wire.DropCounter(log, options.drop_log_interval)
        self.assembler = OpenVinsFrameAssembler(options.openvins, calibration, self.drops)
        self.frames_published = 0
        self._inbox: queue.Queue[tuple[str, bytes, float]] = queue.Queue(maxsize=_QUEUE_SIZE)
        self._overflow = 0
        ov = options.openvins
        self._topics = {topic_key(ov.key_prefix, ov.odometry_topic): ov.odometry_topic}
        self._topics.update({topic_key(ov.key_prefix, t): t for t in ov.cloud_topics})
        self._subscribers: list[zenoh.Subscriber] = []
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._last_status: wire.VioStatus | None = None
        self._last_status_at = -float("inf")

    def start(self) -> None:
        for key in (self.keys.odometry, self.keys.points, self.keys.status):
            self._publishers[key] = self.session.declare_publisher(key)
        for key in self._topics:
            self._subscribers.append(self.session.declare_subscriber(key, self._on_sample))
        log.info("reading %s; publishing under %s", ", ".join(self._topics), self.keys.root)

    def _on_sample(self, sample: zenoh.Sample) -> None:  # zenoh thread: enqueue only
        try:
            self._inbox.put_nowait((str(sample.key_expr), sample.payload.to_bytes(), self.clock()))
        except queue.Full:
            self._overflow += 1

    def step(self, timeout: float) -> None:
        """Handle the queued inputs (waiting up to ``timeout`` s for the first), then publish what is ready."""
        try:
            item: tuple[str, bytes, float] | None = self._inbox.get(timeout=timeout)
        except queue.Empty:
            item = None
        while item is not None:
            self._handle(*item)
            try:
                item = self._inbox.get_nowait()
            except queue.Empty:
                item = None
        now = self.clock()
        if self._overflow:
            n, self._overflow = self._overflow, 0
            self.drops.drop("inbox", "queue_full", f"{n} samples arrived faster than they were handled", now)
        for frame in self.assembler.poll(now):
            self._publishers[self.keys.points].put(wire.encode(frame))
            self.frames_published += 1
        status = self.assembler.status(now)
        changed = self._last_status is None or status.status != self._last_status.status
        if changed or now - self._last_status_at >= self.options.status_period:
            if changed:
                log.info("tracking %s: %s", status.status.name, status.message)
            self._publishers[self.keys.status].put(wire.encode(status))
            self._last_status, self._last_status_at = status, now

    def _handle(self, key: str, payload: bytes, now: float) -> None:
        topic = self._topics.get(key)
        if topic is None:
            self.drops.drop(key, "unknown_topic", "sample on a key this adapter did not subscribe to", now)
            return
        is_odometry = topic == self.options.openvins.odometry_topic
        try:
            msg = deserialize_cdr(payload, ODOMETRY_TYPE if is_odometry else CLOUD_TYPE)
        except CdrError as e:
            self.drops.drop(topic, "bad_cdr", str(e), now)
            return
        if is_odometry:
            odom = self.assembler.feed_odometry(msg, now)
            if odom is not None:
                self._publishers[self.keys.odometry].put(wire.encode(odom))
        else:
            self.assembler.feed_cloud(topic, msg, now)

    def run(self, stop: threading.Event, supervisor: Supervisor | None = None,
            notifier: ServiceNotifier | None = None) -> None:
        """Step until ``stop``; under systemd, READY once started and a WATCHDOG ping from every step."""
        if notifier is not None:
            notifier.ready()
        while not stop.is_set():
            self.step(timeout=0.02)
            if supervisor is not None:
                supervisor.poll(self.clock())
            if notifier is not None:
                notifier.watchdog()
        if notifier is not None:
            notifier.stopping()

    def close(self) -> None:
        for sub in self._subscribers:
            sub.undeclare()
        for pub in self._publishers.values():
            pub.undeclare()
        self._subscribers.clear()
        self._publishers.clear()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, help="settings file overlaid on config/default.yaml (vio: section)")
    parser.add_argument("--calibration", type=Path, help="kalibr_imucam_chain.yaml (overrides the setting)")
    parser.add_argument("--zenoh-config", type=Path, default=ADAPTER_CONFIG, help="zenoh json5 session config")
    parser.add_argument("--connect", nargs="*", help="zenoh endpoints to connect to (replace the config's)")
    parser.add_argument("--vehicle-id", default=wire.DEFAULT_VEHICLE_ID, help="publish under monospheres/<id>/")


def prepare(args: argparse.Namespace) -> tuple[VioAdapterOptions, CameraCalibration, zenoh.Config]:
    """Settings, calibration and zenoh config, or a :class:`ValueError` with the reason the adapter refuses."""
    settings = load_settings(args.config)
    options = settings.vio
    path = args.calibration or (Path(options.openvins.calibration) if options.openvins.calibration else None)
    if path is None:
        raise ValueError("no calibration: set vio.openvins.calibration or pass --calibration kalibr_imucam_chain.yaml")
    calibration = load_kalibr(path, options.openvins.camera)
    wire.keys(args.vehicle_id)
    conf = load_config(args.zenoh_config, connect=args.connect)
    return options, calibration, conf


def run(args: argparse.Namespace) -> int:
    try:
        options, calibration, conf = prepare(args)
    except (ValueError, ConfigError, CalibrationError) as e:
        log.error("OpenVINS adapter refuses to start: %s", e)
        return 2
    stop = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        log.info("signal %d: stopping", signum)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    supervisor = Supervisor.from_options(options.supervisor)
    session = zenoh.open(conf)
    adapter = OpenVinsAdapter(session, options, calibration, args.vehicle_id)
    try:
        adapter.start()
        adapter.run(stop, supervisor, ServiceNotifier.from_environment())
    finally:
        supervisor.stop()
        adapter.close()
        session.close()
    log.info("stopped after %d frames; drops: %s", adapter.frames_published, adapter.drops.counts or "none")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vio_adapters.openvins", description=__doc__.splitlines()[0])
    add_arguments(parser)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
