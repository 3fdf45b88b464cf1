import dataclasses
import math

import numpy as np
import pytest

from monospheres_daemon.control.heading import alignment_distance, desired_heading, forward_heading
from monospheres_daemon.control.options import ControlOptions
from monospheres_daemon.control.polyline import Polyline
from monospheres_daemon.geometry import wrap_angle

OPTS = ControlOptions()
STRAIGHT = Polyline(np.array([[0, 0, 1], [20, 20, 1]], float))


def _at(path: Polyline, s: float, goal: float = 1.2) -> float:
    return desired_heading(path, path.point_at(s), s, goal, 0.0, OPTS)


def test_forward_facing_without_goal_heading_follows_the_path():
    for s in (0.0, 5.0, 27.0):
        assert desired_heading(STRAIGHT, STRAIGHT.point_at(s), s, None, 3.0, OPTS) == pytest.approx(math.pi / 4)


def test_forward_direction_points_back_to_the_path_when_off_it():
    path = Polyline(np.array([[0, 0, 0], [10, 0, 0]], float))
    yaw = forward_heading(path, np.array([2.0, -1.0, 0.0]), 2.0, 0.0, 1.0)
    assert yaw == pytest.approx(math.atan2(1.0, 1.0))


def test_vertical_path_keeps_current_yaw():
    path = Polyline(np.array([[0, 0, 0], [0, 0, 5]], float))
    assert desired_heading(path, np.zeros(3), 0.0, None, 1.3, OPTS) == pytest.approx(1.3)


def test_last_d_c_metres_hold_the_goal_heading_and_the_turn_respects_the_rate():
    goal = 1.2
    forward = math.pi / 4
    assert abs(goal - forward) < OPTS.max_heading_offset
    d_align = alignment_distance(forward, goal, OPTS)
    assert d_align == pytest.approx(OPTS.min_alignment_distance + abs(goal - forward) / 0.314)
    s = np.linspace(0.0, STRAIGHT.length, 4001)
    yaw = np.array([_at(STRAIGHT, x) for x in s])
    remaining = STRAIGHT.length - s
    np.testing.assert_allclose(yaw[remaining <= OPTS.min_alignment_distance], goal, atol=1e-9)
    np.testing.assert_allclose(yaw[remaining > d_align + 1e-6], forward, atol=1e-9)
    per_metre = np.abs(wrap_angle(np.diff(yaw))) / np.diff(s)
    assert per_metre.max() <= OPTS.heading_change_per_metre * (1 + 1e-6)
    turning = (remaining < d_align - 0.1) & (remaining > OPTS.min_alignment_distance + 0.1)
    assert np.all(np.abs(wrap_angle(yaw[turning] - forward)) > 0.0)


def test_turn_takes_the_short_way_round():
    path = Polyline(np.array([[0, 0, 0], [30, 0, 0]], float))
    yaw = desired_heading(path, path.point_at(28.0), 28.0, math.radians(190), 0.0, OPTS)
    assert math.radians(-170) < yaw < 0.0


@pytest.mark.parametrize("goal", [2.0, -2.9, math.pi])
def test_a_goal_heading_far_from_the_approach_is_turned_towards_only_the_offset(goal):
    forward = math.pi / 4
    s = np.linspace(0.0, STRAIGHT.length, 2001)
    yaw = np.array([_at(STRAIGHT, x, goal) for x in s])
    off = wrap_angle(yaw - forward)
    assert np.abs(off).max() == pytest.approx(OPTS.max_heading_offset)
    assert np.abs(off).max() <= OPTS.max_heading_offset + 1e-9  # the camera always sees the direction of motion
    remaining = STRAIGHT.length - s
    side = np.sign(wrap_angle(goal - forward))
    np.testing.assert_allclose(off[remaining <= OPTS.min_alignment_distance], side * OPTS.max_heading_offset,
                               atol=1e-9)
    d_align = alignment_distance(forward, goal, OPTS)
    assert d_align == pytest.approx(OPTS.min_alignment_distance + OPTS.max_heading_offset / 0.314)
    np.testing.assert_allclose(off[remaining > d_align + 1e-6], 0.0, atol=1e-9)
    per_metre = np.abs(wrap_angle(np.diff(yaw))) / np.diff(s)
    assert per_metre.max() <= OPTS.heading_change_per_metre * (1 + 1e-6)


def test_a_short_path_with_a_goal_heading_behind_keeps_the_camera_on_the_motion():
    path = Polyline(np.array([[0, 0, 1], [3.1, 0, 1]], float))  # shorter than the turn would need
    s = np.linspace(0.0, path.length, 200)
    yaw = np.array([desired_heading(path, path.point_at(x), x, 2.2, 0.0, OPTS) for x in s])
    assert np.abs(wrap_angle(yaw)).max() <= OPTS.max_heading_offset + 1e-9
    free = dataclasses.replace(OPTS, max_heading_offset=math.pi)
    yaw_free = np.array([desired_heading(path, path.point_at(x), x, 2.2, 0.0, free) for x in s])
    assert np.abs(wrap_angle(yaw_free)).max() == pytest.approx(2.2)  # the paper's rule would look 2.2 rad away


def test_no_fff_ablation_yaws_to_the_goal_heading_from_the_start_or_keeps_yaw():
    opts = dataclasses.replace(OPTS, forward_facing=False)
    assert desired_heading(STRAIGHT, STRAIGHT.point_at(0.0), 0.0, -2.5, 0.3, opts) == pytest.approx(-2.5)
    assert desired_heading(STRAIGHT, STRAIGHT.point_at(0.0), 0.0, None, 0.3, opts) == pytest.approx(0.3)
