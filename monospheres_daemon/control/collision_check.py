"""Live-cloud collision check: the predicted trajectory against the newest tracked VIO points (world ENU)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from monospheres_daemon.geometry import FloatArray


@dataclass(frozen=True)
class CollisionVerdict:
    """Outcome of :func:`check_trajectory`.

    ``time_to_hit_s`` and ``sample_index`` name the first predicted sample closer than the safety
    distance (``inf`` / -1 without a hit); ``closest_distance`` (m) is the smallest sample-to-point
    distance over the whole prediction and ``point_index`` the live point it belongs to (at the first hit
    if there is one; -1 without points). ``ignored_points`` counts non-finite live points dropped.
    """

    hit: bool
    time_to_hit_s: float
    closest_distance: float
    point_index: int
    sample_index: int
    ignored_points: int = 0


#: A sample counts as approaching a point only if it is this much (m) nearer to it than the first sample.
APPROACH_TOLERANCE = 0.02


def check_trajectory(predicted: FloatArray, live_points: FloatArray, safety_distance: float,
                     sample_dt: float) -> CollisionVerdict:
    """Whether positions ``predicted`` ``(T, 3)`` (sample k at ``k * sample_dt`` s, sample 0 where the vehicle
    is now) come closer than ``safety_distance`` (m, centre to point, the vehicle radius included: the paper's
    1.0 m) to any of ``live_points`` ``(N, 3)``.

    A sample hits a point only if it is also nearer to that point than sample 0 is: a vehicle that already
    is within the safety distance of a point (stopped next to a wall, or planned past it closer than the
    live check allows) may move away or along but never closer, instead of being stopped by every path.
    Non-finite points and samples are ignored (points are counted in the verdict); no points, no hit.
    """
    pts = np.asarray(live_points, dtype=np.float64).reshape(-1, 3)
    finite = np.isfinite(pts).all(axis=1)
    ignored = int((~finite).sum())
    pts = pts[finite]
    traj = np.asarray(predicted, dtype=np.float64).reshape(-1, 3)
    samples = np.flatnonzero(np.isfinite(traj).all(axis=1))
    if len(pts) == 0 or len(samples) == 0:
        return CollisionVerdict(False, np.inf, np.inf, -1, -1, ignored)
    tree = cKDTree(pts)
    at = traj[samples]
    distance, nearest = tree.query(at, k=1)
    point_ids = np.flatnonzero(finite)
    closest = int(np.argmin(distance))
    near = tree.query_ball_point(at, safety_distance)
    counts = np.fromiter((len(c) for c in near), dtype=np.int64, count=len(near))
    if counts.sum() == 0:
        return CollisionVerdict(False, np.inf, float(distance[closest]), int(point_ids[nearest[closest]]), -1,
                                ignored)
    which = np.repeat(np.arange(len(at)), counts)
    point = np.concatenate([np.asarray(c, dtype=np.int64) for c in near if len(c)])
    d_now = np.linalg.norm(pts[point] - at[0], axis=1)
    d_then = np.linalg.norm(pts[point] - at[which], axis=1)
    approach = np.flatnonzero(d_then < d_now - APPROACH_TOLERANCE)
    if len(approach) == 0:
        return CollisionVerdict(False, np.inf, float(distance[closest]), int(point_ids[nearest[closest]]), -1,
                                ignored)
    first = int(approach[0])  # pairs are in sample order
    k = int(which[first])
    return CollisionVerdict(True, float(samples[k] * sample_dt), float(distance[closest]),
                            int(point_ids[point[first]]), int(samples[k]), ignored)
