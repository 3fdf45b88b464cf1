"""The VIO input types: what the simulator and the OpenVINS adapter produce and the mapping consumes.

All positions are in the world frame (metres), timestamps in seconds on the VIO's clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from monospheres_daemon.geometry import BoolArray, CameraModel, FloatArray, RigidTransform


class TrackingStatus(IntEnum):
    """State of the VIO estimator."""

    INITIALISING = 0
    OK = 1
    LOST = 2


@dataclass(frozen=True)
class VioFrame:
    """Sparse SLAM points tracked in one camera frame.

    Attributes:
        stamp: time of the image (s).
        T_world_cam: camera pose in the world frame at ``stamp`` (OpenCV optical camera frame).
        camera: the camera model that produced the image; used for every projection of this frame.
        ids: ``(N,)`` int64 landmark ids, stable across frames while a landmark is tracked.
        positions: ``(N, 3)`` world positions (m).
        quality: ``(N,)`` position uncertainty (m): the depth standard deviation when the estimator
            provides it, else the distance from which the point was observed. Smaller is better;
            the mapping keeps points with ``quality < gamma``.
        held: ``(N,)`` bool, True for a point that this frame does not measure but repeats from an
            earlier report (:class:`~monospheres_daemon.recent_points.RecentPoints`); it may be hidden
            from this camera, so the mapping does not trust it as a line of sight. None: no point is held.
    """

    stamp: float
    T_world_cam: RigidTransform
    camera: CameraModel
    ids: np.ndarray
    positions: FloatArray
    quality: FloatArray
    held: BoolArray | None = None

    def __post_init__(self) -> None:
        ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        pos = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)
        q = np.asarray(self.quality, dtype=np.float64).reshape(-1)
        held = np.zeros(len(ids), dtype=bool) if self.held is None else np.asarray(self.held, dtype=bool).reshape(-1)
        if not (len(ids) == len(pos) == len(q) == len(held)):
            raise ValueError(
                f"VioFrame arrays differ in length: ids {len(ids)}, positions {len(pos)}, quality {len(q)}, "
                f"held {len(held)}"
            )
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "quality", q)
        object.__setattr__(self, "held", held)

    @property
    def camera_position(self) -> FloatArray:
        return self.T_world_cam.translation

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class Odometry:
    """Estimated body (IMU) state.

    Attributes:
        stamp: time (s).
        T_world_body: body pose in the world frame (body FLU).
        velocity: ``(3,)`` linear velocity in the world frame (m/s).
        angular_velocity: ``(3,)`` body rates in the body frame (rad/s).
        pose_covariance: ``(6, 6)`` covariance of (position m, rotation rad), NaN where unknown.
    """

    stamp: float
    T_world_body: RigidTransform
    velocity: FloatArray = field(default_factory=lambda: np.zeros(3))
    angular_velocity: FloatArray = field(default_factory=lambda: np.zeros(3))
    pose_covariance: FloatArray = field(default_factory=lambda: np.full((6, 6), np.nan))

    def __post_init__(self) -> None:
        object.__setattr__(self, "velocity", np.asarray(self.velocity, dtype=np.float64).reshape(3))
        object.__setattr__(self, "angular_velocity", np.asarray(self.angular_velocity, dtype=np.float64).reshape(3))
        object.__setattr__(self, "pose_covariance", np.asarray(self.pose_covariance, dtype=np.float64).reshape(6, 6))
