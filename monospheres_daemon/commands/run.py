"""``monospheres run``: the autonomy daemon (mapping and exploration workers, mission, setpoints to the autopilot).

Runs until SIGTERM or Ctrl-C, then holds (or lands) the vehicle if it was commanding it, saves the map and
exits 0. The map checkpoint lives in ``--state-dir`` (default ``$STATE_DIRECTORY`` from systemd, else
``./state``). Exit code 2 for configuration errors.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import os
from pathlib import Path
from typing import Any

from monospheres_daemon.config import Settings, load_settings
from monospheres_daemon.daemon import Daemon
from monospheres_daemon.options import ConfigError
from monospheres_daemon.service_notifier import ServiceNotifier
from monospheres_daemon.vehicle.backends import create_vehicle
from monospheres_daemon.zenoh_config import load_config, session_config

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, metavar="FILE", help="user config (overlaid on default.yaml)")
    parser.add_argument("--vehicle-id", help="key prefix monospheres/<id>/... (default: daemon.vehicle_id)")
    parser.add_argument("--state-dir", type=Path,
                        help="map checkpoints (default: $STATE_DIRECTORY, else ./state)")
    parser.add_argument("--zenoh-config", metavar="FILE.json5",
                        help="zenoh config file (default: daemon.zenoh_config, else daemon.zenoh_listen/connect)")
    parser.add_argument("--autostart", action="store_true",
                        help="start the mission without a ground-station command (as daemon.autostart: true)")


def settings_from_args(args: argparse.Namespace) -> Settings:
    settings = load_settings(args.config)
    changes: dict[str, Any] = {}
    if args.vehicle_id:
        changes["vehicle_id"] = args.vehicle_id
    if args.zenoh_config:
        changes["zenoh_config"] = args.zenoh_config
    if args.autostart:
        changes["autostart"] = True
    if changes:
        settings = dataclasses.replace(settings, daemon=dataclasses.replace(settings.daemon, **changes))
    return settings


def zenoh_config_of(settings: Settings) -> Any:
    d = settings.daemon
    if d.zenoh_config:
        return load_config(d.zenoh_config)
    return session_config("peer", listen=d.zenoh_listen, connect=d.zenoh_connect)


def state_dir_of(args: argparse.Namespace) -> Path:
    if args.state_dir is not None:
        return Path(args.state_dir)
    systemd_dirs = os.environ.get("STATE_DIRECTORY", "")
    return Path(systemd_dirs.split(":")[0]) if systemd_dirs else Path("state")


def run(args: argparse.Namespace) -> int:
    settings = settings_from_args(args)
    try:
        zenoh_conf = zenoh_config_of(settings)
    except ValueError as e:
        raise ConfigError(settings.daemon.zenoh_config or "daemon", "zenoh", str(e)) from e
    daemon = Daemon(settings, create_vehicle(settings.vehicle), zenoh_conf, state_dir_of(args),
                    notifier=ServiceNotifier.from_environment())
    asyncio.run(daemon.run())
    return 0
