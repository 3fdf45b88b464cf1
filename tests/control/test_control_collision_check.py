import numpy as np
import pytest

from monospheres_daemon.control.collision_check import check_trajectory

SAFETY = 1.5
DT = 0.1


def line(start, end, n: int = 31) -> np.ndarray:
    a, b = np.asarray(start, float), np.asarray(end, float)
    return a + (b - a) * np.linspace(0, 1, n)[:, None]


def test_a_point_ahead_is_hit_where_the_trajectory_enters_the_safety_distance():
    verdict = check_trajectory(line([0, 0, 2], [6, 0, 2]), np.array([[5.0, 0, 2]]), SAFETY, DT)
    assert verdict.hit and verdict.point_index == 0
    # samples 0.2 m apart: the first one closer than 1.5 m to x = 5 is at x = 3.6 (sample 18)
    assert verdict.sample_index == 18 and verdict.time_to_hit_s == pytest.approx(1.8)
    assert verdict.closest_distance == pytest.approx(0.0, abs=1e-9)


def test_a_vehicle_already_too_close_may_move_away_but_not_closer():
    point = np.array([[1.2, 0.0, 2.0]])  # 1.2 m from the vehicle: inside the 1.5 m safety distance
    away = check_trajectory(line([0, 0, 2], [-4, 0, 2]), point, SAFETY, DT)
    assert not away.hit and away.closest_distance == pytest.approx(1.2)
    closer = check_trajectory(line([0, 0, 2], [0.6, 0, 2]), point, SAFETY, DT)
    assert closer.hit and closer.sample_index >= 1
    hovering = check_trajectory(np.repeat([[0.0, 0, 2]], 31, axis=0), point, SAFETY, DT)
    assert not hovering.hit


def test_flying_along_a_wall_inside_the_safety_distance_is_a_hit():
    wall = np.column_stack([np.arange(-2.0, 10.0, 0.5), np.full(24, 1.2), np.full(24, 2.0)])
    verdict = check_trajectory(line([0, 0, 2], [6, 0, 2]), wall, SAFETY, DT)
    assert verdict.hit  # the wall points ahead get nearer than they are now


def test_no_points_or_only_non_finite_ones_never_hit():
    assert not check_trajectory(line([0, 0, 2], [6, 0, 2]), np.zeros((0, 3)), SAFETY, DT).hit
    verdict = check_trajectory(line([0, 0, 2], [6, 0, 2]), np.array([[np.nan, 0, 0], [np.inf, 1, 1]]), SAFETY, DT)
    assert not verdict.hit and verdict.ignored_points == 2
