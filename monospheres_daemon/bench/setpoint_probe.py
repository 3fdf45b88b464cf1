"""The SITL vehicle with a setpoint log: ``monospheres sitl`` that also records when each setpoint arrived.

    python -m monospheres_daemon.bench.setpoint_probe --arrivals FILE.npy [monospheres sitl options]

For ``monospheres bench daemon``: the setpoint period is measured where it matters, at the receiving autopilot.
On SIGTERM it writes the local monotonic arrival times (s) of every SET_POSITION_TARGET_LOCAL_NED to ``FILE.npy``.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from monospheres_daemon.commands.sitl import add_arguments as add_sitl_arguments
from monospheres_daemon.commands.sitl import parse_params
from monospheres_daemon.config import load_settings
from monospheres_daemon.sim.sitl_vehicle import SitlLinks, SitlVehicle
from monospheres_daemon.sim.world import load_world

log = logging.getLogger(__name__)


class SetpointLoggingVehicle(SitlVehicle):
    """A :class:`SitlVehicle` that appends the arrival time of every position target to :attr:`arrivals`."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.arrivals: list[float] = []

    def _position_target(self, msg: Any) -> None:
        self.arrivals.append(time.monotonic())
        super()._position_target(msg)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m monospheres_daemon.bench.setpoint_probe",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--arrivals", type=Path, required=True, help="where to write the arrival times (.npy)")
    add_sitl_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    settings = load_settings(args.config)
    world = load_world(args.world or settings.sim.world)
    vehicle = SetpointLoggingVehicle(
        settings.sim, parse_params(args.param), start_position=world.start_position, start_yaw=world.start_yaw,
        ground_height=world.ground_height, links=SitlLinks(args.port, args.control_port, args.truth_port),
        rate=args.rate, realtime_factor=args.realtime_factor,
        seed=settings.sim.seed if args.seed is None else args.seed,
    )
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    vehicle.open()
    try:
        vehicle.run(stop)
    finally:
        vehicle.close()
        np.save(args.arrivals, np.asarray(vehicle.arrivals))
        log.info("SITL vehicle stopped: %d setpoints logged to %s", len(vehicle.arrivals), args.arrivals)
    return 0


if __name__ == "__main__":
    sys.exit(main())
