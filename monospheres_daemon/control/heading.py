"""Perception-aware heading (paper Sec. "Perception-Aware Heading Control"), world ENU yaw in radians.

Forward-facing flight (FFF): the vehicle yaws along the horizontal direction of motion (towards the path
point ``heading_lookahead`` ahead). Approaching a viewpoint with a heading, it turns towards that heading
at ``heading_change_per_metre`` (rad per metre travelled) and holds it over the last
``min_alignment_distance`` metres (d_c), so the viewpoint is reached with d_c metres of pure translation.

The heading stays within ``max_heading_offset`` of the direction of motion, so the camera always sees
where the vehicle goes (the live-cloud check knows only points in view): a viewpoint heading further
from the approach is turned towards only that far. The turn starts ``d_c + |offset| /
heading_change_per_metre`` metres before the goal.
"""

from __future__ import annotations

import math

import numpy as np

from monospheres_daemon.control.options import ControlOptions
from monospheres_daemon.control.polyline import Polyline
from monospheres_daemon.geometry import FloatArray, wrap_angle

#: A horizontal direction shorter than this is undefined (m).
_MIN_HORIZONTAL = 0.05


def forward_heading(path: Polyline, position: FloatArray, progress: float, fallback_yaw: float,
                    lookahead: float) -> float:
    """Yaw towards the path point ``lookahead`` metres past ``progress``, seen from ``position``.

    Falls back to the path tangent, then to ``fallback_yaw``, when the horizontal direction vanishes
    (at the goal, on a vertical segment).
    """
    for direction in (path.point_at(progress + lookahead) - np.asarray(position, dtype=np.float64),
                      path.tangent_at(progress)):
        if math.hypot(direction[0], direction[1]) > _MIN_HORIZONTAL:
            return math.atan2(direction[1], direction[0])
    return float(fallback_yaw)


def goal_offset(forward_yaw: float, goal_heading: float, options: ControlOptions) -> float:
    """The yaw offset (rad) from the forward direction to fly at the goal: towards ``goal_heading``, at most
    ``max_heading_offset``."""
    error = float(wrap_angle(goal_heading - forward_yaw))
    return float(np.clip(error, -options.max_heading_offset, options.max_heading_offset))


def alignment_distance(forward_yaw: float, goal_heading: float, options: ControlOptions) -> float:
    """Distance before the goal (m) at which the turn towards ``goal_heading`` starts: d_c plus the turn length."""
    return options.min_alignment_distance + abs(goal_offset(forward_yaw, goal_heading, options)) / (
        options.heading_change_per_metre)


def desired_heading(path: Polyline, position: FloatArray, progress: float, goal_heading: float | None,
                    current_yaw: float, options: ControlOptions) -> float:
    """The yaw (rad, ENU, wrapped to [-pi, pi)) to fly at arc length ``progress`` (m) along ``path``.

    ``forward_facing=False`` (ablation, --no-fff): the goal heading from the start, or ``current_yaw``
    kept when the goal has none. Yaw-rate limits are applied by the tracker, not here.
    """
    if not options.forward_facing:
        return float(wrap_angle(current_yaw if goal_heading is None else goal_heading))
    forward = forward_heading(path, position, progress, current_yaw, options.heading_lookahead)
    if goal_heading is None or not math.isfinite(goal_heading):
        return float(wrap_angle(forward))
    offset = goal_offset(forward, goal_heading, options)
    remaining = max(path.length - progress, 0.0)
    turn_length = abs(offset) / options.heading_change_per_metre
    if remaining <= options.min_alignment_distance or turn_length <= 0.0:
        fraction = 1.0
    else:
        fraction = float(np.clip((options.min_alignment_distance + turn_length - remaining) / turn_length, 0.0, 1.0))
    return float(wrap_angle(forward + fraction * offset))
