import numpy as np
from exploration_maps import max_free_violation
from hypothesis import given, settings
from hypothesis import strategies as st

from monospheres_daemon.exploration.free_space import points_in_balls, segments_in_balls


def test_segment_through_touching_chain_is_free_and_a_gap_is_not():
    centers = np.array([[0.0, 0, 0], [1.8, 0, 0], [3.6, 0, 0]])
    radii = np.ones(3)
    starts = np.array([[-0.5, 0, 0], [-0.5, 0, 0], [0.0, 0, 0]])
    ends = np.array([[4.0, 0, 0], [4.0, 1.5, 0], [0.0, 0, 0]])
    free = segments_in_balls(starts, ends, centers, radii)
    assert free.tolist() == [True, False, True]
    gapped = segments_in_balls(starts[:1], ends[:1], np.array([[0.0, 0, 0], [2.1, 0, 0]]), np.ones(2))
    assert not gapped[0]


def test_no_balls_means_no_free_space():
    assert not segments_in_balls(np.zeros((1, 3)), np.ones((1, 3)), np.zeros((0, 3)), np.zeros(0))[0]
    assert not points_in_balls(np.zeros((1, 3)), np.zeros((0, 3)), np.zeros(0))[0]


coords = st.floats(-5.0, 5.0, allow_nan=False)
point = st.tuples(coords, coords, coords)


@settings(max_examples=150, deadline=None)
@given(
    balls=st.lists(st.tuples(point, st.floats(0.3, 3.0)), min_size=1, max_size=8),
    a=point,
    b=point,
)
def test_exact_segment_test_agrees_with_dense_sampling(balls, a, b):
    centers = np.array([c for c, _ in balls])
    radii = np.array([r for _, r in balls])
    free = segments_in_balls(np.array([a]), np.array([b]), centers, radii)[0]
    violation = max_free_violation(np.array([a, b]), centers, radii, 0.0, step=0.005)
    if free:
        assert violation <= 1e-7
    if violation > 1e-3:
        assert not free
