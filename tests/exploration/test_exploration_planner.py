import numpy as np
from exploration_maps import corridor, max_free_violation, min_union_clearance, polyline_corridor, snapshot_from_spheres
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from monospheres_daemon.exploration.options import ExplorationOptions
from monospheres_daemon.exploration.sphere_graph_planner import SphereGraph, plan_path
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.mapping.sphere_passage import WAIST_MARGIN

OPTS = ExplorationOptions()
VR = 0.8


def test_corridor_path_is_shortened_and_stays_in_free_space():
    c, r = corridor(30.0, radius=2.5, spacing=2.0)
    snap = snapshot_from_spheres(c, r)
    path = plan_path(snap, [0.0, 0.0, 0.0], [30.0, 0.5, 0.0], OPTS, VR)
    assert path is not None
    np.testing.assert_allclose(path.waypoints[0], [0, 0, 0])
    np.testing.assert_allclose(path.waypoints[-1], [30, 0.5, 0])
    assert len(path.waypoints) == 2  # a straight corridor needs no intermediate waypoint
    assert abs(path.length - np.hypot(30.0, 0.5)) < 1e-9
    assert max_free_violation(path.waypoints, c, r, VR) <= 1e-9


def test_l_shaped_corridor_path_turns_inside_free_space():
    c, r = polyline_corridor([[0, 0, 0], [20, 0, 0], [20, 20, 0]], radius=2.0, spacing=1.5)
    snap = snapshot_from_spheres(c, r)
    path = plan_path(snap, [0.0, 0, 0], [20.0, 20.0, 0], OPTS, VR)
    assert path is not None
    assert len(path.waypoints) >= 3
    assert path.length >= 40.0 - 2 * 2.0 * 1.5  # cannot cut the corner by more than the corridor width allows
    assert max_free_violation(path.waypoints, c, r, VR) <= 1e-9


def test_shortcuts_keep_the_path_margin_from_the_inner_corner():
    c, r = polyline_corridor([[0, 0, 0], [20, 0, 0], [20, 20, 0]], radius=3.0, spacing=1.5)
    snap = snapshot_from_spheres(c, r)
    grazing = plan_path(snap, [0.0, 0, 0], [20.0, 20.0, 0], ExplorationOptions(path_margin=0.0), VR)
    kept = plan_path(snap, [0.0, 0, 0], [20.0, 20.0, 0], ExplorationOptions(path_margin=0.4), VR)
    assert grazing is not None and kept is not None
    assert max_free_violation(grazing.waypoints, c, r, VR + 0.4) > 0.0  # string pulling hugs the corner
    assert max_free_violation(kept.waypoints, c, r, VR + 0.4) <= 1e-9  # 0.4 m deeper inside the free balls
    assert grazing.length < kept.length < grazing.length + 1.0


def _two_route_map():
    """A short narrow route (r = 1.7) and a 60 % longer wide route (r = 5) between A and B."""
    narrow_c, narrow_r = polyline_corridor([[0, 0, 0], [40, 0, 0]], radius=1.7, spacing=1.2)
    wide_c, wide_r = polyline_corridor([[-4, 0, 0], [-4, 14, 0], [44, 14, 0], [44, 0, 0]], radius=5.0, spacing=4.0)
    ends_c = np.array([[-3.0, 0, 0], [43.0, 0, 0]])
    c = np.vstack([narrow_c, wide_c, ends_c])
    r = np.concatenate([narrow_r, wide_r, [3.0, 3.0]])
    return c, r


def test_planner_prefers_longer_high_clearance_route():
    c, r = _two_route_map()
    snap = snapshot_from_spheres(c, r)
    a, b = np.array([-3.0, 0, 0]), np.array([43.0, 0, 0])
    safe = plan_path(snap, a, b, OPTS, VR)
    greedy = plan_path(snap, a, b, ExplorationOptions(clearance_weight=0.0), VR)
    assert safe is not None and greedy is not None
    assert greedy.length < 48.0  # without the clearance term: the straight narrow corridor
    assert safe.length > 60.0  # with it: the detour through the wide spheres
    assert (snap.sphere_radii[safe.spheres] > 2.0).all()
    assert max_free_violation(safe.waypoints, c, r, VR) <= 1e-9


