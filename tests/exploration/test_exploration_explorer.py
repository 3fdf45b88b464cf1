from dataclasses import replace

import numpy as np
from exploration_maps import corridor, frontier_cluster, max_free_violation, snapshot_from_spheres

from monospheres_daemon.exploration.explorer import Explorer, PlanStatus
from monospheres_daemon.exploration.options import ExplorationOptions
from monospheres_daemon.geometry import Box
from monospheres_daemon.mapping.snapshot import MapSnapshot

OPTS = ExplorationOptions()
VR = 0.8
BIG = Box(np.full(3, -200.0), np.full(3, 200.0))


def _corridor_with_frontiers(clusters):
    c, r = corridor(60.0, radius=3.0, spacing=2.5)
    frontiers = np.vstack([frontier_cluster(center, n, 2.0, seed=k) for k, (center, n) in enumerate(clusters)])
    return snapshot_from_spheres(c, r, frontiers), c, r


def test_goal_path_reaches_the_viewpoint_inside_free_space():
    snap, c, r = _corridor_with_frontiers([([64.0, 0, 0], 30)])
    plan = Explorer(OPTS, BIG, VR).plan(snap, np.zeros(3), 0.0, now=0.0)
    assert plan.status is PlanStatus.GOAL
    assert plan.frontiers_seen >= OPTS.min_frontiers_per_viewpoint
    np.testing.assert_allclose(plan.path.waypoints[0], np.zeros(3))
    np.testing.assert_allclose(plan.path.waypoints[-1], plan.viewpoint.position)
    assert max_free_violation(plan.path.waypoints, c, r, VR) <= 1e-9
    assert set(plan.timings_ms) == {"graph", "sampling", "scoring", "path", "total"}
    assert not plan.local  # the frontiers are 64 m away: only the whole-map stage finds them


def test_done_without_frontiers_and_no_start_on_bad_input():
    c, r = corridor(20.0)
    snap = snapshot_from_spheres(c, r)
    ex = Explorer(OPTS, BIG, VR)
    assert ex.plan(snap, np.zeros(3), 0.0, 0.0).status is PlanStatus.DONE
    for snapshot, pos, yaw in [
        (MapSnapshot.empty(), np.zeros(3), 0.0),
        (snap, np.array([np.nan, 0, 0]), 0.0),
        (snap, np.zeros(3), np.nan),
        (snap, np.array([5.0, 40.0, 0]), 0.0),
        (snap, np.zeros(2), 0.0),
    ]:
        plan = ex.plan(snapshot, pos, yaw, 0.0)
        assert plan.status is PlanStatus.NO_START
        assert plan.reason and plan.viewpoint is None and plan.path is None


def test_local_viewpoint_preferred_over_a_far_better_one():
    snap, _, _ = _corridor_with_frontiers([([8.0, 4.0, 0], 9), ([55.0, 4.0, 0], 300)])
    flat = ExplorationOptions(clearance_weight=0.0)  # cost = path length, to compare scores plainly
    local = Explorer(flat, BIG, VR).plan(snap, np.zeros(3), 0.0, 0.0)
    assert local.status is PlanStatus.GOAL and local.local
    assert np.linalg.norm(local.viewpoint.position) <= flat.local_radius
    everywhere = Explorer(replace(flat, local_radius=100.0), BIG, VR).plan(snap, np.zeros(3), 0.0, 0.0)
    assert everywhere.viewpoint.position[0] > 40.0  # by score alone the far cluster wins


def test_goals_outside_the_bounds_are_never_chosen():
    snap, _, _ = _corridor_with_frontiers([([20.0, 4.0, 0], 40), ([40.0, 4.0, 0], 40)])
    bounds = Box(np.array([-5.0, -5, -5]), np.array([30.0, 5, 5]))
    ex = Explorer(OPTS, bounds, VR, seed=3)
    for k in range(10):
        plan = ex.plan(snap, np.array([2.5 * k, 0, 0]), 0.0, float(k))
        if plan.status is PlanStatus.GOAL:
            assert bounds.contains(plan.viewpoint.position[None])[0]
            ex.mark_reached(plan.viewpoint)


