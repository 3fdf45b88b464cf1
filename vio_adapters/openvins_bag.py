"""OpenVINS topics from recorded bags (ROS 1 ``.bag``, ROS 2 sqlite3 or mcap) through the same assembler.

:func:`bag_outputs` yields ``(record_time, message)`` in record order, where message is an accepted
:class:`Odometry`, an assembled :class:`VioFrame` or a changed :class:`VioStatus`; :func:`frames_from_bag` yields
only the odometry and frames (for benchmarks that read bags directly). The record time (s) plays the role of
the receive time of the live adapter.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection

from monospheres_daemon.vio import Odometry, VioFrame
from monospheres_daemon.wire import DropCounter, VioStatus
from vio_adapters.calibration import CameraCalibration
from vio_adapters.openvins_assembler import (
    CLOUD_TYPE,
    ODOMETRY_TYPE,
    OpenVinsFrameAssembler,
    ros2_typestore,
    topic_key,
)
from vio_adapters.options import OpenVinsOptions

log = logging.getLogger(__name__)


class BagError(ValueError):
    """A bag that cannot be read or holds no usable OpenVINS topics."""


def bag_outputs(
    path: Path | str,
    calibration: CameraCalibration,
    options: OpenVinsOptions | None = None,
    drops: DropCounter | None = None,
) -> Iterator[tuple[float, Odometry | VioFrame | VioStatus]]:
    """Replay the OpenVINS topics of the bag at ``path``.

    Raises:
        BagError: unreadable bag, or no odometry topic of the right type (raised before the first item).
    """
    opts = options or OpenVinsOptions()
    drops = drops or DropCounter(log)
    wanted = {topic_key(opts.key_prefix, opts.odometry_topic): (opts.odometry_topic, ODOMETRY_TYPE)}
    wanted.update({topic_key(opts.key_prefix, t): (t, CLOUD_TYPE) for t in opts.cloud_topics})
    try:
        reader = AnyReader([Path(path)], default_typestore=ros2_typestore())
        reader.open()
    except (AnyReaderError, OSError) as e:
        raise BagError(f"{path}: cannot read bag: {e}") from e
    try:
        connections = []
        for c in reader.connections:
            name = c.topic.strip("/")
            if name not in wanted:
                continue
            topic, msgtype = wanted[name]
            if c.msgtype != msgtype:
                drops.drop(topic, "wrong_type", f"{path}: {c.topic} has type {c.msgtype}, expected {msgtype}", 0.0)
                continue
            connections.append(c)
        odometry_name = topic_key(opts.key_prefix, opts.odometry_topic)
        if not any(c.topic.strip("/") == odometry_name for c in connections):
            topics = sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})
            raise BagError(f"{path}: no {ODOMETRY_TYPE} on /{odometry_name}; the bag has {topics}")
        yield from _replay(reader, connections, wanted, calibration, opts, drops)
    finally:
        reader.close()


def _replay(
    reader: AnyReader,
    connections: list[Connection],
    wanted: dict[str, tuple[str, str]],
    calibration: CameraCalibration,
    opts: OpenVinsOptions,
    drops: DropCounter,
) -> Iterator[tuple[float, Odometry | VioFrame | VioStatus]]:
    assembler = OpenVinsFrameAssembler(opts, calibration, drops)
    last_status = None
    now = 0.0
    for connection, timestamp_ns, raw in reader.messages(connections=connections):
        now = timestamp_ns * 1e-9
        topic, msgtype = wanted[connection.topic.strip("/")]
        try:
            msg = reader.deserialize(raw, connection.msgtype)
        except Exception as e:  # rosbags raises several types for corrupt records
            drops.drop(topic, "bad_message", f"cannot deserialize {msgtype}: {e}", now)
            continue
        if msgtype == ODOMETRY_TYPE:
            odom = assembler.feed_odometry(msg, now)
            if odom is not None:
                yield now, odom
        else:
            assembler.feed_cloud(topic, msg, now)
        for frame in assembler.poll(now):
            yield now, frame
        status = assembler.status(now)
        if last_status is None or status.status != last_status.status:
            last_status = status
            yield now, status
    end = now + opts.merge_wait + opts.odometry_wait + 1e-6
    for frame in assembler.poll(end):
        yield end, frame


def frames_from_bag(
    path: Path | str,
    calibration: CameraCalibration,
    options: OpenVinsOptions | None = None,
    drops: DropCounter | None = None,
) -> Iterator[VioFrame | Odometry]:
    """The odometry and VIO frames of a bag, in record order (see :func:`bag_outputs`)."""
    for _, item in bag_outputs(path, calibration, options, drops):
        if not isinstance(item, VioStatus):
            yield item