def test_unreachable_goal_and_bad_input_give_none():
    c1, r1 = corridor(10.0)
    c2, r2 = corridor(10.0, y=30.0)
    snap = snapshot_from_spheres(np.vstack([c1, c2]), np.concatenate([r1, r2]))
    assert plan_path(snap, [0, 0, 0], [5, 30, 0], OPTS, VR) is None  # other island
    assert plan_path(snap, [0, 0, 0], [5, 15, 0], OPTS, VR) is None  # goal outside free space
    assert plan_path(snap, [0, 15, 0], [5, 0, 0], OPTS, VR) is None  # start outside free space
    assert plan_path(snap, [np.nan, 0, 0], [5, 0, 0], OPTS, VR) is None
    assert plan_path(snap, [0, 0], [5, 0, 0], OPTS, VR) is None
    assert plan_path(MapSnapshot.empty(), [0, 0, 0], [1, 0, 0], OPTS, VR) is None
    assert plan_path(snap, [0, 0, 0], [5, 0, 0], OPTS, VR) is not None


def test_spheres_below_min_planning_radius_are_not_used():
    # the sphere at 8 m is the only link between those at 6 and 10 m (free balls 1.4 + 0.7 > 2 m, 1.4 + 1.4 < 4 m,
    # and the waist where the 6 and 10 m spheres meet, 0.92 m in radius, is narrower than 0.8 + 0.2 m)
    xs = np.array([0.0, 2, 4, 6, 8, 10, 12, 14, 16])
    c_gap = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    r_gap = np.where(xs == 8, 1.5, 2.2)  # 1.5 m < min_planning_radius
    snap = snapshot_from_spheres(c_gap, r_gap)
    assert plan_path(snap, [0, 0, 0], [16, 0, 0], OPTS, VR) is None
    assert plan_path(snap, [0, 0, 0], [16, 0, 0], ExplorationOptions(min_planning_radius=1.0), VR) is not None


def test_a_waist_between_spheres_whose_free_balls_do_not_overlap_is_a_passage():
    # free balls 1.2 + 1.2 m with centres 3.2 m apart do not overlap; the spheres meet in a circle of 1.2 m
    c = np.array([[0.0, 0.0, 0.0], [3.2, 0.0, 0.0], [6.4, 0.0, 0.0]])
    r = np.array([2.0, 2.0, 2.0])
    snap = snapshot_from_spheres(c, r)
    graph = SphereGraph(snap, OPTS, VR)
    assert len(graph) > 3 and (graph.index[3:] == -1).all()  # waist balls after the spheres
    path = plan_path(snap, [-0.5, 0.0, 0.0], [6.9, 0.0, 0.0], OPTS, VR)
    assert path is not None and (path.spheres == -1).any()
    assert min_union_clearance(path.waypoints, c, r) >= VR - 0.03
    # a vehicle in the waist, outside both free balls, still has a start
    assert graph.search(np.array([1.6, 0.0, 0.0])) is not None
    assert plan_path(snap, [1.6, 0.0, 0.0], [6.9, 0.0, 0.0], OPTS, VR) is not None
    # a narrower waist (0.8 + 0.2 m needed) is no passage
    narrow = snapshot_from_spheres(c * 1.1, r)
    assert plan_path(narrow, [-0.5, 0.0, 0.0], [7.5, 0.0, 0.0], OPTS, VR) is None


