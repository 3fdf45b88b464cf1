import numpy as np
import pytest

from monospheres_daemon.control.polyline import Polyline


def test_arc_length_points_and_tangents():
    p = Polyline(np.array([[0, 0, 0], [3, 0, 0], [3, 4, 0]], float))
    assert p.length == pytest.approx(7.0)
    np.testing.assert_allclose(p.point_at(5.0), [3, 2, 0])
    np.testing.assert_allclose(p.point_at(-1.0), [0, 0, 0])
    np.testing.assert_allclose(p.point_at(100.0), [3, 4, 0])
    np.testing.assert_allclose(p.tangent_at(1.0), [1, 0, 0])
    np.testing.assert_allclose(p.tangent_at(6.0), [0, 1, 0])
    np.testing.assert_allclose(p.turn_angles(), [np.pi / 2])


def test_projection_respects_window():
    p = Polyline(np.array([[0, 0, 0], [10, 0, 0], [0, 0.5, 0]], float))
    assert p.project(np.array([2.0, 0.3, 0.0]), 0.0, 5.0) == pytest.approx(2.0)
    assert p.project(np.array([2.0, 0.3, 0.0]), 12.0, 30.0) == pytest.approx(18.0, abs=0.05)


def test_duplicates_merged_and_single_point_path():
    p = Polyline(np.array([[1, 1, 1], [1, 1, 1], [2, 1, 1]], float))
    assert len(p.points) == 2
    single = Polyline(np.array([[1, 2, 3]], float))
    assert single.length == 0.0
    np.testing.assert_allclose(single.point_at(3.0), [1, 2, 3])
    np.testing.assert_allclose(single.tangent_at(0.0), 0.0)
    assert single.project(np.zeros(3)) == 0.0


@pytest.mark.parametrize("bad", [np.zeros((0, 3)), np.zeros((3, 2)), np.array([[0, 0, 0], [np.nan, 0, 0]])])
def test_malformed_paths_are_refused(bad):
    with pytest.raises(ValueError):
        Polyline(bad)
