"""The daemon's latest-value store for VIO input: the newest frame and odometry, never a queue.

Out-of-order, repeated or jumping stamps are dropped and counted (two consecutive consistent stamps
after a jump are taken as a VIO restart and accepted); a frame that arrives while the previous one
is still waiting for the mapping worker replaces it (counted as superseded). Ages are measured on the
receiver's clock (``now``, seconds, monotonic) so that the VIO's clock never has to match ours.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from monospheres_daemon.vio import Odometry, TrackingStatus, VioFrame


@dataclass
class VioInbox:
    """Newest VIO frame, odometry and tracking status, with arrival times and drop counters."""

    #: A stamp further ahead of the previous one than this (s) is a clock jump and is dropped.
    max_stamp_jump_s: float = 10.0
    frame: VioFrame | None = None
    odometry: Odometry | None = None
    status: TrackingStatus = TrackingStatus.INITIALISING
    frame_received_at: float = float("-inf")
    odometry_received_at: float = float("-inf")
    status_received_at: float = float("-inf")
    dropped: Counter[str] = field(default_factory=Counter)
    _frame_taken: bool = True
    _last_frame_stamp: float = float("-inf")
    _last_odometry_stamp: float = float("-inf")
    _rejected: dict[str, float] = field(default_factory=dict)

    def offer_frame(self, frame: VioFrame, now: float) -> bool:
        """Keep ``frame`` if it is newer than the last one; returns whether it was kept."""
        if not self._is_next(frame.stamp, self._last_frame_stamp, "frame"):
            return False
        if not self._frame_taken:
            self.dropped["frame_superseded"] += 1
        self.frame, self._frame_taken = frame, False
        self._last_frame_stamp = frame.stamp
        self.frame_received_at = now
        return True

    def take_frame(self) -> VioFrame | None:
        """The newest frame not yet taken (for the mapping worker), or None."""
        if self._frame_taken:
            return None
        self._frame_taken = True
        return self.frame

    def offer_odometry(self, odometry: Odometry, now: float) -> bool:
        if not self._is_next(odometry.stamp, self._last_odometry_stamp, "odometry"):
            return False
        self.odometry = odometry
        self._last_odometry_stamp = odometry.stamp
        self.odometry_received_at = now
        return True

    def offer_status(self, status: TrackingStatus, now: float) -> None:
        self.status = status
        self.status_received_at = now

    def vio_age(self, now: float) -> float:
        """Seconds since the last odometry arrived (inf before the first)."""
        return now - self.odometry_received_at

    def tracking(self, now: float, timeout_s: float) -> bool:
        """Whether the VIO is tracking: status OK and odometry younger than ``timeout_s``."""
        return self.status == TrackingStatus.OK and self.vio_age(now) <= timeout_s

    def _is_next(self, stamp: float, last: float, kind: str) -> bool:
        ok = stamp > last and (last == float("-inf") or stamp - last <= self.max_stamp_jump_s)
        if ok:
            self._rejected.pop(kind, None)
            return True
        candidate = self._rejected.get(kind)
        if candidate is not None and 0.0 < stamp - candidate <= self.max_stamp_jump_s:
            self._rejected.pop(kind)
            self.dropped[f"{kind}_clock_reset"] += 1
            return True
        self._rejected[kind] = stamp
        self.dropped[f"{kind}_out_of_order" if stamp <= last else f"{kind}_stamp_jump"] += 1
        return False
