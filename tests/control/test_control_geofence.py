import numpy as np
import pytest

from monospheres_daemon.control.geofence import check_geofence, inside_fence
from monospheres_daemon.geometry import Box

BOX = Box([0, 0, 0], [20, 20, 8])


def test_margin_applies_to_sides_and_top_but_not_the_floor():
    low_flight = np.array([[5.0, 5.0, 0.5], [6.0, 5.0, 0.4]])
    assert not check_geofence(low_flight, BOX, 1.0, 0.1).breach
    assert inside_fence(np.array([5.0, 5.0, 0.5]), BOX, 1.0)
    assert check_geofence(np.array([[1.5, 5.0, 2.0], [0.5, 5.0, 2.0]]), BOX, 1.0, 0.1).breach  # side margin
    assert check_geofence(np.array([[5.0, 5.0, 6.5], [5.0, 5.0, 7.5]]), BOX, 1.0, 0.1).breach  # top margin
    assert not inside_fence(np.array([5.0, 5.0, -0.1]), BOX, 1.0)  # below the floor
    assert not inside_fence(np.array([np.nan, 5.0, 2.0]), BOX, 1.0)


def test_a_trajectory_starting_past_the_margin_may_fly_back_in_but_not_farther_out():
    # a stop's braking left the vehicle 0.24 m past the side margin (rooftops seed 2 hovered there
    # for 900 s, every trajectory "leaving the box in 0.0 s")
    start = np.array([0.76, 5.0, 2.0])
    back_in = start + np.linspace(0.0, 3.0, 31)[:, None] * np.array([1.0, 0.2, 0.0])
    verdict = check_geofence(back_in, BOX, 1.0, 0.1)
    assert not verdict.breach and verdict.time_to_breach_s == np.inf
    assert verdict.max_violation == pytest.approx(0.24)
    along = start + np.linspace(0.0, 3.0, 31)[:, None] * np.array([0.0, 1.0, 0.0])
    assert not check_geofence(along, BOX, 1.0, 0.1).breach
    out = start + np.linspace(0.0, 3.0, 31)[:, None] * np.array([-0.1, 1.0, 0.0])
    verdict = check_geofence(out, BOX, 1.0, 0.1)
    assert verdict.breach and verdict.sample_index == 1
    up = start + np.linspace(0.0, 3.0, 31)[:, None] * np.array([1.0, 0.0, 3.0])  # in at the side, out at the top
    verdict = check_geofence(up, BOX, 1.0, 0.1)
    assert verdict.breach and up[verdict.sample_index, 2] > 7.24


def test_a_non_finite_sample_is_a_breach_also_at_the_start():
    assert check_geofence(np.array([[np.nan, 5.0, 2.0], [5.0, 5.0, 2.0]]), BOX, 1.0, 0.1).sample_index == 0
    assert check_geofence(np.array([[5.0, 5.0, 2.0], [5.0, np.inf, 2.0]]), BOX, 1.0, 0.1).sample_index == 1
