import numpy as np
import pytest

from monospheres_daemon.exploration.flown_trail import FlownTrail, TrailCrossing, trail_crossings


def line(x0: float, x1: float, step: float = 1.0) -> np.ndarray:
    xs = np.arange(x0, x1 + 1e-9, step) if x1 >= x0 else np.arange(x0, x1 - 1e-9, -step)
    return np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])


def test_trail_keeps_a_point_every_spacing_metres_and_ignores_broken_poses():
    trail = FlownTrail(spacing=1.0, capacity=100)
    for x in np.arange(0.0, 5.01, 0.25):
        trail.add(np.array([x, 0.0, 0.0]))
    trail.add(np.array([np.nan, 0.0, 0.0]))
    trail.add(np.array([np.inf, 0.0, 0.0]))
    np.testing.assert_allclose(trail.points[:, 0], [0, 1, 2, 3, 4, 5])


def test_trail_drops_its_oldest_points_beyond_its_capacity():
    trail = FlownTrail(spacing=1.0, capacity=3)
    for x in range(6):
        trail.add(np.array([float(x), 0.0, 0.0]))
    np.testing.assert_allclose(trail.points[:, 0], [3, 4, 5])


@pytest.mark.parametrize(("spacing", "capacity"), [(0.0, 10), (-1.0, 10), (1.0, 1)])
def test_trail_refuses_a_spacing_or_capacity_it_cannot_work_with(spacing, capacity):
    with pytest.raises(ValueError):
        FlownTrail(spacing, capacity)


def test_crossing_is_the_stretch_between_reachable_and_unreachable_points_with_none_between():
    pts = line(0, 30)  # reachable to x = 10, no usable sphere from 11 to 19, unreachable from 20
    near, far = pts[:, 0] <= 10, pts[:, 0] >= 20
    crossings = trail_crossings(pts, near, far, max_length=50.0)
    assert crossings == [TrailCrossing(near=10, far=20, length=pytest.approx(10.0))]
    np.testing.assert_allclose(crossings[0].waypoints(pts)[:, 0], np.arange(10, 21))
    assert trail_crossings(pts, near, far, max_length=9.0) == []  # the stretch is longer than allowed


def test_crossing_flown_the_other_way_is_retraced_backwards_and_the_shortest_comes_first():
    out, back = line(0, 30), line(30, 0)[1:]
    pts = np.vstack([out, back])  # flown out to the unreachable part and back
    near = (pts[:, 0] <= 10) & (np.arange(len(pts)) >= len(out))  # only the way back counts as reachable ...
    near |= (pts[:, 0] <= 6) & (np.arange(len(pts)) < len(out))  # ... and on the way out only to x = 6
    far = pts[:, 0] >= 20
    crossings = trail_crossings(pts, near, far, max_length=50.0)
    assert [c.length for c in crossings] == pytest.approx([10.0, 14.0])
    first = crossings[0]
    assert first.far < first.near  # the way back: from x = 10 at a late index to x = 20 at an earlier one
    np.testing.assert_allclose(first.waypoints(pts)[:, 0], np.arange(10, 21))


def test_no_crossing_without_both_kinds_of_point_or_with_mismatched_labels():
    pts = line(0, 10)
    assert trail_crossings(pts, np.ones(len(pts), bool), np.zeros(len(pts), bool), 50.0) == []
    assert trail_crossings(pts, np.ones(3, bool), np.zeros(3, bool), 50.0) == []
    both = np.ones(len(pts), bool)  # a point in both kinds of ball counts as reachable
    assert trail_crossings(pts, both, both, 50.0) == []
