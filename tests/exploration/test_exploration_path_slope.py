import math

import numpy as np
from exploration_maps import max_free_violation, polyline_corridor, snapshot_from_spheres

from monospheres_daemon.exploration.free_space import segments_in_balls
from monospheres_daemon.exploration.options import ExplorationOptions
from monospheres_daemon.exploration.path_slope import MIN_FOLDED_RISE, is_steep, limit_slope, slope_limit_warning
from monospheres_daemon.exploration.sphere_graph_planner import plan_path
from monospheres_daemon.geometry import CameraModel

SLOPE = math.radians(45.0)
VR = 0.8


def _balls_test(centers, free_radii):
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(free_radii, dtype=np.float64).reshape(-1)
    return lambda starts, ends: segments_in_balls(starts, ends, c, r)


def _slopes(waypoints):
    d = np.diff(waypoints, axis=0)
    return np.arctan2(np.abs(d[:, 2]), np.hypot(d[:, 0], d[:, 1]))


def test_a_vertical_descent_is_folded_into_legs_at_the_slope_limit_inside_free_space():
    free = _balls_test([[0.0, 0.0, 5.0]], [6.0])
    path = np.array([[-3.0, 0.0, 8.0], [0.0, 0.0, 8.0], [0.0, 0.0, 2.0]])  # level, then straight down 6 m
    out = limit_slope(path, free, SLOPE)
    np.testing.assert_allclose(out[[0, 1, -1]], path)
    assert len(out) == 4  # one fold: out sideways and back
    assert np.all(_slopes(out) <= SLOPE + 1e-9)
    assert free(out[:-1], out[1:]).all()
    # the first leg goes on in the direction the vehicle was flying (+x), so it needs no turn
    assert out[2][0] - out[1][0] > 1.0 and abs(out[2][1]) < 1e-9


def test_a_steep_sloped_segment_folds_sideways_and_keeps_its_progress():
    free = _balls_test([[0.0, 0.0, 0.0]], [8.0])
    a, b = np.array([-1.0, 0.0, 3.0]), np.array([1.0, 0.0, -3.0])  # 2 m run, 6 m drop: 72 degrees
    out = limit_slope(np.array([a, b]), free, SLOPE)
    assert len(out) > 2
    assert np.all(_slopes(out) <= SLOPE + 1e-9)
    assert np.all(np.diff(out[:, 0]) > 0.0)  # every leg still advances along the segment
    assert np.all(np.diff(out[:, 2]) < 0.0)  # and descends
    assert free(out[:-1], out[1:]).all()


def test_a_narrow_shaft_takes_more_folds_and_a_too_narrow_one_keeps_the_steep_segment():
    path = np.array([[0.0, 0.0, 8.0], [0.0, 0.0, 0.0]])
    # 8 m down needs 8 m of horizontal legs: one fold goes 4 m out, four folds 1 m out
    column = [[0.0, 0.0, z] for z in np.arange(0.0, 8.01, 0.5)]
    roomy = limit_slope(path, _balls_test(column, np.full(len(column), 2.5)), SLOPE)
    assert 3 < len(roomy) < 9  # more than one fold, up to four
    assert np.all(_slopes(roomy) <= SLOPE + 1e-9)
    narrow = limit_slope(path, _balls_test(column, np.full(len(column), 0.6)), SLOPE)
    np.testing.assert_array_equal(narrow, path)


def test_shallow_segments_short_rises_and_the_off_switch_change_nothing():
    free = _balls_test([[0.0, 0.0, 0.0]], [50.0])
    shallow = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 3.0], [8.0, 0.0, 0.0]])
    np.testing.assert_array_equal(limit_slope(shallow, free, SLOPE), shallow)
    short = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, MIN_FOLDED_RISE * 0.9]])
    assert not is_steep(short[0], short[1], SLOPE)
    np.testing.assert_array_equal(limit_slope(short, free, SLOPE), short)
    steep = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 5.0]])
    assert is_steep(steep[0], steep[1], SLOPE)
    np.testing.assert_array_equal(limit_slope(steep, free, math.pi / 2), steep)