def test_only_one_waist_joins_two_parts_of_the_graph():
    # two parallel corridors whose spheres meet in wide waists all along: one chain of waist balls joins them
    a_c, a_r = corridor(10.0, radius=2.0, spacing=1.0)
    b_c = a_c + [0.0, 3.2, 0.0]
    snap = snapshot_from_spheres(np.vstack([a_c, b_c]), np.concatenate([a_r, a_r]))
    graph = SphereGraph(snap, OPTS, VR)
    waist_balls = np.flatnonzero(graph.index == -1)
    assert 0 < len(waist_balls) <= 4
    assert plan_path(snap, [0.0, 0.0, 0.0], [10.0, 3.2, 0.0], OPTS, VR) is not None


def test_malformed_snapshot_parts_are_dropped_not_raised():
    c, r = corridor(10.0)
    good = snapshot_from_spheres(c, r)
    c_bad = np.vstack([c, [[np.nan, 0, 0]]])
    r_bad = np.append(r, 2.0)
    edges = np.vstack([good.edges, [[0, 99], [-1, 2], [3, len(c)]]])
    snap = MapSnapshot(0.0, 1, c_bad, r_bad, edges, np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)))
    graph = SphereGraph(snap, OPTS, VR)
    assert graph.dropped == 3
    assert plan_path(snap, [0, 0, 0], [10, 0, 0], OPTS, VR) is not None
    float_edges = MapSnapshot(0.0, 1, c, r, good.edges.astype(float), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)))
    assert SphereGraph(float_edges, OPTS, VR).dropped > 0
    assert plan_path(float_edges, [0, 0, 0], [10, 0, 0], OPTS, VR) is None  # no usable edges left


def test_path_is_free_detects_a_shrunk_sphere():
    c, r = corridor(20.0, radius=2.5, spacing=2.0)
    snap = snapshot_from_spheres(c, r)
    path = plan_path(snap, [0, 0, 0], [20, 0, 0], OPTS, VR)
    assert path is not None
    assert SphereGraph(snap, OPTS, VR).path_is_free(path.waypoints)
    r2 = r.copy()
    r2[4:7] = 0.9
    assert not SphereGraph(snapshot_from_spheres(c, r2), OPTS, VR).path_is_free(path.waypoints)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(5, 60))
def test_random_maps_paths_stay_in_free_space_and_exist_within_a_component(seed, n):
    rng = np.random.default_rng(seed)
    c = rng.uniform(-12, 12, size=(n, 3)) * [1, 1, 0.3]
    r = rng.uniform(1.0, 5.0, size=n)
    snap = snapshot_from_spheres(c, r)
    usable = r >= OPTS.min_planning_radius
    free = r - VR
    d = np.linalg.norm(c[:, None] - c[None], axis=2)
    # passable: the free balls overlap, or the circle where the spheres meet lies between the centres and
    # has a radius of at least the vehicle's plus the waist margin
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (d**2 + r[:, None] ** 2 - r[None] ** 2) / (2 * d)
        waist = np.sqrt(np.maximum(r[:, None] ** 2 - x**2, 0.0))
    through_waist = (x > 0) & (x < d) & (d < r[:, None] + r[None]) & (waist >= VR + WAIST_MARGIN)
    adjacent = ((d < free[:, None] + free[None] - 1e-9) | through_waist) & usable[:, None] & usable[None]
    _, label = connected_components(coo_matrix(adjacent), directed=False)
    i, j = rng.choice(np.flatnonzero(usable), size=2) if usable.sum() else (0, 0)
    start, goal = c[i], c[j]
    path = plan_path(snap, start, goal, OPTS, VR)
    if not usable.sum():
        assert path is None
        return
    assert (path is not None) == (label[i] == label[j])
    if path is not None:
        np.testing.assert_allclose(path.waypoints[[0, -1]], [start, goal])
        # the vehicle keeps its radius from the boundary of the spheres' union (sampled: 3 cm of slack)
        assert min_union_clearance(path.waypoints, c[usable], r[usable]) >= VR - 0.03
        assert path.cost >= path.length - 1e-6  # every metre costs at least a metre
