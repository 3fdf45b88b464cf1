import numpy as np

from vio_adapters.landmarks import LandmarkTracker


def test_points_keep_ids_within_the_radius_and_remember_the_closest_view():
    rng = np.random.default_rng(0)
    tracker = LandmarkTracker(radius=0.05, id_base=1000)
    first = rng.uniform(-5, 5, (20, 3)) + [10, 0, 0]
    ids1, d1 = tracker.associate(first, np.zeros(3))
    np.testing.assert_array_equal(ids1, np.arange(1000, 1020))
    np.testing.assert_allclose(d1, np.linalg.norm(first, axis=1))
    moved = first + rng.normal(0, 0.005, first.shape)
    moved[3] += 1.0  # jumped: a new landmark
    order = rng.permutation(20)
    camera_far = np.array([-20.0, 0.0, 0.0])
    ids2, d2 = tracker.associate(moved[order], camera_far)
    expected = ids1[order].copy()
    expected[order == 3] = 1020
    np.testing.assert_array_equal(ids2, expected)
    np.testing.assert_allclose(d2[order != 3], d1[order][order != 3], atol=1e-9)  # closer first view is kept


def test_two_new_points_near_one_old_point_get_one_old_id_and_one_new():
    tracker = LandmarkTracker(radius=0.1)
    tracker.associate(np.array([[1.0, 0.0, 0.0]]), np.zeros(3))
    ids, _ = tracker.associate(np.array([[1.05, 0.0, 0.0], [1.01, 0.0, 0.0]]), np.zeros(3))
    np.testing.assert_array_equal(ids, [1, 0])


def test_given_ids_track_the_smallest_observation_distance():
    tracker = LandmarkTracker(radius=0.05)
    pts = np.array([[2.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    np.testing.assert_allclose(tracker.remember(pts, np.array([7, 9]), np.zeros(3)), [2.0, 3.0])
    far = tracker.remember(pts[::-1], np.array([9, 7]), np.array([0.0, 0.0, 10.0]))
    np.testing.assert_allclose(far, [3.0, 2.0])
    new = tracker.remember(pts[:1], np.array([11]), np.array([0.0, 0.0, 10.0]))
    np.testing.assert_allclose(new, [np.hypot(2.0, 10.0)])
