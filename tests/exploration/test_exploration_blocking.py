import numpy as np

from monospheres_daemon.exploration.viewpoint_blocking import Viewpoint, ViewpointBlocking


def test_blocks_by_distance_and_heading_with_wraparound():
    b = ViewpointBlocking(distance=7.0, heading=np.pi / 3)
    assert not b.blocked(np.zeros((1, 3)), np.zeros(1)).any()
    assert b.add(Viewpoint(np.zeros(3), np.pi - 0.1))
    pos = np.array([[1.0, 0, 0], [1.0, 0, 0], [8.0, 0, 0], [0, 6.9, 0]])
    yaw = np.array([-np.pi + 0.1, 0.0, np.pi - 0.1, np.pi - 0.1 + 1.0])
    assert b.blocked(pos, yaw).tolist() == [True, False, False, True]


def test_refuses_non_finite_viewpoints():
    b = ViewpointBlocking(7.0, 1.0)
    assert not b.add(Viewpoint(np.array([np.nan, 0, 0]), 0.0))
    assert not b.add(Viewpoint(np.zeros(3), np.inf))
    assert len(b) == 0 and b.viewpoints == ()
    b.add(Viewpoint(np.ones(3), 0.5))
    assert len(b.viewpoints) == 1 and b.viewpoints[0].heading == 0.5
