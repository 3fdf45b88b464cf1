"""Zenoh key expressions and the versioned binary messages the processes exchange.

Every message is one zenoh payload: a fixed 24-byte little-endian header followed by a body.

    header  = magic b"MSPH" | schema version u16 | message type u16 | stamp f64 (s) | body length u32 | reserved u32
    body    = little-endian struct fields and numpy arrays (poses f64, point clouds f32), or UTF-8 JSON for the
              small text-like messages (state, events)

:func:`encode` turns a message object into bytes; :func:`decode` turns bytes back into the message of an expected
:class:`MessageType` and raises :class:`WireDecodeError` (with a short ``reason``) for anything malformed:
truncated or trailing bytes, wrong magic, version or type, NaN/inf in poses or points, rotations that are not
rotations, arrays above their hard caps. Receivers count and log those with a :class:`DropCounter` and go on.
All positions are in the world frame (m), stamps in seconds on the VIO clock, see ``docs/wire_protocol.md``.
"""

from __future__ import annotations

import json
import logging
import re
import struct
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from monospheres_daemon.geometry import CameraModel, FloatArray, RigidTransform
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.vio import Odometry, TrackingStatus, VioFrame

MAGIC = b"MSPH"
SCHEMA_VERSION = 2
DEFAULT_VEHICLE_ID = "uav1"

#: Hard caps on array sizes a decoder accepts (a larger message is refused, not truncated).
MAX_VIO_POINTS = 50_000
MAX_MAP_SPHERES = 200_000
MAX_MAP_POINTS = 1_000_000
MAX_PATH_WAYPOINTS = 100_000
MAX_TEXT_BYTES = 64 * 1024
MAX_BODY_BYTES = 64 * 1024 * 1024

_HEADER = struct.Struct("<4sHHdII")
HEADER_SIZE = _HEADER.size
_ROTATION_TOLERANCE = 1e-4
_VEHICLE_ID = re.compile(r"[A-Za-z0-9_-]+")


class MessageType(IntEnum):
    """The message type field of the header; one per key."""

    ODOMETRY = 1
    VIO_FRAME = 2
    VIO_STATUS = 3
    STATE = 4
    POSE = 5
    MAP = 6
    PATH = 7
    EVENT = 8


