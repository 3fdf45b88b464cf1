"""Slope-limited paths: steep climbs and descents folded into zigzags the forward camera can see.

Forward-facing flight keeps the direction of motion in the camera's view horizontally; a fixed forward
camera sees only a band of elevations (the simulated one about +-60 degrees), so a steep or vertical
segment is flown blind, onto a roof or into a ceiling that was never in view. Each segment of a planned
path that climbs or descends more steeply than ``max_slope`` (rad above or below the horizontal) by
more than :data:`MIN_FOLDED_RISE` is replaced by a zigzag of ``2k`` legs (``k`` = 1 to
:data:`MAX_FOLDS`) no steeper than ``max_slope``: each leg goes out to one side and comes back to the
original segment, so the vehicle faces, and sees, where it is going. A zigzag is used only if every leg
passes the caller's free-space test; where none fits, the steep segment is kept.

The first fold goes out along a preferred horizontal direction where it fits: the vehicle's heading for
the path's first segment, the previous leg's direction for later ones. Re-planning from a point on a
leg then continues that leg instead of starting a new fold across it (which, re-planned at every tick,
bent a descent into a tight helix): a descent becomes out-and-back legs in one vertical plane.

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


def limit_slope(waypoints: FloatArray, segments_free: SegmentTest, max_slope: float,
                heading: float | None = None) -> FloatArray:
    """``(K', 3)`` waypoints: ``waypoints`` ``(K, 3)`` with every steep segment folded where it fits.

    ``segments_free(starts, ends)`` tells for ``(N, 3)`` segment ends whether each segment lies in free
    space. ``heading`` (rad, ENU yaw) is the vehicle's heading at the first waypoint, the direction a fold
    of the first segment goes out to first; ``None`` or non-finite for none. ``max_slope >= pi/2`` returns
    the path unchanged.
    """
    w = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
    if len(w) < 2 or max_slope >= math.pi / 2:
        return w
    out = [w[0]]
    # horizontal direction the vehicle flies in at the current waypoint, preferred for the next fold
    previous = None if heading is None or not math.isfinite(heading) else np.array([math.cos(heading),
                                                                                    math.sin(heading)])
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
    """The inner points of the first zigzag from ``a`` to ``b`` whose legs are free, fewest folds first.

    With ``k`` folds, each fold climbs or descends ``d / k`` of the segment ``d``: an out leg to a point
    off the segment, then a back leg to the segment; each leg must run at least ``leg_run`` horizontally.
    """
    d = b - a
    tan = math.tan(max_slope) / _SLOPE_SLACK
    for k in range(1, MAX_FOLDS + 1):
        leg_run = abs(d[2]) / (2 * k) / tan
        step = d / k
        starts = a + np.arange(k)[:, None] * step
        for out in _out_legs(step[:2], leg_run, previous):
            tips = starts + np.array([out[0], out[1], step[2] / 2.0])
            inner = np.empty((2 * k - 1, 3))
            inner[0::2], inner[1::2] = tips, starts[1:]
            legs = np.vstack([a, inner, b])
            if segments_free(legs[:-1], legs[1:]).all():
                return list(inner)
    return None


def _out_legs(w: FloatArray, leg_run: float, previous: FloatArray | None) -> list[FloatArray]:
    """Horizontal vectors ``(2,)`` of the out leg of a fold whose horizontal progress is ``w`` ``(2,)``, in
    the order they are tried; out and back legs (``out`` and ``w - out``) both run at least ``leg_run``.

    First along the preferred direction ``previous`` and its reverse (a zigzag in the vertical plane the
    vehicle flies in); then, for a sloped segment, the two symmetric folds across it; for a vertical one,
    the other directions around the preferred one.
    """
    legs = []
    if previous is not None:
        for e in (previous, -previous):
            c = float(w @ e)
            # the shortest out leg along e whose back leg |w - s e| is long enough
            s = leg_run if 2.0 * leg_run * c <= w @ w else c + math.sqrt(max(c * c - w @ w + leg_run**2, 0.0))
            legs.append(s * e)
    run = float(np.hypot(*w))
    if run > 1e-6:
        n = np.array([-w[1], w[0]]) / run
        m = math.sqrt(max(leg_run**2 - run**2 / 4.0, 0.0))
        return [*legs, w / 2.0 + m * n, w / 2.0 - m * n]
    start = 0.0 if previous is None else math.atan2(previous[1], previous[0])
    # the directions around the preferred one, without it and its reverse if those are tried already
    turns = [k for k in range(VERTICAL_DIRECTIONS) if not legs or k % (VERTICAL_DIRECTIONS // 2)]
    angles = start + 2 * math.pi * np.array(turns) / VERTICAL_DIRECTIONS
    return [*legs, *(leg_run * np.array([math.cos(t), math.sin(t)]) for t in angles)]
