"""Exact tests of points and straight segments against a union of balls (world frame, metres).

The balls are the map's spheres already shrunk by the vehicle radius, so "inside the union" means
"the vehicle's centre may be here". Segments are tested exactly: every ball cuts the segment in one
parameter interval, and the segment is free iff these intervals cover [0, 1].
"""

from __future__ import annotations

import numpy as np

from monospheres_daemon.geometry import BoolArray, FloatArray

#: Tolerance (m) for points on a ball's surface and for touching intervals.
TOLERANCE = 1e-9


def as_points(array: object) -> FloatArray:
    """``array`` as ``(N, 3)`` float64 points; anything else (wrong shape or type) gives ``(0, 3)``."""
    a = _as_float(array)
    return a if a is not None and a.ndim == 2 and a.shape[1] == 3 else np.zeros((0, 3))


def as_values(array: object) -> FloatArray:
    """``array`` as ``(N,)`` float64 values; anything else gives ``(0,)``."""
    a = _as_float(array)
    return a if a is not None and a.ndim == 1 else np.zeros(0)


def _as_float(array: object) -> FloatArray | None:
    try:
        return np.asarray(array, dtype=np.float64)
    except (TypeError, ValueError):
        return None


def points_in_balls(points: FloatArray, centers: FloatArray, radii: FloatArray) -> BoolArray:
    """Whether each of ``(N, 3)`` points lies in at least one ball ``(M, 3)``, ``(M,)``."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(centers) == 0:
        return np.zeros(len(p), dtype=bool)
    d2 = ((p[:, None, :] - centers[None, :, :]) ** 2).sum(axis=2)
    return (d2 <= (radii[None, :] + TOLERANCE) ** 2).any(axis=1)


def segments_in_balls(starts: FloatArray, ends: FloatArray, centers: FloatArray, radii: FloatArray) -> BoolArray:
    """Whether each segment ``starts[k] -> ends[k]`` (``(N, 3)`` each) lies in the union of the balls.

    Cost O(N * M log M); callers pass only the balls near the segments.
    """
    p0 = np.asarray(starts, dtype=np.float64).reshape(-1, 3)
    p1 = np.asarray(ends, dtype=np.float64).reshape(-1, 3)
    if len(p0) == 0:
        return np.zeros(0, dtype=bool)
    if len(centers) == 0:
        return np.zeros(len(p0), dtype=bool)
    d = p1 - p0
    length2 = (d * d).sum(axis=1)
    f = p0[:, None, :] - centers[None, :, :]
    a = np.maximum(length2, 1e-300)[:, None]
    b = 2.0 * (f * d[:, None, :]).sum(axis=2)
    c = (f * f).sum(axis=2) - (radii[None, :] + TOLERANCE) ** 2
    disc = b * b - 4.0 * a * c
    hit = disc >= 0.0
    root = np.sqrt(np.where(hit, disc, 0.0))
    t_in = np.where(hit, (-b - root) / (2.0 * a), np.inf)
    t_out = np.where(hit, (-b + root) / (2.0 * a), -np.inf)
    t_in = np.maximum(t_in, 0.0)
    t_out = np.minimum(t_out, 1.0)
    empty = t_out < t_in
    t_in[empty] = np.inf
    t_out[empty] = -np.inf
    order = np.argsort(t_in, axis=1)
    t_in = np.take_along_axis(t_in, order, axis=1)
    t_out = np.take_along_axis(t_out, order, axis=1)
    reach = np.maximum.accumulate(t_out, axis=1)
    eps = TOLERANCE / np.sqrt(np.maximum(length2, 1e-300))[:, None]
    previous = np.concatenate([np.zeros((len(p0), 1)), reach[:, :-1]], axis=1)
    gap = (t_in > previous + eps) & (previous < 1.0 - eps)
    covered = ~gap.any(axis=1) & (reach[:, -1] >= 1.0 - eps[:, 0])
    degenerate = length2 <= TOLERANCE**2
    if degenerate.any():
        covered[degenerate] = points_in_balls(p0[degenerate], centers, radii)
    return covered
