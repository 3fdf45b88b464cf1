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


def check_trajectory(predicted: FloatArray, live_points: FloatArray, safety_distance: float,
                     sample_dt: float) -> CollisionVerdict:
    """Whether positions ``predicted`` ``(T, 3)`` (sample k at ``k * sample_dt`` s) pass closer than
    ``safety_distance`` (m, centre to point, the vehicle radius included: the paper's 1.0 m) to any of
    ``live_points`` ``(N, 3)``.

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
    distance, nearest = cKDTree(pts).query(traj[samples], k=1)
    point_ids = np.flatnonzero(finite)[nearest]
    closest = int(np.argmin(distance))
    hits = np.flatnonzero(distance < safety_distance)
    if len(hits) == 0:
        return CollisionVerdict(False, np.inf, float(distance[closest]), int(point_ids[closest]), -1, ignored)
    first = int(hits[0])
    return CollisionVerdict(True, float(samples[first] * sample_dt), float(distance[closest]),
                            int(point_ids[first]), int(samples[first]), ignored)
