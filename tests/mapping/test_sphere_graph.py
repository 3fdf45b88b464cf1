"""The sphere graph's edge arrays follow every change of the graph (they are cached between changes)."""

from __future__ import annotations

import numpy as np

from monospheres_daemon.mapping.sphere_graph import SphereGraph


def _intersecting_pairs(centres: np.ndarray, radii: np.ndarray) -> set[tuple[int, int]]:
    d = np.linalg.norm(centres[:, None] - centres[None, :], axis=2)
    i, j = np.nonzero(np.triu(d < radii[:, None] + radii[None, :], k=1))
    return set(zip(i.tolist(), j.tolist(), strict=True))


def test_edges_match_the_intersecting_pairs_after_every_add_and_remove() -> None:
    rng = np.random.default_rng(3)
    g = SphereGraph()
    for step in range(30):
        slots = g.add(rng.uniform(-10.0, 10.0, (5, 3)), rng.uniform(1.0, 3.0, 5))
        g.update_edges(slots)
        if step % 3 == 2:
            alive = g.index.alive_ids()
            g.remove(rng.choice(alive, size=4, replace=False))
        centres, radii, edges = g.arrays()
        assert {tuple(e) for e in edges.tolist()} == _intersecting_pairs(centres, radii)
        assert len(edges) == g.n_edges
    _, _, before = g.arrays()
    _, _, again = g.arrays()
    again[:] = -1  # a caller's copy: changing it leaves the graph's edges alone
    assert (g.arrays()[2] == before).all()
