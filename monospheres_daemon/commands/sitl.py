"""``monospheres sitl``: run the project's SITL vehicle (PX4 or ArduPilot flavour) on loopback until SIGTERM."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import threading
from typing import Any

import numpy as np

from monospheres_daemon.config import load_settings
from monospheres_daemon.options import ConfigError, defaults_of, parse_options
from monospheres_daemon.sim.ardupilot_modes import ARDUCOPTER_PARAM_NAMES, ArduCopterParams
from monospheres_daemon.sim.ardupilot_sitl_vehicle import ArduPilotSitlVehicle
from monospheres_daemon.sim.px4_modes import PX4_PARAM_NAMES, Px4Params
from monospheres_daemon.sim.sitl_vehicle import SitlLinks, SitlVehicle

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                        help="which autopilot the SITL vehicle speaks as (ardupilot: ArduCopter)")
    parser.add_argument("--config", help="user config file (sim.dynamics, sim.battery, sim.seed)")
    parser.add_argument("--world", help="world name or file: start pose and ground height from it")
    parser.add_argument("--start", type=float, nargs=2, metavar=("X", "Y"), default=(0.0, 0.0),
                        help="start position, world ENU [m] (without --world)")
    parser.add_argument("--yaw", type=float, default=0.0, help="start heading, ENU [rad] (without --world)")
    parser.add_argument("--ground-height", type=float, default=0.0, help="ground z [m] (without --world)")
    parser.add_argument("--port", type=int, default=14540, help="companion's MAVLink port on 127.0.0.1 (udpout)")
    parser.add_argument("--control-port", type=int, default=18570,
                        help="operator/test MAVLink port on 127.0.0.1 (udpin); 0 disables")
    parser.add_argument("--truth-port", type=int, default=14560,
                        help="ground-truth pose stream to 127.0.0.1 (udpout); 0 disables")
    parser.add_argument("--rate", type=float, default=100.0, help="physics steps per second [Hz]")
    parser.add_argument("--realtime-factor", type=float, default=1.0, help="simulated seconds per wall second")
    parser.add_argument("--seed", type=int, help="disturbance seed (default: sim.seed)")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="set a parameter (PX4 name such as COM_OF_LOSS_T or a Px4Params field; with --autopilot "
                             "ardupilot an ArduPilot name in its units such as GUID_TIMEOUT, or an ArduCopterParams "
                             "field); repeatable")


def parse_params(items: list[str], autopilot: str = "px4") -> Any:
    """:class:`Px4Params` (or, for ``ardupilot``, :class:`ArduCopterParams`) with ``NAME=VALUE`` items applied.

    NAME is the autopilot's parameter name (ArduPilot names take ArduPilot units, e.g. cm/s) or a field name (SI).
    """
    cls: type[Any] = ArduCopterParams if autopilot == "ardupilot" else Px4Params
    names = ARDUCOPTER_PARAM_NAMES if autopilot == "ardupilot" else {k: (v, 1.0) for k, v in PX4_PARAM_NAMES.items()}
    fields = {f.name: f for f in dataclasses.fields(cls)}
    changes: dict[str, Any] = {}
    for item in items:
        name, sep, raw = item.partition("=")
        field_name, scale = names.get(name, (name, 1.0))
        if not sep or field_name not in fields:
            known = ", ".join(sorted(names) + sorted(fields))
            raise ConfigError("--param", name, f"expected NAME=VALUE with NAME one of {known}")
        default = fields[field_name].default
        if isinstance(default, bool):
            changes[field_name] = raw.lower() in ("1", "true", "yes", "on")
        elif isinstance(default, float):
            changes[field_name] = float(raw) / scale
        else:
            changes[field_name] = raw
    return parse_options(cls, {**defaults_of(cls), **changes}, source="--param")


def run(args: argparse.Namespace) -> int:
    settings = load_settings(args.config)
    params = parse_params(args.param, args.autopilot)
    start, yaw, ground = np.array([args.start[0], args.start[1], 0.0]), args.yaw, args.ground_height
    if args.world:
        from monospheres_daemon.sim.world import load_world

        world = load_world(args.world)
        start, yaw, ground = world.start_position, world.start_yaw, world.ground_height
    flavour = ArduPilotSitlVehicle if args.autopilot == "ardupilot" else SitlVehicle
    vehicle = flavour(
        settings.sim,
        params,
        start_position=start,
        start_yaw=yaw,
        ground_height=ground,
        links=SitlLinks(args.port, args.control_port, args.truth_port),
        rate=args.rate,
        realtime_factor=args.realtime_factor,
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
        log.info("SITL vehicle stopped after %.1f s simulated: %s", vehicle.time, vehicle.stats)
    return 0
