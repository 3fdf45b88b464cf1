"""Geofence: the predicted trajectory must stay inside the exploration box shrunk by a margin (world ENU).

The margin applies to the sides and the top; the floor of the box is the ground, which the map's
obstacle points already keep the vehicle off, so a margin there would forbid low flight for nothing.

A trajectory that starts outside the fenced region (a stop's braking can carry the vehicle a little past
the margin) breaches only where it goes farther out than its start: otherwise every trajectory, also
the one back inside, would breach at once, and the vehicle would hover at the fence for good.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from monospheres_daemon.geometry import Box, FloatArray


@dataclass(frozen=True)
class GeofenceVerdict:
    """Outcome of :func:`check_geofence`.

    ``breach`` when some sample leaves the shrunk box (farther than the first sample, if that lies
    outside); ``time_to_breach_s`` / ``sample_index`` name the first such sample (``inf`` / -1
    otherwise). ``max_violation`` (m) is the farthest any sample lies outside the shrunk box (<= 0 when
    all are inside: minus the smallest inner clearance). Non-finite samples count as breaches.
    """

    breach: bool
    time_to_breach_s: float
    sample_index: int
    max_violation: float


def check_geofence(predicted: FloatArray, box: Box, margin: float, sample_dt: float) -> GeofenceVerdict:
    """Check positions ``predicted`` ``(T, 3)`` (sample k at ``k * sample_dt`` s); one position is ``(3,)``."""
    traj = np.asarray(predicted, dtype=np.float64).reshape(-1, 3)
    if len(traj) == 0:
        return GeofenceVerdict(False, np.inf, -1, -np.inf)
    lo, hi = fence_limits(box, margin)
    with np.errstate(invalid="ignore"):
        violation = np.maximum(lo - traj, traj - hi).max(axis=1)
    violation = np.where(np.isfinite(violation), violation, np.inf)
    start = float(violation[0])
    outside = np.flatnonzero(violation > (max(start, 0.0) if np.isfinite(start) else 0.0))
    if len(outside) == 0:
        return GeofenceVerdict(False, np.inf, -1, float(violation.max()))
    first = int(outside[0])
    return GeofenceVerdict(True, first * sample_dt, first, float(violation.max()))


def fence_limits(box: Box, margin: float) -> tuple[FloatArray, FloatArray]:
    """The corners ``(lo, hi)`` of the fenced region: ``box`` shrunk by ``margin`` except at its floor."""
    return box.lo + np.array([margin, margin, 0.0]), box.hi - margin


def inside_fence(position: FloatArray, box: Box, margin: float) -> bool:
    """Whether ``position`` ``(3,)`` lies inside the fenced region (non-finite: no)."""
    p = np.asarray(position, dtype=np.float64).reshape(3)
    lo, hi = fence_limits(box, margin)
    return bool(np.isfinite(p).all() and (p >= lo).all() and (p <= hi).all())
