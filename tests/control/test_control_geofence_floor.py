import numpy as np

from monospheres_daemon.control.geofence import check_geofence, inside_fence
from monospheres_daemon.geometry import Box

BOX = Box([0, 0, 0], [20, 20, 8])


def test_margin_applies_to_sides_and_top_but_not_the_floor():
    low_flight = np.array([[5.0, 5.0, 0.5], [6.0, 5.0, 0.4]])
    assert not check_geofence(low_flight, BOX, 1.0, 0.1).breach
    assert inside_fence(np.array([5.0, 5.0, 0.5]), BOX, 1.0)
    assert check_geofence(np.array([[0.5, 5.0, 2.0]]), BOX, 1.0, 0.1).breach  # side margin
    assert check_geofence(np.array([[5.0, 5.0, 7.5]]), BOX, 1.0, 0.1).breach  # top margin
    assert not inside_fence(np.array([5.0, 5.0, -0.1]), BOX, 1.0)  # below the floor
    assert not inside_fence(np.array([np.nan, 5.0, 2.0]), BOX, 1.0)
