"""Slope-limited paths: steep climbs and descents folded into zigzags the forward camera can see.

Forward-facing flight keeps the direction of motion in the camera's view horizontally; a fixed forward
camera sees only a band of elevations (the simulated one about +-60 degrees), so a steep or vertical
segment is flown blind, onto a roof or into a ceiling that was never in view. Each segment of a planned
path that climbs or descends more steeply than ``max_slope`` (rad above or below the horizontal) by
more than :data:`MIN_FOLDED_RISE` is replaced by a zigzag of ``2k`` legs (``k`` = 1 to
:data:`MAX_FOLDS`) at exactly ``max_slope``: each leg goes out sideways and comes back to the original
segment, so the vehicle faces, and sees, where it is going. A zigzag is used only if every leg passes the
caller's free-space test; where none fits, the steep segment is kept.

World frame ENU, metres and radians. Pure.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from monospheres_daemon.geometry import BoolArray, CameraModel, FloatArray

#: A steep segment that climbs or descends less than this (m) is flown as it is.
MIN_FOLDED_RISE = 0.5
#: At most this many out-and-back folds per steep segment.
MAX_FOLDS = 4
#: Horizontal directions tried for a vertical segment, evenly spaced from the preferred one.
VERTICAL_DIRECTIONS = 8
#: The slope limit should stay this far (rad, 15 degrees) inside the camera's vertical half field of view.
FOV_MARGIN = 0.26
#: Legs are made this much flatter than ``max_slope`` so that they pass the slope test with rounding.
_SLOPE_SLACK = 1.02

SegmentTest = Callable[[FloatArray, FloatArray], BoolArray]


def is_steep(start: FloatArray, end: FloatArray, max_slope: float) -> bool:
    """Whether the segment climbs or descends more than ``max_slope`` and more than :data:`MIN_FOLDED_RISE`."""
    d = np.asarray(end, dtype=np.float64) - np.asarray(start, dtype=np.float64)
    rise = abs(float(d[2]))
    return rise > MIN_FOLDED_RISE and rise > math.tan(max_slope) * math.hypot(d[0], d[1]) + 1e-9


def slope_limit_warning(max_slope: float, camera: CameraModel) -> str | None:
    """Why ``max_slope`` (rad) is too steep for ``camera``, or ``None`` if it stays :data:`FOV_MARGIN` inside
    the camera's vertical half field of view."""
    half = camera.vertical_half_fov()
    if max_slope <= half - FOV_MARGIN:
        return None
    return (f"exploration.max_path_slope {math.degrees(max_slope):.0f} deg is too steep for this camera "
            f"(+-{math.degrees(half):.0f} deg vertical field of view): set it to at most "
            f"{math.degrees(half - FOV_MARGIN):.0f} deg ({half - FOV_MARGIN:.2f} rad), or steep paths are flown blind")


def limit_slope(waypoints: FloatArray, segments_free: SegmentTest, max_slope: float) -> FloatArray:
    """``(K', 3)`` waypoints: ``waypoints`` ``(K, 3)`` with every steep segment folded where it fits.

    ``segments_free(starts, ends)`` tells for ``(N, 3)`` segment ends whether each segment lies in free
    space. ``max_slope >= pi/2`` returns the path unchanged.
    """
    w = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
    if len(w) < 2 or max_slope >= math.pi / 2:
        return w
    out = [w[0]]
    previous = None  # horizontal direction of the last leg flown, preferred for a vertical segment
    for a, b in zip(w[:-1], w[1:], strict=True):
        if is_steep(a, b, max_slope):
            folds = _fold(a, b, segments_free, max_slope, previous)
            if folds is not None:
                out.extend(folds)
        out.append(b)
        flat = out[-1][:2] - out[-2][:2]
        if np.hypot(*flat) > 1e-6:
            previous = flat / np.hypot(*flat)
    return np.array(out)


def _fold(a: FloatArray, b: FloatArray, segments_free: SegmentTest, max_slope: float,
          previous: FloatArray | None) -> list[FloatArray] | None:
    """The inner points of the first zigzag from ``a`` to ``b`` whose legs are free, fewest folds first."""
    d = b - a
    run = math.hypot(d[0], d[1])
    tan = math.tan(max_slope) / _SLOPE_SLACK
    for k in range(1, MAX_FOLDS + 1):
        leg_run = abs(d[2]) / (2 * k) / tan  # horizontal length each leg needs
        along = run / (2 * k)
        offset = math.sqrt(max(leg_run**2 - along**2, 0.0))
        for side in _sideways(d, previous):
            fractions = np.arange(1, 2 * k) / (2 * k)
            inner = a + fractions[:, None] * d
            inner[::2] += offset * side  # the odd points (out) are sideways, the even ones back on the segment
            legs = np.vstack([a, inner, b])
            if segments_free(legs[:-1], legs[1:]).all():
                return list(inner)
    return None


def _sideways(d: FloatArray, previous: FloatArray | None) -> list[FloatArray]:
    """Horizontal unit directions to fold towards: both perpendiculars of a sloped segment, or evenly
    spread directions (the previous leg's first) for a vertical one."""
    run = math.hypot(d[0], d[1])
    if run > 1e-6:
        n = np.array([-d[1], d[0], 0.0]) / run
        return [n, -n]
    start = 0.0 if previous is None else math.atan2(previous[1], previous[0])
    angles = start + 2 * math.pi * np.arange(VERTICAL_DIRECTIONS) / VERTICAL_DIRECTIONS
    return [np.array([math.cos(t), math.sin(t), 0.0]) for t in angles]