class WireDecodeError(ValueError):
    """A payload that is not a valid message; ``reason`` is a short tag for counting, ``detail`` explains."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


# --- keys ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WireKeys:
    """All key expressions of one vehicle (``monospheres/<vehicle_id>/...``)."""

    vehicle_id: str
    root: str
    odometry: str
    points: str
    status: str
    state: str
    pose: str
    map: str
    path: str
    events: str
    cmd: str
    all: str


def keys(vehicle_id: str) -> WireKeys:
    """The key expressions for ``vehicle_id`` (letters, digits, ``_`` and ``-`` only).

    Raises:
        ValueError: an empty vehicle id or one with other characters (``/``, ``*``, ``$`` would change the key).
    """
    if not isinstance(vehicle_id, str) or not _VEHICLE_ID.fullmatch(vehicle_id):
        raise ValueError(f"invalid vehicle id {vehicle_id!r}: use letters, digits, '_' and '-' only")
    root = f"monospheres/{vehicle_id}"
    return WireKeys(
        vehicle_id=vehicle_id,
        root=root,
        odometry=f"{root}/vio/odometry",
        points=f"{root}/vio/points",
        status=f"{root}/vio/status",
        state=f"{root}/telemetry/state",
        pose=f"{root}/telemetry/pose",
        map=f"{root}/telemetry/map",
        path=f"{root}/telemetry/path",
        events=f"{root}/telemetry/events",
        cmd=f"{root}/cmd",
        all=f"{root}/**",
    )


# --- messages that have no type elsewhere ------------------------------------------------------------


@dataclass(frozen=True)
class VioStatus:
    """The VIO estimator state at ``stamp`` (s) with a human-readable ``message``."""

    stamp: float
    status: TrackingStatus
    message: str = ""


@dataclass(frozen=True)
class VehicleState:
    """Mission and vehicle state for telemetry.

    ``position`` world ENU (m), ``yaw`` world ENU (rad), ``battery`` remaining fraction 0..1 (NaN unknown),
    ``counters`` free-form integer counters (drops, replans, ...).
    """

    stamp: float
    mission_state: str
    flight_mode: str
    armed: bool
    battery: float
    position: tuple[float, float, float]
    yaw: float
    counters: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class VehiclePose:
    """Vehicle body pose (world, body FLU) and world velocity (m/s) for telemetry."""

    stamp: float
    T_world_body: RigidTransform
    velocity: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, "velocity", np.asarray(self.velocity, dtype=np.float64).reshape(3))


@dataclass(frozen=True)
class PlannedPath:
    """The path being flown: ``(N, 3)`` world waypoints (m)."""

    stamp: float
    waypoints: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "waypoints", np.asarray(self.waypoints, dtype=np.float64).reshape(-1, 3))


class EventLevel(IntEnum):
    DEBUG = 10
    INFO = 20
    WARNING = 30
    ERROR = 40


@dataclass(frozen=True)
class Event:
    """A text event for the operator."""

    stamp: float
    level: EventLevel
    text: str


Message = Odometry | VioFrame | VioStatus | VehicleState | VehiclePose | MapSnapshot | PlannedPath | Event


# --- encoding ---------------------------------------------------------------------------------------


def encode(msg: Message, *, max_obstacle_points: int | None = None) -> bytes:
    """The wire bytes of ``msg`` (header + body).

    ``max_obstacle_points`` decimates a :class:`MapSnapshot`'s obstacle points by a regular stride to at most that
    many (telemetry over a thin radio link).

    Raises:
        TypeError: ``msg`` is not a wire message.
        ValueError: an array is above its hard cap (the receiver would refuse it).
    """
    if isinstance(msg, Odometry):
        return _frame(MessageType.ODOMETRY, msg.stamp, _odometry_body(msg))
    if isinstance(msg, VioFrame):
        return _frame(MessageType.VIO_FRAME, msg.stamp, _vio_frame_body(msg))
    if isinstance(msg, VioStatus):
        return _frame(MessageType.VIO_STATUS, msg.stamp, struct.pack("<B", int(msg.status)) + _text(msg.message))
    if isinstance(msg, VehicleState):
        doc = {
            "mission_state": msg.mission_state,
            "flight_mode": msg.flight_mode,
            "armed": bool(msg.armed),
            "battery": _json_float(msg.battery),
            "position": [_json_float(v) for v in msg.position],
            "yaw": _json_float(msg.yaw),
            "counters": {str(k): int(v) for k, v in msg.counters.items()},
        }
        return _frame(MessageType.STATE, msg.stamp, _text(json.dumps(doc, separators=(",", ":"))))
    if isinstance(msg, VehiclePose):
        body = _pose_bytes(msg.T_world_body) + msg.velocity.astype("<f8").tobytes()
        return _frame(MessageType.POSE, msg.stamp, body)
    if isinstance(msg, MapSnapshot):
        return _frame(MessageType.MAP, msg.stamp, _map_body(msg, max_obstacle_points))
    if isinstance(msg, PlannedPath):
        _check_cap("waypoints", len(msg.waypoints), MAX_PATH_WAYPOINTS)
        body = struct.pack("<I", len(msg.waypoints)) + msg.waypoints.astype("<f8").tobytes()
        return _frame(MessageType.PATH, msg.stamp, body)
    if isinstance(msg, Event):
        return _frame(MessageType.EVENT, msg.stamp, struct.pack("<B", int(msg.level)) + _text(msg.text))
    raise TypeError(f"not a wire message: {type(msg).__name__}")


def _frame(kind: MessageType, stamp: float, body: bytes) -> bytes:
    if len(body) > MAX_BODY_BYTES:
        raise ValueError(f"{kind.name} body of {len(body)} bytes exceeds {MAX_BODY_BYTES}")
    return _HEADER.pack(MAGIC, SCHEMA_VERSION, int(kind), float(stamp), len(body), 0) + body


def _check_cap(what: str, n: int, cap: int) -> None:
    if n > cap:
        raise ValueError(f"{n} {what} exceed the wire cap of {cap}")


def _text(s: str) -> bytes:
    raw = s.encode("utf-8")[:MAX_TEXT_BYTES]
    return struct.pack("<I", len(raw)) + raw


def _json_float(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _pose_bytes(T: RigidTransform) -> bytes:
    return np.concatenate([T.quaternion(), T.translation]).astype("<f8").tobytes()


def _camera_bytes(c: CameraModel) -> bytes:
    return struct.pack(
        "<BII9d",
        0 if c.model == "pinhole" else 1,
        c.width,
        c.height,
        c.fx,
        c.fy,
        c.cx,
        c.cy,
        *c.distortion,
        c.max_incidence,
    )


def _odometry_body(o: Odometry) -> bytes:
    arrays = [o.T_world_body.quaternion(), o.T_world_body.translation, o.velocity, o.angular_velocity]
    return np.concatenate([*arrays, o.pose_covariance.reshape(-1)]).astype("<f8").tobytes()


def _vio_frame_body(f: VioFrame) -> bytes:
    _check_cap("VIO points", len(f), MAX_VIO_POINTS)
    return b"".join(
        [
            _pose_bytes(f.T_world_cam),
            _camera_bytes(f.camera),
            struct.pack("<I", len(f)),
            f.ids.astype("<i8").tobytes(),
            f.positions.astype("<f4").tobytes(),
            f.quality.astype("<f4").tobytes(),
            f.held.astype("<u1").tobytes(),
        ]
    )


def _map_body(m: MapSnapshot, max_obstacle_points: int | None) -> bytes:
    points, distances = m.obstacle_points, m.obstacle_distances
    if max_obstacle_points is not None and len(points) > max_obstacle_points:
        stride = int(np.ceil(len(points) / max(max_obstacle_points, 1)))
        points, distances = points[::stride], distances[::stride]
    _check_cap("spheres", len(m.sphere_radii), MAX_MAP_SPHERES)
    _check_cap("obstacle points", len(points), MAX_MAP_POINTS)
    _check_cap("frontiers", len(m.frontiers), MAX_MAP_POINTS)
    _check_cap("edges", len(m.edges), MAX_MAP_POINTS)
    counts = struct.pack("<qIIII", int(m.version), len(m.sphere_radii), len(m.edges), len(points), len(m.frontiers))
    return b"".join(
        [
            counts,
            np.asarray(m.sphere_centers, dtype="<f4").reshape(-1, 3).tobytes(),
            np.asarray(m.sphere_radii, dtype="<f4").reshape(-1).tobytes(),
            np.asarray(m.edges, dtype="<u4").reshape(-1, 2).tobytes(),
            np.asarray(points, dtype="<f4").reshape(-1, 3).tobytes(),
            np.asarray(distances, dtype="<f4").reshape(-1).tobytes(),
            np.asarray(m.frontiers, dtype="<f4").reshape(-1, 3).tobytes(),
        ]
    )


# --- decoding ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Header:
    version: int
    kind: MessageType
    stamp: float
    body_length: int


def decode_header(payload: bytes | bytearray | memoryview) -> Header:
    """Parse and check the header (magic, version, known type, finite stamp, exact body length)."""
    buf = memoryview(payload)
    if len(buf) < HEADER_SIZE:
        raise WireDecodeError("truncated", f"{len(buf)} bytes, the header alone is {HEADER_SIZE}")
    magic, version, kind, stamp, length, _ = _HEADER.unpack_from(buf)
    if magic != MAGIC:
        raise WireDecodeError("bad_magic", f"magic {bytes(magic)!r}, expected {MAGIC!r}")
    if version != SCHEMA_VERSION:
        raise WireDecodeError("wrong_version", f"schema version {version}, this build speaks {SCHEMA_VERSION}")
    try:
        message_type = MessageType(kind)
    except ValueError:
        raise WireDecodeError("wrong_type", f"unknown message type {kind}") from None
    if not np.isfinite(stamp):
        raise WireDecodeError("non_finite", f"stamp {stamp}")
    if length > MAX_BODY_BYTES:
        raise WireDecodeError("too_large", f"body of {length} bytes exceeds {MAX_BODY_BYTES}")
    if len(buf) - HEADER_SIZE != length:
        reason = "truncated" if len(buf) - HEADER_SIZE < length else "trailing_bytes"
        raise WireDecodeError(reason, f"header says {length} body bytes, got {len(buf) - HEADER_SIZE}")
    return Header(version, message_type, float(stamp), length)


def decode(expected: MessageType, payload: bytes | bytearray | memoryview) -> Message:
    """Decode a payload that must be a message of type ``expected``.

    Raises:
        WireDecodeError: anything else (the only exception this function raises).
    """
    header = decode_header(payload)
    if header.kind != expected:
        raise WireDecodeError("wrong_type", f"got a {header.kind.name} message, expected {expected.name}")
    return decode_any(payload, header)


def decode_any(payload: bytes | bytearray | memoryview, header: Header | None = None) -> Message:
    """Decode a payload of any message type (the type comes from its header)."""
    header = header or decode_header(payload)
    body = _Reader(memoryview(payload)[HEADER_SIZE:], header.kind.name)
    try:
        msg = _DECODERS[header.kind](body, header.stamp)
    except WireDecodeError:
        raise
    except (ValueError, TypeError, KeyError, UnicodeDecodeError, struct.error, OverflowError) as e:
        raise WireDecodeError("malformed", f"{header.kind.name}: {e}") from None
    body.finish()
    return msg


class _Reader:
    """Sequential little-endian reads from a message body; short reads raise WireDecodeError."""

    def __init__(self, buf: memoryview, what: str) -> None:
        self.buf = buf
        self.pos = 0
        self.what = what

    def take(self, n: int) -> memoryview:
        if n < 0 or self.pos + n > len(self.buf):
            raise WireDecodeError("truncated", f"{self.what}: body ends at {len(self.buf)}, need {self.pos + n}")
        out = self.buf[self.pos : self.pos + n]
        self.pos += n
        return out

    def unpack(self, fmt: str) -> tuple[Any, ...]:
        s = struct.Struct("<" + fmt)
        return s.unpack(self.take(s.size))

    def array(self, dtype: str, n: int, what: str, *, finite: bool = True) -> np.ndarray:
        dt = np.dtype(dtype)
        out = np.frombuffer(self.take(n * dt.itemsize), dtype=dt).astype(dt.newbyteorder("="))
        if finite and out.dtype.kind == "f" and not np.isfinite(out).all():
            raise WireDecodeError("non_finite", f"{self.what}: NaN or inf in {what}")
        return out

    def count(self, what: str, cap: int) -> int:
        (n,) = self.unpack("I")
        if n > cap:
            raise WireDecodeError("too_large", f"{self.what}: {n} {what} exceed the cap of {cap}")
        return n

    def text(self) -> str:
        n = self.count("text bytes", MAX_TEXT_BYTES)
        return bytes(self.take(n)).decode("utf-8")

    def pose(self, what: str) -> RigidTransform:
        v = self.array("<f8", 7, what)
        q = v[:4]
        with np.errstate(over="ignore"):
            norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > _ROTATION_TOLERANCE:
            raise WireDecodeError("bad_rotation", f"{self.what}: {what} quaternion norm {norm:.6f}")
        return RigidTransform.from_quaternion(q / norm, v[4:])

    def finish(self) -> None:
        if self.pos != len(self.buf):
            raise WireDecodeError("trailing_bytes", f"{self.what}: {len(self.buf) - self.pos} bytes after the body")


def _decode_odometry(r: _Reader, stamp: float) -> Odometry:
    pose = r.pose("pose")
    vel = r.array("<f8", 6, "twist")
    cov = r.array("<f8", 36, "covariance", finite=False)
    if np.isinf(cov).any():
        raise WireDecodeError("non_finite", "ODOMETRY: inf in covariance")
    return Odometry(stamp, pose, vel[:3], vel[3:], cov.reshape(6, 6))


def _decode_camera(r: _Reader) -> CameraModel:
    model, width, height, *params = r.unpack("BII9d")
    if not np.isfinite(params).all():
        raise WireDecodeError("non_finite", "VIO_FRAME: NaN or inf in the camera model")
    if model not in (0, 1):
        raise WireDecodeError("malformed", f"VIO_FRAME: unknown camera model {model}")
    fx, fy, cx, cy, d0, d1, d2, d3, max_incidence = params
    try:
        return CameraModel(
            "pinhole" if model == 0 else "equidistant",
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            (d0, d1, d2, d3),
            max_incidence,
        )
    except ValueError as e:
        raise WireDecodeError("malformed", f"VIO_FRAME: camera model: {e}") from None


def _decode_vio_frame(r: _Reader, stamp: float) -> VioFrame:
    pose = r.pose("camera pose")
    camera = _decode_camera(r)
    n = r.count("points", MAX_VIO_POINTS)
    ids = r.array("<i8", n, "ids")
    positions = r.array("<f4", 3 * n, "positions").reshape(n, 3)
    quality = r.array("<f4", n, "quality")
    held = r.array("<u1", n, "held flags")
    if (held > 1).any():
        raise WireDecodeError("malformed", "VIO_FRAME: a held flag is neither 0 nor 1")
    return VioFrame(stamp, pose, camera, ids, positions, quality, held.astype(bool))


def _decode_status(r: _Reader, stamp: float) -> VioStatus:
    (code,) = r.unpack("B")
    try:
        status = TrackingStatus(code)
    except ValueError:
        raise WireDecodeError("malformed", f"VIO_STATUS: unknown tracking status {code}") from None
    return VioStatus(stamp, status, r.text())


def _decode_state(r: _Reader, stamp: float) -> VehicleState:
    doc = json.loads(r.text())
    if not isinstance(doc, dict):
        raise WireDecodeError("malformed", "STATE: body is not a JSON object")
    position = doc["position"]
    if not (isinstance(position, list) and len(position) == 3):
        raise WireDecodeError("malformed", "STATE: position must be 3 numbers")
    counters = doc["counters"]
    if not isinstance(counters, dict) or not all(type(v) is int for v in counters.values()):
        raise WireDecodeError("malformed", "STATE: counters must map names to integers")

    def num(v: object, what: str) -> float:
        if v is None:
            return float("nan")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise WireDecodeError("malformed", f"STATE: {what} must be a number")
        return float(v)

    for name in ("mission_state", "flight_mode"):
        if not isinstance(doc[name], str):
            raise WireDecodeError("malformed", f"STATE: {name} must be a string")
    if not isinstance(doc["armed"], bool):
        raise WireDecodeError("malformed", "STATE: armed must be true or false")
    return VehicleState(
        stamp,
        doc["mission_state"],
        doc["flight_mode"],
        doc["armed"],
        num(doc["battery"], "battery"),
        (num(position[0], "x"), num(position[1], "y"), num(position[2], "z")),
        num(doc["yaw"], "yaw"),
        dict(counters),
    )


def _decode_pose(r: _Reader, stamp: float) -> VehiclePose:
    return VehiclePose(stamp, r.pose("pose"), r.array("<f8", 3, "velocity"))


def _decode_map(r: _Reader, stamp: float) -> MapSnapshot:
    version, n_spheres, n_edges, n_points, n_frontiers = r.unpack("qIIII")
    for n, what, cap in (
        (n_spheres, "spheres", MAX_MAP_SPHERES),
        (n_edges, "edges", MAX_MAP_POINTS),
        (n_points, "obstacle points", MAX_MAP_POINTS),
        (n_frontiers, "frontiers", MAX_MAP_POINTS),
    ):
        if n > cap:
            raise WireDecodeError("too_large", f"MAP: {n} {what} exceed the cap of {cap}")
    centers = r.array("<f4", 3 * n_spheres, "sphere centres").reshape(-1, 3).astype(np.float64)
    radii = r.array("<f4", n_spheres, "sphere radii").astype(np.float64)
    edges = r.array("<u4", 2 * n_edges, "edges").reshape(-1, 2).astype(np.int64)
    if n_edges and (edges.max() >= n_spheres or (edges[:, 0] >= edges[:, 1]).any()):
        raise WireDecodeError("malformed", "MAP: edges must index spheres with i < j")
    points = r.array("<f4", 3 * n_points, "obstacle points").reshape(-1, 3).astype(np.float64)
    distances = r.array("<f4", n_points, "obstacle distances").astype(np.float64)
    frontiers = r.array("<f4", 3 * n_frontiers, "frontiers").reshape(-1, 3).astype(np.float64)
    return MapSnapshot(stamp, version, centers, radii, edges, points, distances, frontiers)


def _decode_path(r: _Reader, stamp: float) -> PlannedPath:
    n = r.count("waypoints", MAX_PATH_WAYPOINTS)
    return PlannedPath(stamp, r.array("<f8", 3 * n, "waypoints").reshape(n, 3))


def _decode_event(r: _Reader, stamp: float) -> Event:
    (level,) = r.unpack("B")
    try:
        event_level = EventLevel(level)
    except ValueError:
        raise WireDecodeError("malformed", f"EVENT: unknown level {level}") from None
    return Event(stamp, event_level, r.text())


_DECODERS = {
    MessageType.ODOMETRY: _decode_odometry,
    MessageType.VIO_FRAME: _decode_vio_frame,
    MessageType.VIO_STATUS: _decode_status,
    MessageType.STATE: _decode_state,
    MessageType.POSE: _decode_pose,
    MessageType.MAP: _decode_map,
    MessageType.PATH: _decode_path,
    MessageType.EVENT: _decode_event,
}


# --- drop accounting --------------------------------------------------------------------------------


class DropCounter:
    """Counts dropped inputs per (key, reason) and logs at most one line per reason every ``log_interval`` s.

    Time is passed in (``now``, seconds on any monotonic clock), so the rate limit is testable.
    """

    def __init__(self, logger: logging.Logger, log_interval: float = 5.0) -> None:
        self.logger = logger
        self.log_interval = log_interval
        self.counts: dict[tuple[str, str], int] = {}
        self._last_log: dict[str, float] = {}
        self._since_log: dict[str, int] = {}

    def drop(self, key: str, reason: str, detail: str, now: float) -> bool:
        """Count one drop; return whether a log line was written."""
        self.counts[(key, reason)] = self.counts.get((key, reason), 0) + 1
        self._since_log[reason] = self._since_log.get(reason, 0) + 1
        last = self._last_log.get(reason)
        if last is not None and now - last < self.log_interval:
            return False
        n = self._since_log.pop(reason)
        self._last_log[reason] = now
        suffix = f" ({n} dropped since the last report)" if n > 1 else ""
        self.logger.warning("dropped input on %s: %s: %s%s", key, reason, detail, suffix)
        return True

    def decode(self, key: str, expected: MessageType, payload: bytes | bytearray | memoryview, now: float) -> Any:
        """Decode ``payload``; on a :class:`WireDecodeError` count it and return None."""
        try:
            return decode(expected, payload)
        except WireDecodeError as e:
            self.drop(key, e.reason, e.detail, now)
            return None

    def total(self, reason: str | None = None) -> int:
        return sum(n for (_, r), n in self.counts.items() if reason is None or r == reason)