def test_planner_folds_a_descent_through_a_sphere_column_and_the_option_turns_it_off():
    c, r = polyline_corridor([[0.0, 0.0, 12.0], [0.0, 0.0, 0.0]], radius=4.0, spacing=1.5)
    snap = snapshot_from_spheres(c, r)
    start, goal = [0.0, 0.0, 12.0], [0.0, 0.0, 0.0]
    folded = plan_path(snap, start, goal, ExplorationOptions(), VR)
    assert folded is not None
    assert np.all(_slopes(folded.waypoints) <= ExplorationOptions().max_path_slope + 1e-9)
    assert max_free_violation(folded.waypoints, c, r, VR) <= 1e-9
    assert folded.length > 12.0 * math.sqrt(2.0) - 1e-6  # 45-degree legs are at least sqrt(2) times the drop
    straight = plan_path(snap, start, goal, ExplorationOptions(max_path_slope=math.pi / 2), VR)
    assert straight is not None and len(straight.waypoints) == 2


def test_a_fold_goes_out_along_the_heading_and_replanning_from_its_leg_continues_it():
    free = _balls_test([[0.0, 0.0, 4.0]], [8.0])
    heading = math.radians(30.0)
    e = np.array([math.cos(heading), math.sin(heading)])
    for end in ([0.0, 0.0, 0.0], [1.5, -0.5, 0.0]):  # vertical, and steep with a run across the heading
        path = np.array([[0.0, 0.0, 8.0], end])
        out = limit_slope(path, free, SLOPE, heading)
        first = out[1, :2] - out[0, :2]
        np.testing.assert_allclose(first / np.linalg.norm(first), e, atol=1e-9)
        assert np.all(_slopes(out) <= SLOPE + 1e-9) and free(out[:-1], out[1:]).all()
        # a quarter of the way along the first leg, the re-planned fold still heads the same way
        on_leg = out[0] + 0.25 * (out[1] - out[0])
        again = limit_slope(np.array([on_leg, end]), free, SLOPE, heading)
        second = again[1, :2] - again[0, :2]
        np.testing.assert_allclose(second / np.linalg.norm(second), e, atol=1e-9)


def test_replanning_a_descent_at_every_tick_turns_only_at_fold_tips_instead_of_circling():
    # without a heading, each re-plan from a leg folds across the rest: the descent becomes a tight helix
    c, r = polyline_corridor([[0.0, 0.0, 8.0], [0.0, 0.0, 0.0]], radius=4.0, spacing=0.7)
    snap = snapshot_from_spheres(c, r)
    goal = np.array([0.0, 0.0, 0.5])

    def fly(use_heading: bool) -> tuple[int, float]:
        p, yaw, turns, flown = np.array([0.0, 0.0, 8.0]), 0.3, 0, 0.0
        while np.linalg.norm(p - goal) > 0.3 and flown < 40.0:
            path = plan_path(snap, p, goal, ExplorationOptions(), VR, yaw if use_heading else None)
            assert path is not None
            w = path.waypoints
            assert not any(is_steep(a, b, SLOPE) for a, b in zip(w[:-1], w[1:], strict=True))
            leg = path.waypoints[1] - p
            heading = math.atan2(leg[1], leg[0])
            turns += abs((heading - yaw + math.pi) % (2 * math.pi) - math.pi) > math.radians(1.0)
            yaw = heading
            step = min(0.35, float(np.linalg.norm(leg)))  # 0.25 s at 1.4 m/s between re-plans
            p, flown = p + leg * step / np.linalg.norm(leg), flown + step
        return turns, flown

    turns, flown = fly(use_heading=True)
    assert flown < 12.0  # 7.5 m down at 45 degrees is at least 10.6 m
    assert turns <= 4  # the turns at the tips of the folds (and the last leg to the goal)
    assert fly(use_heading=False)[0] > 20


def test_the_slope_limit_is_checked_against_the_cameras_vertical_field_of_view():
    fisheye = CameraModel("equidistant", 752, 480, 227.4, 227.4, 376.0, 240.0)  # +-60 deg
    pinhole = CameraModel("pinhole", 640, 480, 320.0, 320.0, 320.0, 240.0)  # +-37 deg
    assert slope_limit_warning(ExplorationOptions().max_path_slope, fisheye) is None
    warning = slope_limit_warning(ExplorationOptions().max_path_slope, pinhole)
    assert warning is not None and "max_path_slope" in warning and "22 deg" in warning
    assert slope_limit_warning(math.radians(20.0), pinhole) is None
