"""Builders of OpenVINS-shaped ROS 2 messages (nav_msgs/Odometry, sensor_msgs/PointCloud2) and their CDR bytes.

For the benchmark, bag writing and tests: the same messages OpenVINS publishes, from numpy arrays.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from monospheres_daemon.geometry import FloatArray, RigidTransform
from vio_adapters.openvins_assembler import CLOUD_TYPE, ODOMETRY_TYPE, ros2_typestore

_FIELD_CODES = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}


def _header(stamp: float, frame_id: str) -> Any:
    types = ros2_typestore().types
    sec = int(np.floor(stamp))
    nanosec = min(int(round((stamp - sec) * 1e9)), 999_999_999)
    return types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id
    )


def odometry_message(
    stamp: float,
    T_world_imu: RigidTransform,
    velocity_imu: Sequence[float] = (0.0, 0.0, 0.0),
    angular_velocity_imu: Sequence[float] = (0.0, 0.0, 0.0),
    frame_id: str = "global",
    child_frame_id: str = "imu",
    quaternion: Sequence[float] | None = None,
) -> Any:
    """A nav_msgs/Odometry as OpenVINS's ``odomimu``: IMU pose in ``global``, twist in the IMU frame.

    ``quaternion`` (x, y, z, w) overrides the pose's rotation verbatim (to build invalid messages).
    """
    t = ros2_typestore().types
    q = np.asarray(quaternion if quaternion is not None else T_world_imu.quaternion(), dtype=np.float64)
    p = T_world_imu.translation
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=t["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )
    v, w = (float(a) for a in velocity_imu), (float(a) for a in angular_velocity_imu)
    twist = t["geometry_msgs/msg/Twist"](
        linear=t["geometry_msgs/msg/Vector3"](*v), angular=t["geometry_msgs/msg/Vector3"](*w)
    )
    return t["nav_msgs/msg/Odometry"](
        header=_header(stamp, frame_id),
        child_frame_id=child_frame_id,
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.eye(6).reshape(-1) * 1e-4),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
    )


def cloud_message(
    stamp: float,
    xyz: FloatArray,
    *,
    frame_id: str = "global",
    dtype: str = "f4",
    big_endian: bool = False,
    extra: dict[str, np.ndarray] | None = None,
    leading_padding: int = 0,
    row_padding: int = 0,
    height: int = 1,
) -> Any:
    """A sensor_msgs/PointCloud2 with x, y, z of ``dtype`` (f4 or f8) after ``leading_padding`` bytes.

    ``extra`` adds per-point fields after x, y, z (numpy kind codes as in ``_FIELD_CODES``); ``row_padding`` adds
    bytes at the end of every one of ``height`` rows (the point count must divide by ``height``).
    """
    t = ros2_typestore().types
    pts = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    order = ">" if big_endian else "<"
    names, formats, offsets = [], [], []
    offset = leading_padding
    for name, kind in [("x", dtype), ("y", dtype), ("z", dtype)] + [
        (k, v.dtype.str[1:]) for k, v in (extra or {}).items()
    ]:
        names.append(name)
        formats.append(order + kind)
        offsets.append(offset)
        offset += np.dtype(kind).itemsize
    point_step = offset
    records = np.zeros(
        len(pts), dtype=np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})
    )
    records["x"], records["y"], records["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    for k, v in (extra or {}).items():
        records[k] = v
    width = len(pts) // height if len(pts) else 0
    rows = records.view(np.uint8).reshape(height, width * point_step) if len(pts) else np.zeros((height, 0), np.uint8)
    data = np.concatenate([rows, np.zeros((height, row_padding), np.uint8)], axis=1).reshape(-1)
    fields = [
        t["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=_FIELD_CODES[f[1:]], count=1)
        for n, f, o in zip(names, formats, offsets, strict=True)
    ]
    return t["sensor_msgs/msg/PointCloud2"](
        header=_header(stamp, frame_id),
        height=height if len(pts) else 1,
        width=width,
        fields=fields,
        is_bigendian=big_endian,
        point_step=point_step,
        row_step=width * point_step + row_padding,
        data=data,
        is_dense=True,
    )


def to_cdr(msg: Any) -> bytes:
    """CDR bytes (with the encapsulation header) of an Odometry or PointCloud2 message."""
    msgtype = ODOMETRY_TYPE if msg.__msgtype__ == ODOMETRY_TYPE else CLOUD_TYPE
    return bytes(ros2_typestore().serialize_cdr(msg, msgtype))
