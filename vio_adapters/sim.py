"""The simulated VIO adapter process: a SITL vehicle's true pose (MAVLink) in, monospheres VIO messages out.

    python -m vio_adapters.sim --world small_room --seed 0 --vehicle-id uav1 \\
        --zenoh-connect tcp/127.0.0.1:7447 --truth-url udpin://127.0.0.1:14560
    monospheres vio sim ...   (the same)

It listens for LOCAL_POSITION_NED + ATTITUDE_QUATERNION on the truth link (the project's SITL vehicle sends them
every physics step to port 14560; a PX4 SITL's MAVLink instance can stream the same messages), runs
:class:`SparseVioSensor` through :class:`SimVio` and publishes ``vio/points``, ``vio/odometry`` and
``vio/status`` on a zenoh session with multicast scouting off and explicit endpoints. It logs
``simulated VIO ready`` once the session and the socket are up.

Fault injection for tests: ``--stop-after S`` stops publishing S seconds after the first truth sample;
SIGUSR1 stops publishing, SIGUSR2 resumes it (the process stays alive and keeps reading the truth link).
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import math
import os
import select
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any

import zenoh

os.environ["MAVLINK20"] = "1"  # before the first import of mavutil: MAVLink 2 dialect

from pymavlink import mavutil

from monospheres_daemon import wire
from monospheres_daemon.config import load_settings
from monospheres_daemon.options import ConfigError
from monospheres_daemon.sim.options import camera_model
from monospheres_daemon.sim.sensor import SparseVioSensor
from monospheres_daemon.sim.world import load_world
from monospheres_daemon.zenoh_config import DEFAULT_ENDPOINT, session_config
from vio_adapters.truth_vio import SimVio, SimVioOutput

log = logging.getLogger("vio_adapters.sim")
mav = mavutil.mavlink

READY_LINE = "simulated VIO ready"
DEFAULT_TRUTH_URL = "udpin://127.0.0.1:14560"


def parse_truth_url(url: str) -> tuple[str, int]:
    """``udpin://HOST:PORT`` -> (host, port). Only listening UDP on a unicast address is accepted.

    Raises:
        ValueError: another scheme, a missing port, or a multicast / broadcast address.
    """
    scheme, sep, rest = url.partition("://")
    host, colon, port_text = rest.rpartition(":")
    if scheme != "udpin" or not sep or not colon or not port_text.isdigit():
        raise ValueError(f"truth URL must look like udpin://127.0.0.1:14560, got {url!r}")
    port = int(port_text)
    try:
        address = ipaddress.ip_address(host or "127.0.0.1")
    except ValueError:
        raise ValueError(f"truth URL host must be an IP address, got {host!r}") from None
    if address.is_multicast or str(address) == "255.255.255.255" or not 0 < port < 65536:
        raise ValueError(f"truth URL {url!r}: multicast, broadcast and port 0 are not allowed")
    return str(address), port


class TruthLink:
    """A UDP socket listening for the autopilot's MAVLink stream; each datagram is parsed on its own."""

    def __init__(self, host: str, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.bad_datagrams = 0
        self._parser = _parser()

    def wait(self, timeout: float) -> bool:
        readable, _, _ = select.select([self.sock], [], [], max(timeout, 0.0))
        return bool(readable)

    def receive(self, limit: int = 2000) -> list[Any]:
        """The MAVLink messages of every datagram waiting (at most ``limit`` datagrams)."""
        out: list[Any] = []
        for _ in range(limit):
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                break
            try:
                out.extend(self._parser.parse_buffer(data) or [])
            except Exception as e:  # a corrupt datagram: count it and go on with the next
                log.debug("bad MAVLink datagram: %r", e)
                self.bad_datagrams += 1
            if self._parser.buf_len() > 0:
                self.bad_datagrams += 1
                self._parser = _parser()
        return out

    def close(self) -> None:
        self.sock.close()


def _parser() -> Any:
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    return parser


class SimVioAdapter:
    """The I/O shell: truth link -> :class:`SimVio` -> zenoh publishers of ``vehicle_id``'s VIO keys."""

    def __init__(
        self,
        core: SimVio,
        link: TruthLink,
        session: zenoh.Session,
        vehicle_id: str,
        stop_after: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.core = core
        self.link = link
        self.keys = wire.keys(vehicle_id)
        self.clock = clock
        self.stop_after = stop_after
        self.publishing = threading.Event()
        self.publishing.set()
        self.published = {"odometry": 0, "frames": 0, "status": 0}
        self._first_sample_at = math.nan
        self._pub = {
            "odometry": session.declare_publisher(self.keys.odometry, express=True),
            "frames": session.declare_publisher(self.keys.points),
            "status": session.declare_publisher(self.keys.status, express=True),
        }

    def step(self, timeout: float = 0.01) -> None:
        """Wait up to ``timeout`` s for truth data, feed it to the core and publish what it produces."""
        if self.link.wait(timeout):
            for msg in self.link.receive():
                self._feed(msg, self.clock())
        now = self.clock()
        out = self.core.step(now)
        if self.core.latest is not None and math.isnan(self._first_sample_at):
            self._first_sample_at = now
        if self.stop_after is not None and now - self._first_sample_at >= self.stop_after and self.publishing.is_set():
            log.warning("--stop-after %.1f s reached: no longer publishing", self.stop_after)
            self.publishing.clear()
        if self.publishing.is_set():
            self._publish(out)

    def _feed(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            self.core.on_local_position(msg.time_boot_ms, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), now)
        elif kind == "ATTITUDE_QUATERNION":
            self.core.on_attitude(msg.time_boot_ms, (msg.q1, msg.q2, msg.q3, msg.q4),
                                  (msg.rollspeed, msg.pitchspeed, msg.yawspeed), now)

    def _publish(self, out: SimVioOutput) -> None:
        for odom in out.odometry:
            self._put("odometry", odom)
        if out.frame is not None:
            self._put("frames", out.frame)
        if out.status is not None:
            self._put("status", out.status)

    def _put(self, what: str, msg: wire.Message) -> None:
        try:
            payload = wire.encode(msg)
        except ValueError as e:  # above a wire cap: the daemon would refuse it
            self.core.dropped[f"unencodable_{what}"] += 1
            log.warning("not publishing a %s message: %s", what, e)
            return
        self._pub[what].put(payload)
        self.published[what] += 1

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            self.step()

    def close(self) -> None:
        for pub in self._pub.values():
            pub.undeclare()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, help="settings file overlaid on config/default.yaml (sim: section)")
    parser.add_argument("--world", help="world name or file (default: sim.world)")
    parser.add_argument("--seed", type=int, help="landmark and noise seed (default: sim.seed)")
    parser.add_argument("--vehicle-id", default=wire.DEFAULT_VEHICLE_ID, help="publish under monospheres/<id>/")
    parser.add_argument("--zenoh-connect", "--connect", nargs="*", default=[DEFAULT_ENDPOINT], metavar="ENDPOINT",
                        help=f"zenoh endpoints to connect to (default {DEFAULT_ENDPOINT}, the daemon)")
    parser.add_argument("--zenoh-listen", "--listen", nargs="*", default=[], metavar="ENDPOINT",
                        help="zenoh endpoints to listen on (default none)")
    parser.add_argument("--truth-url", default=DEFAULT_TRUTH_URL,
                        help=f"MAVLink truth stream to listen on (default {DEFAULT_TRUTH_URL})")
    parser.add_argument("--lost-timeout", type=float, default=1.0, help="no truth for this long: LOST [s]")
    parser.add_argument("--stop-after", type=float, help="fault injection: stop publishing this long after the "
                                                         "first truth sample [s]")


def run(args: argparse.Namespace) -> int:
    try:
        settings = load_settings(args.config)
        host, port = parse_truth_url(args.truth_url)
        wire.keys(args.vehicle_id)
        world = load_world(args.world or settings.sim.world)
        conf = session_config("peer", listen=args.zenoh_listen, connect=args.zenoh_connect)
    except (ValueError, ConfigError) as e:
        log.error("simulated VIO adapter refuses to start: %s", e)
        return 2
    sim = settings.sim
    seed = sim.seed if args.seed is None else args.seed
    sensor = SparseVioSensor(world, camera_model(sim.camera), sim.sensor, seed=seed)
    core = SimVio(sensor, sim.frame_rate, sim.sensor.odometry_rate, lost_timeout=args.lost_timeout)
    stop = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        if signum == signal.SIGUSR1:
            log.warning("SIGUSR1: no longer publishing")
            adapter.publishing.clear()
        elif signum == signal.SIGUSR2:
            log.warning("SIGUSR2: publishing again")
            adapter.publishing.set()
        else:
            stop.set()

    try:
        link = TruthLink(host, port)
    except OSError as e:
        log.error("simulated VIO adapter cannot listen on %s:%d: %s", host, port, e.strerror)
        return 2
    session = zenoh.open(conf)
    adapter = SimVioAdapter(core, link, session, args.vehicle_id, stop_after=args.stop_after)
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1, signal.SIGUSR2):
        signal.signal(sig, on_signal)
    log.info("%s: world %s (%d landmarks), truth on udp %s:%d, publishing under %s", READY_LINE, world.name,
             len(sensor.landmarks), host, port, adapter.keys.root)
    try:
        adapter.run(stop)
    finally:
        adapter.close()
        session.close()
        link.close()
    log.info("stopped after %d truth samples: published %s; dropped %s; bad datagrams %d", core.samples,
             adapter.published, dict(core.dropped) or "none", link.bad_datagrams)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vio_adapters.sim", description=__doc__.splitlines()[0])
    add_arguments(parser)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
