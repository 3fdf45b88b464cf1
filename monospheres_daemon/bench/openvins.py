"""``monospheres bench openvins``: time the OpenVINS adapter's per-frame path.

One iteration = deserialize an odometry CDR payload and a 300-point PointCloud2 CDR payload, assemble the
VioFrame (pose lookup, id association, quality), encode both wire messages and put them on a real zenoh
session (loopback, no scouting). Prints and writes ``frame_ms`` {median, p95}.
"""

from __future__ import annotations

import argparse
import json
import logging
import socket
import time
from pathlib import Path

import numpy as np
import zenoh

from monospheres_daemon import wire
from monospheres_daemon.geometry import CameraModel, RigidTransform
from monospheres_daemon.zenoh_config import loopback_endpoint, session_config
from vio_adapters.calibration import CameraCalibration
from vio_adapters.openvins_assembler import CLOUD_TYPE, ODOMETRY_TYPE, OpenVinsFrameAssembler, deserialize_cdr
from vio_adapters.openvins_messages import cloud_message, odometry_message, to_cdr
from vio_adapters.options import OpenVinsOptions

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, default=500, help="timed iterations")
    parser.add_argument("--points", type=int, default=300, help="points per cloud")
    parser.add_argument("--out", type=Path, help="write the results as JSON")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run(args: argparse.Namespace) -> int:
    rng = np.random.default_rng(0)
    options = OpenVinsOptions(cloud_topics=("ov_msckf/points_slam",))
    camera = CameraModel("equidistant", 752, 480, 227.4, 227.4, 376.0, 240.0)
    calibration = CameraCalibration(RigidTransform(np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]]).T), camera)
    assembler = OpenVinsFrameAssembler(options, calibration, wire.DropCounter(log))
    landmarks = rng.uniform(-10, 10, (args.points, 3))
    payloads = []
    for i in range(args.frames + 20):
        stamp = 100.0 + 0.05 * i
        pose = RigidTransform.from_yaw(0.01 * i, [0.05 * i, 0.0, 1.5])
        cloud = landmarks + rng.normal(0, 0.002, landmarks.shape)
        payloads.append((stamp, to_cdr(odometry_message(stamp, pose)), to_cdr(cloud_message(stamp, cloud))))
    times = []
    conf = session_config("peer", listen=[loopback_endpoint(_free_port())])
    with zenoh.open(conf) as session:
        keys = wire.keys("bench")
        odom_pub, points_pub = session.declare_publisher(keys.odometry), session.declare_publisher(keys.points)
        for stamp, odom_raw, cloud_raw in payloads:
            t0 = time.perf_counter()
            odom = assembler.feed_odometry(deserialize_cdr(odom_raw, ODOMETRY_TYPE), stamp)
            odom_pub.put(wire.encode(odom))
            assembler.feed_cloud("ov_msckf/points_slam", deserialize_cdr(cloud_raw, CLOUD_TYPE), stamp)
            frames = assembler.poll(stamp)
            for frame in frames:
                points_pub.put(wire.encode(frame))
            times.append(time.perf_counter() - t0)
            if len(frames) != 1 or len(frames[0]) != args.points:
                log.error("assembler produced %s frames; the benchmark is invalid", len(frames))
                return 1
    ms = np.asarray(times[20:]) * 1e3  # the first iterations warm up caches
    result = {
        "points": args.points,
        "frames": args.frames,
        "frame_ms": {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95))},
    }
    print(
        f"OpenVINS adapter, {args.points}-point cloud + odometry: median {result['frame_ms']['median']:.3f} ms, "
        f"p95 {result['frame_ms']['p95']:.3f} ms per frame ({args.frames} frames)"
    )
    if args.out:
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    return 0
