import dataclasses
import math

import numpy as np
import pytest

from monospheres_daemon.control.collision_check import check_trajectory
from monospheres_daemon.control.options import ControlOptions
from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.control.trajectory_tracker import TrajectoryTracker
from monospheres_daemon.geometry import wrap_angle

OPTS = ControlOptions()
DT = 1.0 / OPTS.rate
TOL = 1e-6
#: horizontal speed/acceleration norms may exceed their limits by a few % while the x-y split of the limits turns
NORM_TOL = 0.03


def fly(tracker: TrajectoryTracker, seconds: float, t0: float = 0.0, until_reached: bool = False):
    out: list[tuple[Setpoint, float]] = []
    for k in range(1, int(round(seconds / DT)) + 1):
        out.append((tracker.step(t0 + k * DT), tracker.remaining))
        if until_reached and tracker.reached:
            break
    return out


def arrays(samples):
    sp = [s for s, _ in samples]
    return (np.array([s.position for s in sp]), np.array([s.velocity for s in sp]),
            np.array([s.acceleration for s in sp]), np.array([s.yaw for s in sp]),
            np.array([s.yaw_rate for s in sp]), np.array([r for _, r in samples]))


def assert_within_limits(p, v, a, yaw, yaw_rate, opts=OPTS):
    fd_v = np.diff(p, axis=0) / DT
    fd_a = np.diff(v, axis=0) / DT
    fd_j = np.diff(a, axis=0) / DT
    fd_yaw_rate = np.abs(wrap_angle(np.diff(yaw))) / DT
    assert np.linalg.norm(fd_v[:, :2], axis=1).max() <= opts.max_speed * (1 + NORM_TOL)
    assert np.abs(fd_v[:, 2]).max() <= opts.max_vertical_speed * (1 + TOL)
    assert np.linalg.norm(fd_a[:, :2], axis=1).max() <= opts.max_acceleration * (1 + NORM_TOL)
    assert np.abs(fd_a[:, 2]).max() <= opts.max_acceleration * (1 + TOL)
    assert np.linalg.norm(fd_j[:, :2], axis=1).max() <= opts.max_jerk * (1 + NORM_TOL)
    assert np.abs(fd_j[:, 2]).max() <= opts.max_jerk * (1 + TOL)
    assert np.linalg.norm(v[:, :2], axis=1).max() <= opts.max_speed * (1 + NORM_TOL)
    assert np.abs(yaw_rate).max() <= opts.max_yaw_rate * (1 + TOL)
    assert fd_yaw_rate.max() <= opts.max_yaw_rate * (1 + TOL)


def tracker_at(position, yaw=0.0, opts=OPTS) -> TrajectoryTracker:
    t = TrajectoryTracker(opts)
    t.reset(np.asarray(position, float), yaw=yaw)
    return t


ZIGZAG = np.array([[0, 0, 1], [6, 0, 1], [6, 6, 3], [0, 8, 2], [2, 14, 1], [9, 12, 1.5]], float)


def test_limits_hold_over_a_3d_zigzag_and_the_goal_is_reached():
    t = tracker_at(ZIGZAG[0])
    t.set_path(ZIGZAG, goal_heading=-1.0)
    p, v, a, yaw, yaw_rate, _ = arrays(fly(t, 60.0, until_reached=True))
    assert t.reached
    assert_within_limits(p, v, a, yaw, yaw_rate)
    np.testing.assert_allclose(np.diff(p, axis=0) / DT, 0.5 * (v[1:] + v[:-1]), atol=0.02)
    settle = arrays(fly(t, 5.0, t0=len(p) * DT))
    np.testing.assert_allclose(settle[0][-1], ZIGZAG[-1], atol=1e-3)
    assert np.linalg.norm(settle[1][-1]) < 1e-3
    assert t.errors == 0


