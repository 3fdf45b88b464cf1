"""The flown trail: where the vehicle has been, as a way back across a split in the sphere graph.

The path the vehicle flew is evidence of free space that no later map point can take back: it was
flown without a collision. Spheres shrink as points arrive, and a passage the vehicle flew through can
shrink below the planning radius, splitting the graph behind the vehicle. The frontiers of the far part
then look unreachable, and the map looks done though it is not (seen with OpenVINS-style reporting in
the cave world). :class:`FlownTrail` keeps the flown positions about ``spacing`` apart;
:func:`trail_crossings` finds the stretches of it that lead from a reachable free ball to an
unreachable one, for the planning cycle to fly back along (the live-cloud check guards that flight
as it guards every other).

World frame (the map's), metres.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from monospheres_daemon.geometry import BoolArray, FloatArray

#: Distance (m) between consecutive trail points.
TRAIL_SPACING = 1.0
#: Trail points kept (the oldest go first): 20 km at the default spacing.
TRAIL_CAPACITY = 20_000


class FlownTrail:
    """The vehicle's flown positions, one kept every ``spacing`` metres, at most ``capacity`` of them."""

    def __init__(self, spacing: float = TRAIL_SPACING, capacity: int = TRAIL_CAPACITY) -> None:
        if not spacing > 0.0 or capacity < 2:
            raise ValueError("the trail needs a positive spacing and room for two points")
        self.spacing = spacing
        self._points: deque[FloatArray] = deque(maxlen=capacity)

    def add(self, position: FloatArray) -> None:
        """Record the vehicle at ``position`` ``(3,)`` if it is ``spacing`` from the last point kept.

        A non-finite position is ignored (the planning cycle holds on it anyway).
        """
        p = np.asarray(position, dtype=np.float64).reshape(3)
        if not np.isfinite(p).all():
            return
        if not self._points or np.linalg.norm(p - self._points[-1]) >= self.spacing:
            self._points.append(p.copy())

    @property
    def points(self) -> FloatArray:
        """``(N, 3)`` trail points, oldest first."""
        return np.array(self._points, dtype=np.float64).reshape(-1, 3)


@dataclass(frozen=True)
class TrailCrossing:
    """A stretch of the trail from a point in a reachable free ball to one in an unreachable free ball.

    Attributes:
        near: index of the trail point in the reachable free ball.
        far: index of the trail point in the unreachable free ball (before or after ``near``).
        length: length (m) of the trail between them.
    """

    near: int
    far: int
    length: float

    def waypoints(self, points: FloatArray) -> FloatArray:
        """The trail points ``(K, 3)`` from ``near`` to ``far``, both included."""
        lo, hi = sorted((self.near, self.far))
        stretch = np.asarray(points, dtype=np.float64)[lo:hi + 1]
        return stretch if self.near <= self.far else stretch[::-1]


def trail_crossings(points: FloatArray, in_reachable: BoolArray, in_unreachable: BoolArray,
                    max_length: float) -> list[TrailCrossing]:
    """The direct crossings of the trail ``(N, 3)`` from reachable to unreachable free space, shortest first.

    ``in_reachable`` and ``in_unreachable`` (``(N,)`` each) say whether each trail point lies in a free
    ball the vehicle can reach, or in one it cannot (a point in both counts as reachable). A crossing is
    a pair of consecutive labelled points, one of each kind, with only unlabelled points between them
    (the stretch where the graph has no usable sphere), and at most ``max_length`` (m) of trail long.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    near = np.asarray(in_reachable, dtype=bool).reshape(-1)
    far = np.asarray(in_unreachable, dtype=bool).reshape(-1) & ~near
    if len(pts) < 2 or len(near) != len(pts) or len(far) != len(pts):
        return []
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    labelled = np.flatnonzero(near | far)
    a, b = labelled[:-1], labelled[1:]
    change = near[a] != near[b]
    a, b = a[change], b[change]
    lengths = along[b] - along[a]
    keep = lengths <= max_length
    crossings = [TrailCrossing(int(i) if near[i] else int(j), int(j) if near[i] else int(i), float(d))
                 for i, j, d in zip(a[keep], b[keep], lengths[keep], strict=True)]
    return sorted(crossings, key=lambda c: c.length)
