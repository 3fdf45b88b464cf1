"""A short history of odometry samples and the pose at any stamp between two of them."""

from __future__ import annotations

from bisect import bisect_left
from collections import deque
from dataclasses import dataclass
from enum import Enum

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from monospheres_daemon.geometry import RigidTransform
from monospheres_daemon.vio import Odometry


class Lookup(Enum):
    """Outcome of :meth:`OdometryBuffer.pose_at`."""

    FOUND = "found"
    WAIT = "wait"  # the stamp is after the newest sample: a later sample may still come
    TOO_OLD = "too_old"  # the stamp is before the oldest sample kept
    GAP = "gap"  # the bracketing samples are further apart than allowed


@dataclass(frozen=True)
class PoseLookup:
    status: Lookup
    pose: RigidTransform | None = None


class OdometryBuffer:
    """Odometry samples of the last ``history`` seconds, in strictly increasing stamp order."""

    def __init__(self, history: float, max_gap: float, stamp_tolerance: float) -> None:
        self.history = history
        self.max_gap = max_gap
        self.stamp_tolerance = stamp_tolerance
        self._samples: deque[Odometry] = deque()
        self._stamps: deque[float] = deque()

    def __len__(self) -> int:
        return len(self._samples)

    @property
    def newest(self) -> Odometry | None:
        return self._samples[-1] if self._samples else None

    def add(self, odom: Odometry) -> None:
        """Append a sample; its stamp must be later than the newest (the caller checks)."""
        self._samples.append(odom)
        self._stamps.append(odom.stamp)
        while self._stamps[0] < odom.stamp - self.history:
            self._samples.popleft()
            self._stamps.popleft()

    def clear(self) -> None:
        self._samples.clear()
        self._stamps.clear()

    def pose_at(self, stamp: float) -> PoseLookup:
        """The body pose at ``stamp`` (s): a sample within ``stamp_tolerance``, or slerp/lerp between neighbours."""
        if not self._samples:
            return PoseLookup(Lookup.WAIT)
        stamps = self._stamps
        i = bisect_left(stamps, stamp)
        for j in (i - 1, i):
            if 0 <= j < len(stamps) and abs(stamps[j] - stamp) <= self.stamp_tolerance:
                return PoseLookup(Lookup.FOUND, self._samples[j].T_world_body)
        if i == len(stamps):
            return PoseLookup(Lookup.WAIT)
        if i == 0:
            return PoseLookup(Lookup.TOO_OLD)
        a, b = self._samples[i - 1], self._samples[i]
        if b.stamp - a.stamp > self.max_gap:
            return PoseLookup(Lookup.GAP)
        return PoseLookup(Lookup.FOUND, interpolate(a, b, stamp))


def interpolate(a: Odometry, b: Odometry, stamp: float) -> RigidTransform:
    """Pose at ``stamp`` between samples ``a`` and ``b``: slerp of the rotation, lerp of the translation."""
    s = (stamp - a.stamp) / (b.stamp - a.stamp)
    rotations = Rotation.from_matrix(np.stack([a.T_world_body.rotation, b.T_world_body.rotation]))
    rotation = Slerp([0.0, 1.0], rotations)([s]).as_matrix()[0]
    translation = (1 - s) * a.T_world_body.translation + s * b.T_world_body.translation
    return RigidTransform(rotation, translation)