def test_sharp_corner_is_taken_slower_than_cruise():
    path = np.array([[0, 0, 1], [10, 0, 1], [10, 10, 1]], float)
    t = tracker_at(path[0])
    t.set_path(path)
    p, v, *_ = arrays(fly(t, 30.0, until_reached=True))
    speed = np.linalg.norm(v, axis=1)
    near_corner = np.linalg.norm(p - path[1], axis=1) < 0.8
    assert speed.max() > 0.95 * OPTS.max_speed
    assert speed[near_corner].min() < 0.5 * OPTS.max_speed
    assert p[:, 0].max() < path[1, 0] + 0.5  # overshoot past the corner stays under half a metre


def test_yaw_equals_the_viewpoint_heading_over_the_last_d_c_metres():
    """Within the heading offset the viewpoint heading itself; further off, the offset on its side."""
    for goal_heading in (0.5, -0.3, 2.5, -1.0, math.pi / 2):
        expected = float(np.clip(goal_heading, -OPTS.max_heading_offset, OPTS.max_heading_offset))
        path = np.array([[0, 0, 1], [14, 0, 1]], float)
        t = tracker_at(path[0])
        t.set_path(path, goal_heading=goal_heading)
        p, v, a, yaw, yaw_rate, remaining = arrays(fly(t, 30.0, until_reached=True))
        assert_within_limits(p, v, a, yaw, yaw_rate)
        last = remaining <= OPTS.min_alignment_distance
        assert last.sum() > 10
        assert np.abs(wrap_angle(yaw[last] - expected)).max() < 0.02
        early = remaining > 10.0
        np.testing.assert_allclose(yaw[early], 0.0, atol=0.02)


def test_forward_facing_turns_before_flying_off_backwards():
    path = np.array([[0, 0, 1], [-10, 0, 1]], float)
    t = tracker_at(path[0], yaw=0.0)
    t.set_path(path)
    p, _, _, yaw, *_ = arrays(fly(t, 20.0, until_reached=True))
    error = np.abs(wrap_angle(yaw - math.pi))
    moved = np.linalg.norm(p - path[0], axis=1) > 0.05
    assert error[moved].max() < OPTS.turn_in_place_angle + 0.05
    assert t.reached


def test_no_fff_turns_to_the_goal_heading_from_the_start():
    opts = dataclasses.replace(OPTS, forward_facing=False)
    path = np.array([[0, 0, 1], [10, 0, 1]], float)
    t = tracker_at(path[0], opts=opts)
    t.set_path(path, goal_heading=1.0)
    p, _, _, yaw, *_ = arrays(fly(t, 20.0, until_reached=True))
    reached_heading = np.flatnonzero(np.abs(yaw - 1.0) < 0.01)
    assert len(reached_heading) and p[reached_heading[0], 0] < 5.0


def test_brake_stops_within_the_kinematic_distance():
    path = np.array([[0, 0, 1], [40, 0, 1]], float)
    t = tracker_at(path[0])
    t.set_path(path)
    fly(t, 8.0)
    sp = t.setpoint
    v0 = float(np.linalg.norm(sp.velocity))
    assert v0 > 0.9 * OPTS.max_speed
    a, j = OPTS.max_acceleration, OPTS.max_jerk
    a0 = float(np.linalg.norm(sp.acceleration))
    bound = v0 * v0 / (2 * a) + v0 * a / (2 * j) + a0 * v0 / a + 0.01
    first = t.brake(8.0 + DT)
    p, v, acc, yaw, yaw_rate, _ = arrays([(first, 0.0)] + fly(t, 6.0, t0=8.0 + DT))
    assert np.linalg.norm(v[-1]) < 1e-6
    assert np.linalg.norm(p[-1] - sp.position) <= bound
    assert abs(p[-1, 1]) < 1e-9 and abs(p[-1, 2] - 1) < 1e-9
    assert_within_limits(np.vstack([sp.position, p]), np.vstack([sp.velocity, v]),
                         np.vstack([sp.acceleration, acc]), np.r_[sp.yaw, yaw], yaw_rate)
    assert not t.has_path and not t.reached