def test_reached_viewpoints_are_blocked_until_done():
    snap, _, _ = _corridor_with_frontiers([([10.0, 5.0, 0], 12)])
    ex = Explorer(OPTS, BIG, VR, seed=1)
    statuses = []
    for k in range(40):
        plan = ex.plan(snap, np.zeros(3), 0.0, float(k))
        statuses.append(plan.status)
        if plan.status is not PlanStatus.GOAL:
            break
        for old in ex.blocked_viewpoints:
            turn = abs(np.angle(np.exp(1j * (plan.viewpoint.heading - old.heading))))
            close = np.linalg.norm(plan.viewpoint.position - old.position) < OPTS.blocking_distance
            assert not (close and turn < OPTS.blocking_heading)
        ex.mark_reached(plan.viewpoint)
    assert statuses[-1] is PlanStatus.DONE and statuses[0] is PlanStatus.GOAL
    assert len(ex.blocked_viewpoints) == len(statuses) - 1

    no_vpb = Explorer(ExplorationOptions(blocking_enabled=False), BIG, VR, seed=1)
    for k in range(len(statuses) + 2):
        plan = no_vpb.plan(snap, np.zeros(3), 0.0, float(k))
        assert plan.status is PlanStatus.GOAL  # without blocking the same frontiers attract forever
        no_vpb.mark_reached(plan.viewpoint)
    assert no_vpb.blocked_viewpoints == ()


def test_path_still_valid_until_a_sphere_under_it_shrinks():
    snap, c, r = _corridor_with_frontiers([([40.0, 4.0, 0], 40)])
    ex = Explorer(ExplorationOptions(local_radius=50.0), BIG, VR)
    plan = ex.plan(snap, np.zeros(3), 0.0, 0.0)
    assert plan.status is PlanStatus.GOAL
    assert ex.path_still_valid(snap, plan.path, VR)
    shrunk = r.copy()
    mid = np.argmin(np.abs(c[:, 0] - plan.viewpoint.position[0] / 2))
    shrunk[mid - 1: mid + 2] = 1.0
    assert not ex.path_still_valid(snapshot_from_spheres(c, shrunk, snap.frontiers, version=2), plan.path, VR)
    assert not ex.path_still_valid(MapSnapshot.empty(), plan.path, VR)


def test_plan_home_and_injected_clock():
    ticks = iter(np.arange(0.0, 1000.0, 0.001))
    snap, c, r = _corridor_with_frontiers([([30.0, 4.0, 0], 20)])
    ex = Explorer(OPTS, BIG, VR, clock=lambda: float(next(ticks)))
    plan = ex.plan(snap, np.array([30.0, 0, 0]), 0.0, 0.0)
    assert plan.timings_ms["total"] >= plan.timings_ms["graph"] > 0.0
    home = ex.plan_home(snap, np.array([50.0, 0, 0]), np.zeros(3))
    assert home is not None
    np.testing.assert_allclose(home.waypoints[[0, -1]], [[50, 0, 0], [0, 0, 0]])
    assert max_free_violation(home.waypoints, c, r, VR) <= 1e-9
    assert ex.plan_home(snap, np.array([50.0, 0, 0]), np.array([0.0, 30, 0])) is None
    assert ex.plan_home(snap, np.array([np.nan, 0, 0]), np.zeros(3)) is None


def test_plan_home_from_outside_the_free_space_starts_with_a_straight_rejoin():
    snap, c, r = _corridor_with_frontiers([([30.0, 4.0, 0], 20)])
    ex = Explorer(OPTS, BIG, VR)
    outside = np.array([30.0, 0.0, 4.0])  # 1.8 m above the corridor's free balls (free radius 2.2 m)
    home = ex.plan_home(snap, outside, np.zeros(3))
    assert home is not None
    np.testing.assert_allclose(home.waypoints[[0, -1]], [outside, [0, 0, 0]])
    assert max_free_violation(home.waypoints[1:], c, r, VR) <= 1e-9  # all but the rejoin segment
    assert np.linalg.norm(home.waypoints[1] - outside) <= 1.8 + 0.1 * 2.2 + 1e-9  # straight into the nearest ball
    assert home.length >= np.linalg.norm(outside) - 1e-9
    far = np.array([30.0, 0.0, 2.2 + OPTS.cycle.rejoin_distance + 0.5])
    assert ex.plan_home(snap, far, np.zeros(3)) is None


