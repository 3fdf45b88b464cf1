"""Vectorised reading of ``sensor_msgs/PointCloud2`` data in any field layout."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from monospheres_daemon.geometry import FloatArray

#: sensor_msgs/PointField datatype codes -> numpy kind and size.
_DATATYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


class PointCloudError(ValueError):
    """A PointCloud2 whose layout is inconsistent; ``reason`` is a short tag for counting."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class CloudPoints:
    """The points of one cloud in its header frame: ``xyz (N, 3)`` (m), optional per-point ids and variances."""

    xyz: FloatArray
    ids: np.ndarray | None
    variance: FloatArray | None


def read_points(cloud: Any, id_field: str = "id", variance_field: str = "covariance") -> CloudPoints:
    """Extract x, y, z (float32 or float64 at any offset, either byte order) and the optional fields.

    ``cloud`` is a PointCloud2 message object (rosbags or ROS): ``fields``, ``is_bigendian``, ``point_step``,
    ``row_step``, ``width``, ``height``, ``data`` (uint8). Extra fields are ignored; padding between rows
    (``row_step > width * point_step``) is skipped. Non-finite points are left in (the caller decides).

    Raises:
        PointCloudError: a missing x/y/z field, an unknown datatype, a field past ``point_step``, or data shorter
            than the header promises.
    """
    width, height = int(cloud.width), int(cloud.height)
    point_step, row_step = int(cloud.point_step), int(cloud.row_step)
    n = width * height
    order = ">" if cloud.is_bigendian else "<"
    fields = {f.name: f for f in cloud.fields}
    for name in ("x", "y", "z"):
        if name not in fields:
            raise PointCloudError("missing_field", f"no {name!r} field (fields: {sorted(fields)})")
        if fields[name].datatype not in (7, 8):
            kind = fields[name].datatype
            raise PointCloudError("bad_field", f"{name!r} must be float32 or float64, got datatype {kind}")
    wanted = ["x", "y", "z"] + [f for f in (id_field, variance_field) if f in fields]
    names, formats, offsets = [], [], []
    for name in wanted:
        f = fields[name]
        kind = _DATATYPES.get(int(f.datatype))
        if kind is None:
            raise PointCloudError("bad_field", f"field {name!r} has unknown datatype {f.datatype}")
        size = np.dtype(kind).itemsize
        if f.offset < 0 or f.offset + size > point_step:
            where = f"field {name!r} at offset {f.offset}"
            raise PointCloudError("bad_layout", f"{where} does not fit point_step {point_step}")
        names.append(name)
        formats.append(order + kind)
        offsets.append(int(f.offset))
    if n == 0:
        return CloudPoints(np.zeros((0, 3)), None, None)
    if row_step < width * point_step:
        raise PointCloudError("bad_layout", f"row_step {row_step} < width {width} x point_step {point_step}")
    data = np.asarray(cloud.data, dtype=np.uint8).reshape(-1)
    needed = (height - 1) * row_step + width * point_step
    if data.size < needed:
        raise PointCloudError("truncated", f"{data.size} data bytes, the header promises {needed}")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})
    if row_step == width * point_step:
        records = data[: n * point_step].view(dtype)
    else:
        rows = np.lib.stride_tricks.as_strided(data, shape=(height, width * point_step), strides=(row_step, 1))
        records = np.ascontiguousarray(rows).reshape(-1).view(dtype)
    xyz = np.stack([records["x"], records["y"], records["z"]], axis=1).astype(np.float64)
    ids = records[id_field].astype(np.int64) if id_field in names else None
    variance = records[variance_field].astype(np.float64) if variance_field in names else None
    return CloudPoints(xyz, ids, variance)
