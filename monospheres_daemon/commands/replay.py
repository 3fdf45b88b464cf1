"""``monospheres replay BAG``: publish the OpenVINS topics of a bag as monospheres VIO messages on zenoh.

Reads ROS 1 bags and ROS 2 bags (sqlite3 or mcap) with rosbags, runs the OpenVINS adapter's assembler over
them and publishes odometry, VIO frames and the tracking status on ``monospheres/<vehicle_id>/vio/*`` at the
recorded pace times ``--rate``, or as fast as possible with ``--fast``.
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

import zenoh

from monospheres_daemon import wire
from monospheres_daemon.config import load_settings
from monospheres_daemon.vio import VioFrame
from monospheres_daemon.zenoh_config import ADAPTER_CONFIG, load_config
from vio_adapters.calibration import CalibrationError, load_kalibr
from vio_adapters.openvins_bag import BagError, bag_outputs

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="ROS 1 .bag file or ROS 2 bag directory (sqlite3 or mcap)")
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument("--rate", type=float, default=1.0, help="playback speed relative to the recording")
    pace.add_argument("--fast", action="store_true", help="publish as fast as possible")
    parser.add_argument("--vehicle-id", default=wire.DEFAULT_VEHICLE_ID, help="publish under monospheres/<id>/")
    parser.add_argument("--zenoh-config", type=Path, default=ADAPTER_CONFIG, help="zenoh json5 session config")
    parser.add_argument("--connect", nargs="*", help="zenoh endpoints to connect to (replace the config's)")
    parser.add_argument("--config", type=Path, help="settings file overlaid on config/default.yaml (vio: section)")
    parser.add_argument("--calibration", type=Path, help="kalibr_imucam_chain.yaml (overrides the setting)")


def run(args: argparse.Namespace) -> int:
    if not args.fast and not args.rate > 0:
        log.error("--rate must be positive, got %s", args.rate)
        return 2
    options = load_settings(args.config).vio
    path = args.calibration or (Path(options.openvins.calibration) if options.openvins.calibration else None)
    try:
        if path is None:
            raise ValueError("no calibration: set vio.openvins.calibration or pass --calibration")
        calibration = load_kalibr(path, options.openvins.camera)
        keys = wire.keys(args.vehicle_id)
        conf = load_config(args.zenoh_config, connect=args.connect)
    except (ValueError, CalibrationError) as e:
        log.error("replay refuses to start: %s", e)
        return 2
    drops = wire.DropCounter(log, options.drop_log_interval)
    counts = {"odometry": 0, "frames": 0}
    with zenoh.open(conf) as session:
        publishers = {k: session.declare_publisher(k) for k in (keys.odometry, keys.points, keys.status)}
        start_wall, start_record = time.monotonic(), None
        try:
            for record_time, item in bag_outputs(args.bag, calibration, options.openvins, drops):
                if start_record is None:
                    start_record = record_time
                if not args.fast:
                    delay = start_wall + (record_time - start_record) / args.rate - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                if isinstance(item, wire.VioStatus):
                    publishers[keys.status].put(wire.encode(item))
                    log.info("tracking %s at %.3f s: %s", item.status.name, item.stamp, item.message)
                elif isinstance(item, VioFrame):
                    publishers[keys.points].put(wire.encode(item))
                    counts["frames"] += 1
                else:
                    publishers[keys.odometry].put(wire.encode(item))
                    counts["odometry"] += 1
        except BagError as e:
            log.error("%s", e)
            return 2
        except KeyboardInterrupt:
            log.info("interrupted")
    print(f"replayed {counts['odometry']} odometry messages and {counts['frames']} frames; drops: {drops.counts}")
    return 0