def test_predict_matches_the_future_and_leaves_the_tracker_unchanged():
    t = tracker_at(ZIGZAG[0])
    t.set_path(ZIGZAG)
    fly(t, 3.0)
    before = t.setpoint
    predicted = t.predict(2.0, DT)
    assert predicted.shape == (101, 3)
    np.testing.assert_array_equal(t.setpoint.position, before.position)
    p, *_ = arrays(fly(t, 2.0, t0=3.0))
    np.testing.assert_allclose(predicted[1:], p, atol=1e-9)
    coarse = t.predict(OPTS.safety_horizon, OPTS.prediction_step)
    assert coarse.shape == (31, 3)
    assert np.isfinite(coarse).all()


def test_collision_check_stops_before_a_point_that_appears_on_the_path():
    path = np.array([[0, 0, 1], [30, 0, 1]], float)
    obstacle = np.array([[12.0, 0.2, 1.1]])
    t = tracker_at(path[0])
    t.set_path(path)
    verdict = None
    now = 0.0
    for k in range(1, 2000):
        now = k * DT
        t.step(now)
        visible = t.setpoint.position[0] > 6.0
        if k % 3 == 0 and visible:
            pred = t.predict(OPTS.safety_horizon, OPTS.prediction_step)
            verdict = check_trajectory(pred, obstacle, OPTS.safety_distance, OPTS.prediction_step)
            if verdict.hit:
                break
    assert verdict is not None and verdict.hit
    distance_then = 12.0 - t.setpoint.position[0]
    assert 0.0 < verdict.time_to_hit_s <= OPTS.safety_horizon
    assert verdict.time_to_hit_s == pytest.approx((distance_then - OPTS.safety_distance) / OPTS.max_speed, abs=0.5)
    t.brake(now + DT)
    fly(t, 5.0, t0=now + DT)
    assert np.linalg.norm(t.setpoint.velocity) < 1e-6
    assert np.linalg.norm(t.setpoint.position - obstacle[0]) > OPTS.safety_distance
    assert not check_trajectory(t.predict(3.0, 0.1), obstacle, OPTS.safety_distance, 0.1).hit


def test_bad_path_is_refused_and_the_previous_path_kept():
    t = tracker_at([0, 0, 1])
    t.set_path(np.array([[0, 0, 1], [5, 0, 1]], float))
    fly(t, 1.0)
    with pytest.raises(ValueError):
        t.set_path(np.array([[0, 0, 1], [np.nan, 0, 1]]))
    with pytest.raises(ValueError):
        t.set_path(np.array([[0, 0, 1], [1, 0, 1]]), goal_heading=math.inf)
    assert t.has_path
    fly(t, 10.0, t0=1.0, until_reached=True)
    assert t.reached


def test_time_handling_repeated_late_and_before_reset():
    with pytest.raises(RuntimeError):
        TrajectoryTracker(OPTS).step(0.0)
    with pytest.raises(ValueError):
        TrajectoryTracker(OPTS).reset(np.array([0, np.nan, 0]))
    t = tracker_at([0, 0, 1])
    t.set_path(np.array([[0, 0, 1], [20, 0, 1]], float))
    fly(t, 2.0)
    a = t.step(2.0)
    b = t.step(2.0)
    np.testing.assert_array_equal(a.position, b.position)
    c = t.step(100.0)
    d = t.step(100.0 + DT)
    assert np.linalg.norm(c.position - a.position) <= OPTS.max_speed * OPTS.max_step * (1 + TOL)
    assert d.is_finite()


def test_clear_holds_at_standstill_and_reset_restarts_from_vehicle_state():
    t = tracker_at([0, 0, 1])
    t.set_path(np.array([[0, 0, 1], [20, 0, 1]], float))
    fly(t, 3.0)
    t.clear()
    fly(t, 5.0, t0=3.0)
    stop = t.setpoint.position.copy()
    fly(t, 2.0, t0=8.0)
    np.testing.assert_allclose(t.setpoint.position, stop, atol=1e-9)
    t.reset(np.array([1.0, 2.0, 3.0]), np.array([0.5, 0.0, 0.0]), yaw=1.0)
    sp = t.setpoint
    np.testing.assert_allclose(sp.position, [1, 2, 3])
    assert sp.yaw == pytest.approx(1.0) and t.progress == 0.0 and not t.has_path
