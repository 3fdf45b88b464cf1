"""OpenVINS messages -> monospheres VIO types: the pure core of the OpenVINS adapter (no I/O, time passed in).

Inputs are decoded ROS messages (rosbags message objects, from CDR or from a bag):

- ``nav_msgs/Odometry`` of the IMU in OpenVINS's ``global`` frame (gravity aligned, z up: the world frame);
  twist in the child (IMU) frame, as OpenVINS publishes it.
- ``sensor_msgs/PointCloud2`` clouds of world points (SLAM and MSCKF features), any field layout.

Each cloud is matched with the odometry at its stamp (a sample within ``stamp_tolerance``, else slerp/lerp between
the two samples around it, waiting up to ``odometry_wait`` for the later one); clouds of several topics with the
same stamp are merged into one :class:`VioFrame` with camera pose ``T_world_imu @ T_imu_cam``; the points of the
last ``point_hold`` seconds that a frame lacks are added to it (:class:`RecentPoints`: an MSCKF feature is in one
cloud only, and the mapping skips frames). ``now`` is the
receive time on any monotonic clock (the bag's record time in replay). Every rejected input is counted in the
injected :class:`DropCounter` under its topic and a reason; nothing raises out of ``feed_*`` or ``poll``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore
from scipy.spatial.transform import Rotation

from monospheres_daemon.geometry import RigidTransform
from monospheres_daemon.recent_points import RecentPoints
from monospheres_daemon.vio import Odometry, TrackingStatus, VioFrame
from monospheres_daemon.wire import DropCounter, VioStatus
from vio_adapters.calibration import CameraCalibration
from vio_adapters.landmarks import LandmarkTracker
from vio_adapters.odometry_buffer import Lookup, OdometryBuffer
from vio_adapters.options import OpenVinsOptions
from vio_adapters.pointcloud2 import CloudPoints, PointCloudError, read_points

ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
_QUATERNION_TOLERANCE = 1e-3
_MAX_PENDING = 64
_ID_BLOCK = 1 << 48  # id range of each cloud topic when ids come from association

_typestore: Typestore | None = None


def ros2_typestore() -> Typestore:
    """The ROS 2 Humble typestore (built once)."""
    global _typestore
    if _typestore is None:
        _typestore = get_typestore(Stores.ROS2_HUMBLE)
    return _typestore


class CdrError(ValueError):
    """A payload that does not deserialize as the expected ROS message type."""


def deserialize_cdr(raw: bytes | memoryview, msgtype: str) -> Any:
    """Deserialize a CDR payload (4-byte encapsulation header included) as ``msgtype``.

    Raises:
        CdrError: truncated, malformed, or another type's payload.
    """
    try:
        return ros2_typestore().deserialize_cdr(bytes(raw), msgtype)
    except Exception as e:  # rosbags raises SerdeError, struct.error, IndexError, UnicodeDecodeError ...
        raise CdrError(f"not a valid {msgtype} CDR payload: {type(e).__name__}: {e}") from None


def topic_key(prefix: str, topic: str) -> str:
    """The zenoh key (or bag topic without its leading slash) of ROS 2 ``topic`` under namespace ``prefix``."""
    prefix, topic = prefix.strip("/"), topic.strip("/")
    return f"{prefix}/{topic}" if prefix else topic


def stamp_seconds(header: Any) -> float:
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def _stamp_key(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _frame_id(name: str) -> str:
    return name.lstrip("/")


@dataclass
class _PendingCloud:
    stamp: float
    arrived: float
    parts: dict[str, CloudPoints] = field(default_factory=dict)


class OpenVinsFrameAssembler:
    """Turns OpenVINS odometry and point clouds into :class:`Odometry`, :class:`VioFrame` and a status."""

    def __init__(self, options: OpenVinsOptions, calibration: CameraCalibration, drops: DropCounter) -> None:
        self.options = options
        self.calibration = calibration
        self.drops = drops
        self.T_body_imu = RigidTransform(Rotation.from_euler("xyz", options.body_imu_rpy).as_matrix())
        self.T_imu_body = self.T_body_imu.inverse()
        self.T_body_cam = self.T_body_imu @ calibration.T_imu_cam
        self.odometry = OdometryBuffer(options.odometry_history, options.max_odometry_gap, options.stamp_tolerance)
        self.trackers = {
            topic: LandmarkTracker(options.association_radius, id_base=i * _ID_BLOCK)
            for i, topic in enumerate(options.cloud_topics)
        }
        self._pending: dict[int, _PendingCloud] = {}
        self._recent = RecentPoints(options.point_hold)
        self._clock_offset: float | None = None  # VIO stamp - receive time of the first accepted odometry
        self._last_odometry_at: float | None = None
        self._lost = False

    # --- odometry ----------------------------------------------------------------------------------

    def feed_odometry(self, msg: Any, now: float) -> Odometry | None:
        """Check and convert an odometry message; returns the accepted :class:`Odometry` (body pose) or None."""
        topic = self.options.odometry_topic
        try:
            odom = self._convert_odometry(msg)
        except _Rejected as e:
            self.drops.drop(topic, e.reason, e.detail, now)
            return None
        except (AttributeError, TypeError, ValueError) as e:
            self.drops.drop(topic, "wrong_type", f"not a nav_msgs/Odometry: {e}", now)
            return None
        last = self._last_odometry_at
        if self._lost or (last is not None and now - last > self.options.lost_timeout):
            self._reset()
        newest = self.odometry.newest
        if newest is not None and odom.stamp <= newest.stamp:
            reason = "duplicate_stamp" if odom.stamp == newest.stamp else "stamp_backwards"
            self.drops.drop(topic, reason, f"stamp {odom.stamp:.6f} s after {newest.stamp:.6f} s", now)
            return None
        if self._is_future(odom.stamp, now):
            self.drops.drop(topic, "future_stamp", f"stamp {odom.stamp:.3f} s is ahead of the stream", now)
            return None
        if self._clock_offset is None:
            self._clock_offset = odom.stamp - now
        self.odometry.add(odom)
        self._last_odometry_at = now
        return odom

    def _convert_odometry(self, msg: Any) -> Odometry:
        world, imu = self.options.world_frame, self.options.imu_frame
        if _frame_id(msg.header.frame_id) != world:
            raise _Rejected("unknown_frame", f"odometry frame {msg.header.frame_id!r}, expected {world!r}")
        if _frame_id(msg.child_frame_id) != imu:
            raise _Rejected("unknown_frame", f"odometry child frame {msg.child_frame_id!r}, expected {imu!r}")
        stamp = stamp_seconds(msg.header)
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
        values = np.array([stamp, p.x, p.y, p.z, q.x, q.y, q.z, q.w, lin.x, lin.y, lin.z, ang.x, ang.y, ang.z])
        if not np.isfinite(values).all():
            raise _Rejected("non_finite", "NaN or inf in the odometry stamp, pose or twist")
        quat = values[4:8]
        if abs(np.linalg.norm(quat) - 1.0) > _QUATERNION_TOLERANCE:
            raise _Rejected("bad_rotation", f"odometry quaternion norm {np.linalg.norm(quat):.4f}")
        T_world_imu = RigidTransform.from_quaternion(quat / np.linalg.norm(quat), values[1:4])
        cov = np.asarray(msg.pose.covariance, dtype=np.float64).reshape(6, 6)
        if np.isinf(cov).any():
            raise _Rejected("non_finite", "inf in the odometry covariance")
        rot = np.eye(6)
        rot[3:, 3:] = self.T_body_imu.rotation
        return Odometry(
            stamp=stamp,
            T_world_body=T_world_imu @ self.T_imu_body,
            velocity=T_world_imu.rotation @ values[8:11],
            angular_velocity=self.T_body_imu.rotation @ values[11:14],
            pose_covariance=rot @ cov @ rot.T,
        )

    # --- clouds ------------------------------------------------------------------------------------

    def feed_cloud(self, topic: str, msg: Any, now: float) -> None:
        """Queue a cloud of ``topic`` (one of ``options.cloud_topics``) until its odometry is known."""
        if topic not in self.trackers:
            self.drops.drop(topic, "unknown_topic", f"not one of {list(self.trackers)}", now)
            return
        try:
            if _frame_id(msg.header.frame_id) != self.options.world_frame:
                self.drops.drop(topic, "unknown_frame", f"cloud frame {msg.header.frame_id!r}", now)
                return
            stamp, key = stamp_seconds(msg.header), _stamp_key(msg.header)
            points = read_points(msg, self.options.id_field, self.options.variance_field)
        except PointCloudError as e:
            self.drops.drop(topic, e.reason, e.detail, now)
            return
        except (AttributeError, TypeError, ValueError) as e:
            self.drops.drop(topic, "wrong_type", f"not a sensor_msgs/PointCloud2: {e}", now)
            return
        if len(points.xyz) > self.options.max_points:
            self.drops.drop(topic, "too_many_points", f"{len(points.xyz)} > {self.options.max_points}", now)
            return
        if self._is_future(stamp, now):
            self.drops.drop(topic, "future_stamp", f"cloud stamp {stamp:.3f} s is ahead of the stream", now)
            return
        pending = self._pending.get(key)
        if pending is None:
            if len(self._pending) >= _MAX_PENDING:
                oldest = min(self._pending)
                self.drops.drop(topic, "pending_overflow", f"cloud at {self._pending.pop(oldest).stamp:.3f} s", now)
            pending = self._pending[key] = _PendingCloud(stamp, now)
        if topic in pending.parts:
            self.drops.drop(topic, "duplicate_stamp", f"second cloud at {stamp:.6f} s", now)
            return
        pending.parts[topic] = points

    def poll(self, now: float) -> list[VioFrame]:
        """Frames whose odometry is now known; drops clouds that waited too long. Also detects tracking loss."""
        if self._last_odometry_at is not None and now - self._last_odometry_at > self.options.lost_timeout:
            self._lost = True
        frames: list[VioFrame] = []
        for key in sorted(self._pending):
            pending = self._pending[key]
            complete = len(pending.parts) == len(self.trackers) or now - pending.arrived >= self.options.merge_wait
            if not complete:
                continue
            lookup = self.odometry.pose_at(pending.stamp)
            topics = ",".join(pending.parts)
            if lookup.status is Lookup.WAIT and now - pending.arrived < self.options.odometry_wait:
                continue
            del self._pending[key]
            if lookup.status is Lookup.FOUND:
                frame = self._frame(pending, lookup.pose, now)
                if frame is not None:
                    frames.append(frame)
            elif lookup.status is Lookup.WAIT:
                self.drops.drop(topics, "no_odometry", f"no odometry at or after {pending.stamp:.3f} s", now)
            elif lookup.status is Lookup.TOO_OLD:
                self.drops.drop(topics, "odometry_too_old", f"cloud at {pending.stamp:.3f} s predates odometry", now)
            else:
                self.drops.drop(topics, "odometry_gap", f"no odometry brackets {pending.stamp:.3f} s closely", now)
        return frames

    def _frame(self, pending: _PendingCloud, T_world_body: RigidTransform, now: float) -> VioFrame | None:
        T_world_cam = T_world_body @ self.T_body_cam
        cam = T_world_cam.translation
        ids, positions, quality = [], [], []
        for topic in (t for t in self.trackers if t in pending.parts):  # configured order, not arrival order
            part = pending.parts[topic]
            xyz = part.xyz
            finite = np.isfinite(xyz).all(axis=1)
            if part.variance is not None:
                finite &= np.isfinite(part.variance) & (part.variance >= 0)
            if not finite.all():
                self.drops.drop(topic, "non_finite", f"{int((~finite).sum())} points with NaN/inf dropped", now)
            keep = finite & (np.linalg.norm(np.where(finite[:, None], xyz, 0.0), axis=1) > self.options.origin_epsilon)
            xyz = xyz[keep]
            tracker = self.trackers[topic]
            if part.ids is not None:
                part_ids = part.ids[keep]
                distance = tracker.remember(xyz, part_ids, cam)
            else:
                part_ids, distance = tracker.associate(xyz, cam)
            ids.append(part_ids)
            positions.append(xyz)
            quality.append(np.sqrt(part.variance[keep]) if part.variance is not None else distance)
        all_ids = np.concatenate(ids)
        if len(all_ids) == 0:
            self.drops.drop(",".join(pending.parts), "empty_cloud", f"no points at {pending.stamp:.3f} s", now)
            return None
        _, first = np.unique(all_ids, return_index=True)
        first.sort()
        return self._recent.apply(VioFrame(
            pending.stamp, T_world_cam, self.calibration.camera, all_ids[first],
            np.concatenate(positions)[first], np.concatenate(quality)[first],
        ))  # fmt: skip

    # --- status ------------------------------------------------------------------------------------

    def status(self, now: float) -> VioStatus:
        """The tracking status at receive time ``now``; the stamp is on the VIO clock when known."""
        stamp = now + self._clock_offset if self._clock_offset is not None else 0.0
        if self._last_odometry_at is None:
            waiting = f"waiting for odometry on {self.options.odometry_topic}"
            return VioStatus(stamp, TrackingStatus.INITIALISING, waiting)
        silence = now - self._last_odometry_at
        if silence > self.options.lost_timeout:
            return VioStatus(stamp, TrackingStatus.LOST, f"no odometry for {silence:.1f} s")
        return VioStatus(stamp, TrackingStatus.OK, "tracking")

    def _is_future(self, stamp: float, now: float) -> bool:
        return self._clock_offset is not None and stamp - now > self._clock_offset + self.options.max_future

    def _reset(self) -> None:
        """Forget the stream after a loss: OpenVINS may have restarted with a new clock and a new map."""
        self.odometry.clear()
        for tracker in self.trackers.values():
            tracker.reset()
        self._recent.reset()
        self._pending.clear()
        self._clock_offset = None
        self._lost = False


class _Rejected(Exception):
    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason
        self.detail = detail
