import dataclasses

import numpy as np
from exploration_maps import corridor, frontier_cluster, snapshot_from_spheres
from scipy.spatial import cKDTree

from monospheres_daemon.exploration.options import ExplorationOptions
from monospheres_daemon.exploration.sphere_graph_planner import SphereGraph
from monospheres_daemon.exploration.viewpoint_blocking import Viewpoint, ViewpointBlocking
from monospheres_daemon.exploration.viewpoints import sample_viewpoints
from monospheres_daemon.geometry import Box

OPTS = ExplorationOptions()
VR = 0.8
BIG = Box(np.full(3, -100.0), np.full(3, 100.0))


def _sample(snap, start, bounds=BIG, blocking=None, opts=OPTS, seed=0):
    graph = SphereGraph(snap, opts, VR)
    search = graph.search(np.asarray(start, dtype=float))
    f = snap.frontiers
    cands = sample_viewpoints(graph, search, f, cKDTree(f), np.arange(len(f)), opts, bounds, blocking,
                              np.random.default_rng(seed))
    return graph, search, cands


def _recount(position, heading, frontiers, opts):
    """Independent count: range, horizontal angle via dot products, vertical angle via asin."""
    seen = 0
    forward = np.array([np.cos(heading), np.sin(heading)])
    for f in frontiers:
        d = f - position
        dist = np.linalg.norm(d)
        if dist == 0 or dist > opts.frontier_visibility_distance:
            continue
        horizontal = d[:2] / np.linalg.norm(d[:2])
        if np.dot(horizontal, forward) < np.cos(opts.viewpoint_fov / 2) - 1e-12:
            continue
        if abs(np.arcsin(d[2] / dist)) > opts.viewpoint_vertical_fov / 2 + 1e-12:
            continue
        seen += 1
    return seen


def _two_islands():
    c1, r1 = corridor(20.0, radius=3.0, spacing=2.5)
    c2, r2 = corridor(20.0, radius=3.0, spacing=2.5, y=12.0)
    frontiers = np.vstack([frontier_cluster([24.0, 0, 0], 30, 2.0, seed=1),
                           frontier_cluster([10.0, 16.5, 0], 40, 3.0, seed=2)])
    snap = snapshot_from_spheres(np.vstack([c1, c2]), np.concatenate([r1, r2]), frontiers)
    return snap, c1, r1


def test_viewpoints_see_the_frontiers_they_claim():
    snap, _, _ = _two_islands()
    _, _, cands = _sample(snap, [0.0, 0, 0])
    assert len(cands) > 20
    for k in range(len(cands)):
        seen = _recount(cands.positions[k], cands.headings[k], snap.frontiers, OPTS)
        assert seen == cands.frontiers_seen[k]
        assert seen >= OPTS.min_frontiers_per_viewpoint


def test_viewpoints_only_in_reachable_free_space():
    snap, c1, r1 = _two_islands()
    graph, search, cands = _sample(snap, [0.0, 0, 0])
    assert len(cands) > 0
    d = np.linalg.norm(cands.positions[:, None] - c1[None], axis=2)
    assert ((d <= (r1 - VR)[None] + 1e-9).any(axis=1)).all()  # inside the start island, with clearance
    assert np.isfinite(search.costs[cands.spheres]).all()
    _, _, other = _sample(snap, [0.0, 12.0, 0])  # the other island has valid viewpoints of its own
    assert len(other) > 0 and (other.positions[:, 1] > 9.0).all()


def test_viewpoints_keep_the_margin_inside_their_sphere():
    snap, _, _ = _two_islands()
    graph, _, cands = _sample(snap, [0.0, 0, 0])
    depth = np.linalg.norm(cands.positions - graph.centers[cands.spheres], axis=1)
    room = graph.free_radii[cands.spheres] - OPTS.viewpoint_margin
    assert OPTS.viewpoint_margin > 0.0 and (room > 0.0).all()
    assert (depth <= room + 1e-9).all()
    assert depth.max() > 0.8 * room.max()  # the shrunk ball is used, not only its centre
    flush = dataclasses.replace(OPTS, viewpoint_margin=0.0)
    graph0, _, wide = _sample(snap, [0.0, 0, 0], opts=flush)
    depth0 = np.linalg.norm(wide.positions - graph0.centers[wide.spheres], axis=1)
    assert (depth0 > graph0.free_radii[wide.spheres] - OPTS.viewpoint_margin).any()


def test_a_margin_larger_than_the_free_ball_gives_its_centre():
    snap, _, _ = _two_islands()
    huge = dataclasses.replace(OPTS, viewpoint_margin=5.0)
    graph, _, cands = _sample(snap, [0.0, 0, 0], opts=huge)
    assert len(cands) > 0
    np.testing.assert_allclose(cands.positions, graph.centers[cands.spheres], atol=1e-12)


def test_no_viewpoint_outside_the_bounds():
    snap, _, _ = _two_islands()
    bounds = Box(np.array([-10.0, -10, -10]), np.array([18.0, 10, 10]))
    _, _, cands = _sample(snap, [0.0, 0, 0], bounds=bounds)
    assert len(cands) > 0
    assert bounds.contains(cands.positions).all()
    _, _, unbounded = _sample(snap, [0.0, 0, 0])
    assert (unbounded.positions[:, 0] > 18.0).any()  # the bound did cut something


def test_blocked_viewpoints_are_not_sampled():
    snap, _, _ = _two_islands()
    _, _, free = _sample(snap, [0.0, 0, 0])
    best = int(np.argmax(free.frontiers_seen))
    visited = Viewpoint(free.positions[best], float(free.headings[best]))
    blocking = ViewpointBlocking(OPTS.blocking_distance, OPTS.blocking_heading)
    blocking.add(visited)
    _, _, cands = _sample(snap, [0.0, 0, 0], blocking=blocking)
    near = np.linalg.norm(cands.positions - visited.position, axis=1) < OPTS.blocking_distance
    turn = np.abs(np.angle(np.exp(1j * (cands.headings - visited.heading))))
    assert not (near & (turn < OPTS.blocking_heading)).any()
    near_free = np.linalg.norm(free.positions - visited.position, axis=1) < OPTS.blocking_distance
    assert near_free.sum() > 5  # blocking removed something real


def test_no_frontiers_or_no_reachable_sphere_gives_no_candidates():
    c, r = corridor(10.0)
    snap = snapshot_from_spheres(c, r)
    _, _, cands = _sample(snap, [0.0, 0, 0])
    assert len(cands) == 0