def test_partial_home_path_ends_at_the_free_space_nearest_to_an_unmapped_home():
    snap, c, r = _corridor_with_frontiers([([30.0, 4.0, 0], 20)])
    ex = Explorer(OPTS, BIG, VR)
    home = np.array([-10.0, 0.0, 0.0])  # 7.8 m beyond the first free ball (rejoin distance 3 m)
    assert ex.plan_home(snap, np.array([30.0, 0, 0]), home) is None
    part = ex.plan_home(snap, np.array([30.0, 0, 0]), home, partial=True)
    assert part is not None
    np.testing.assert_allclose(part.waypoints[-1], [-2.2, 0.0, 0.0], atol=1e-9)  # the edge facing home
    assert max_free_violation(part.waypoints, c, r, VR) <= 1e-9
    full = ex.plan_home(snap, np.array([30.0, 0, 0]), np.array([-4.0, 0.0, 0.0]), partial=True)
    np.testing.assert_allclose(full.waypoints[-1], [-4.0, 0.0, 0.0])  # within rejoin distance: ends at home


def test_goal_paths_stay_inside_the_fence_sides_and_top():
    snap, c, r = _corridor_with_frontiers([([30.0, 4.0, 0], 20)])
    low_top = Box(np.array([-200.0, -200.0, -200.0]), np.array([200.0, 200.0, 0.5]))
    ex = Explorer(OPTS, low_top, VR)
    over = ex.plan_home(snap, np.zeros(3), np.array([20.0, 0.0, 1.5]), fenced=True)
    assert over is None  # its goal is above the fence's top
    assert ex.plan_home(snap, np.zeros(3), np.array([20.0, 0.0, 1.5])) is not None  # home paths are not fenced
    below = ex.plan_home(snap, np.zeros(3), np.array([20.0, 0.0, -1.5]), fenced=True)
    assert below is not None  # the fence has no floor
    narrow = Box(np.array([-200.0, -0.5, -200.0]), np.array([200.0, 0.5, 200.0]))
    side = Explorer(OPTS, narrow, VR).plan_home(snap, np.zeros(3), np.array([20.0, 1.5, 0.0]), fenced=True)
    assert side is None
    plan = Explorer(OPTS, narrow, VR).plan(snap, np.array([30.0, 0, 0]), 0.0, 0.0)
    assert plan.path is None or (np.abs(plan.path.waypoints[1:, 1]) <= 0.5).all()


def test_malformed_snapshots_are_counted_not_raised():
    snap, c, r = _corridor_with_frontiers([([30.0, 4.0, 0], 20)])
    ex = Explorer(OPTS, BIG, VR)
    nan_frontiers = replace(snap, frontiers=np.vstack([snap.frontiers, [[np.nan, 0, 0]] * 3]))
    plan = ex.plan(nan_frontiers, np.array([25.0, 0, 0]), 0.0, 0.0)
    assert plan.status is PlanStatus.GOAL and plan.dropped == 3
    flat_frontiers = replace(snap, frontiers=np.zeros((4, 2)))
    plan = ex.plan(flat_frontiers, np.array([25.0, 0, 0]), 0.0, 0.0)
    assert plan.status is PlanStatus.DONE and plan.dropped == 1
    short_radii = replace(snap, sphere_radii=r[:-1])
    plan = ex.plan(short_radii, np.zeros(3), 0.0, 0.0)
    assert plan.status is PlanStatus.NO_START and plan.dropped >= len(c)
    bad_centers = replace(snap, sphere_centers="not an array")
    assert ex.plan(bad_centers, np.zeros(3), 0.0, 0.0).status is PlanStatus.NO_START
