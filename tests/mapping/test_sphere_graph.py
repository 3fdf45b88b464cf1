"""The sphere graph's edge arrays follow every change of the graph (they are cached between changes)."""

from __future__ import annotations

import numpy as np
import pytest

from monospheres_daemon.mapping.sphere_graph import SphereGraph


def _passable_pairs(centres: np.ndarray, radii: np.ndarray, vehicle_radius: float, margin: float
                    ) -> set[tuple[int, int]]:
    """Intersecting pairs whose balls shrunk by the vehicle radius overlap or whose meeting circle lies between
    the centres with a radius of at least ``vehicle_radius + margin`` (all intersecting pairs for zeros)."""
    d = np.linalg.norm(centres[:, None] - centres[None, :], axis=2)
    ri, rj = radii[:, None], radii[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (d**2 + ri**2 - rj**2) / (2 * d)
    circle = np.sqrt(np.maximum(ri**2 - x**2, 0.0))
    waist = (x > 0) & (x < d) & (circle >= vehicle_radius + margin)
    ok = (d < ri + rj) & ((d < ri + rj - 2 * vehicle_radius) | waist)
    i, j = np.nonzero(np.triu(ok, k=1))
    return set(zip(i.tolist(), j.tolist(), strict=True))


@pytest.mark.parametrize(("vehicle_radius", "margin"), [(0.0, 0.0), (0.8, 0.2)])
def test_edges_match_the_passable_pairs_after_every_add_and_remove(vehicle_radius: float, margin: float) -> None:
    rng = np.random.default_rng(3)
    g = SphereGraph(vehicle_radius, margin)
    for step in range(30):
        slots = g.add(rng.uniform(-10.0, 10.0, (5, 3)), rng.uniform(1.0, 3.0, 5))
        g.update_edges(slots)
        if step % 3 == 2:
            alive = g.index.alive_ids()
            g.remove(rng.choice(alive, size=4, replace=False))
        centres, radii, edges = g.arrays()
        assert {tuple(e) for e in edges.tolist()} == _passable_pairs(centres, radii, vehicle_radius, margin)
        assert len(edges) == g.n_edges
    _, _, before = g.arrays()
    _, _, again = g.arrays()
    again[:] = -1  # a caller's copy: changing it leaves the graph's edges alone
    assert (g.arrays()[2] == before).all()


def test_pruning_keeps_the_passage_between_spheres_the_vehicle_needs() -> None:
    # a chain a - b - c; b is redundant next to the larger a, but only through b does the vehicle (radius 0.8)
    # get from a to c: the spheres a and c intersect, but the circle where they meet is 0.83 m in radius
    centres = np.array([[0.0, 0.0, 0.0], [1.2, 0.0, 0.0], [3.3, 0.0, 0.0]])
    radii = np.array([2.0, 1.9, 1.7])
    for (vehicle_radius, margin), survivors in (((0.0, 0.0), 2), ((0.8, 0.2), 3)):
        g = SphereGraph(vehicle_radius, margin)
        slots = g.add(centres, radii)
        g.update_edges(slots)
        g.prune_redundant(slots, 0.9)
        assert len(g) == survivors
