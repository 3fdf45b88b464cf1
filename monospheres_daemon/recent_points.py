"""Points held in the VIO stream for a while after their last report (world frame, m; stamps in s).

OpenVINS publishes each MSCKF feature only in the update that uses it, so one of its frames holds few
points, and the mapping, which takes the newest frame when it is free, never sees the points of the
frames it skips. :class:`RecentPoints` adds to each frame the points reported within ``hold`` seconds
before it and missing from it, at their last reported position and flagged ``held``, so that a frame
carries what the VIO has located recently, as a tracker that reports every track in every frame does.
A held point may have gone out of sight since (an MSCKF feature is often reported as its track ends),
so the mapping does not let one hidden behind a nearer surface open free space. The OpenVINS
adapter applies it (``vio.openvins.point_hold``), and so does the simulated VIO in its OpenVINS-style
mode (``sim.sensor.point_hold``).
"""

from __future__ import annotations

import numpy as np

from monospheres_daemon.vio import VioFrame


class RecentPoints:
    """Each id's last reported position and quality, kept for ``hold`` seconds (0: frames pass unchanged)."""

    def __init__(self, hold: float) -> None:
        self.hold = hold
        self.reset()

    def reset(self) -> None:
        """Forget every point (after a tracking loss: the VIO may restart with a new map)."""
        self._ids = np.zeros(0, dtype=np.int64)
        self._positions = np.zeros((0, 3))
        self._quality = np.zeros(0)
        self._stamps = np.zeros(0)
        self._newest = -np.inf  # stamp (s) of the newest frame applied

    def apply(self, frame: VioFrame) -> VioFrame:
        """``frame`` with the held points it lacks appended and flagged (its own points first, in their order).

        Points reported more than ``hold`` before ``frame.stamp`` are forgotten; a frame older than the newest
        one applied (out of order) is returned unchanged and changes nothing.
        """
        if self.hold <= 0.0:
            return frame
        if frame.stamp < self._newest:
            return frame
        self._newest = frame.stamp
        recent = self._stamps >= frame.stamp - self.hold
        missing = recent & ~np.isin(self._ids, frame.ids)
        out = VioFrame(
            frame.stamp, frame.T_world_cam, frame.camera,
            np.concatenate([frame.ids, self._ids[missing]]),
            np.vstack([frame.positions, self._positions[missing]]),
            np.concatenate([frame.quality, self._quality[missing]]),
            np.concatenate([frame.held, np.ones(int(missing.sum()), dtype=bool)]),
        )  # fmt: skip
        self._ids = out.ids
        self._positions = out.positions
        self._quality = out.quality
        self._stamps = np.concatenate([np.full(len(frame.ids), frame.stamp), self._stamps[missing]])
        return out
