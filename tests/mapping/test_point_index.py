"""PointIndex queries against brute force, with many deleted points (deleted slots stay in the KD-trees)."""

from __future__ import annotations

import numpy as np

from monospheres_daemon.mapping.point_index import PointIndex


def _index_with_deleted_clusters(seed: int) -> tuple[PointIndex, np.ndarray]:
    rng = np.random.default_rng(seed)
    index = PointIndex(min_recent=64)
    for _ in range(8):
        index.add(rng.uniform(-20.0, 20.0, size=(300, 3)))
        pos = index.positions
        # Delete whole balls, as free space deletes clusters of points: queries inside them see only deleted points.
        centre = rng.uniform(-15.0, 15.0, size=3)
        index.remove(np.nonzero(np.linalg.norm(pos - centre, axis=1) < 6.0)[0])
        index.nearest(np.zeros((1, 3)))  # rebuild the trees now and then, as updates do
    return index, rng.uniform(-22.0, 22.0, size=(400, 3))


def test_nearest_matches_brute_force_when_the_nearest_points_are_deleted() -> None:
    index, queries = _index_with_deleted_clusters(0)
    alive = index.alive_ids()
    d_all = np.linalg.norm(queries[:, None, :] - index.positions[alive][None, :, :], axis=2)
    for upper in (np.inf, 4.0):
        for k in (1, 8):
            dist, slot = index.nearest(queries, upper=upper, k=k)
            ref = d_all.min(axis=1)
            ref = np.where(ref < upper, ref, np.inf)
            np.testing.assert_allclose(dist, ref, rtol=1e-12)
            found = np.isfinite(ref)
            assert (slot[~found] == -1).all()
            assert index.alive[slot[found]].all()
            hit = np.linalg.norm(index.positions[slot[found]] - queries[found], axis=1)
            np.testing.assert_allclose(hit, ref[found])


def test_ball_query_distances_match_brute_force() -> None:
    index, queries = _index_with_deleted_clusters(1)
    radius = np.random.default_rng(2).uniform(0.5, 4.0, len(queries))
    q, s, d = index.query_ball_distances(queries, radius)
    alive = index.alive_ids()
    d_all = np.linalg.norm(queries[:, None, :] - index.positions[alive][None, :, :], axis=2)
    rq, rs = np.nonzero(d_all <= radius[:, None])
    assert sorted(zip(q.tolist(), s.tolist(), strict=True)) == sorted(zip(rq.tolist(), alive[rs].tolist(), strict=True))
    np.testing.assert_allclose(d, np.linalg.norm(queries[q] - index.positions[s], axis=1))
    q2, s2 = index.query_ball(queries, radius)
    np.testing.assert_array_equal(q2, q)
    np.testing.assert_array_equal(s2, s)
