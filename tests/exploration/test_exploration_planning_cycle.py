import numpy as np
import pytest

from monospheres_daemon.exploration.explorer import Explorer, PlanStatus
from monospheres_daemon.exploration.options import ExplorationOptions, PlanningCycleOptions
from monospheres_daemon.exploration.planning_cycle import (
    RECONNECT_MOVES,
    TRAIL_MOVES,
    CycleStatus,
    PlanningCycle,
)
from monospheres_daemon.exploration.viewpoint_blocking import Viewpoint
from monospheres_daemon.geometry import Box
from monospheres_daemon.mapping.snapshot import MapSnapshot
from tests.exploration.exploration_maps import corridor, frontier_cluster, snapshot_from_spheres

BOUNDS = Box([-50, -50, -10], [50, 50, 10])


def make_cycle(**cycle_kw) -> PlanningCycle:
    opts = ExplorationOptions(cycle=PlanningCycleOptions(**cycle_kw))
    return PlanningCycle(Explorer(opts, BOUNDS, vehicle_radius=0.8, seed=1), opts.cycle)


def corridor_map(frontier_x: float = 30.0) -> MapSnapshot:
    c, r = corridor(30.0, radius=3.0)
    return snapshot_from_spheres(c, r, frontiers=frontier_cluster([frontier_x + 4, 0, 0], 30, 2.0))


def test_goal_is_kept_and_its_path_replanned_from_the_new_position():
    cycle = make_cycle()
    snap = corridor_map()
    first = cycle.step(snap, np.array([0.0, 0, 0]), 0.0, now=0.0)
    assert first.status == CycleStatus.FOLLOW and first.new_goal
    second = cycle.step(snap, np.array([5.0, 0, 0]), 0.0, now=0.25)
    assert second.status == CycleStatus.FOLLOW and not second.new_goal
    np.testing.assert_allclose(second.viewpoint.position, first.viewpoint.position)
    np.testing.assert_allclose(second.path.waypoints[0], [5.0, 0, 0])


def test_reached_goal_is_blocked_and_reported():
    cycle = make_cycle()
    snap = corridor_map()
    goal = cycle.step(snap, np.zeros(3), 0.0, 0.0).viewpoint
    decision = cycle.step(snap, goal.position + [0.3, 0, 0], 0.0, 1.0)
    assert decision.reached is not None
    np.testing.assert_allclose(decision.reached.position, goal.position)
    assert len(cycle.explorer.blocked_viewpoints) == 1


def test_goal_timeout_blocks_the_goal():
    cycle = make_cycle(goal_timeout_base=5.0, goal_timeout_per_metre=0.0)
    snap = corridor_map()
    cycle.step(snap, np.zeros(3), 0.0, 0.0)
    cycle.step(snap, np.zeros(3), 0.0, 6.0)
    assert len(cycle.explorer.blocked_viewpoints) == 1


def test_done_only_after_consecutive_confirmations():
    cycle = make_cycle(done_confirmations=3)
    c, r = corridor(10.0, radius=3.0)
    snap = snapshot_from_spheres(c, r)  # no frontiers
    statuses = [cycle.step(snap, np.zeros(3), 0.0, t).status for t in range(3)]
    assert statuses == [CycleStatus.HOLD, CycleStatus.HOLD, CycleStatus.DONE]


def test_empty_map_moves_straight_ahead_to_start_mapping():
    cycle = make_cycle(bootstrap_distance=2.0)
    d = cycle.step(MapSnapshot.empty(), np.array([1.0, 2.0, 1.5]), np.pi / 2, 0.0)
    assert d.status == CycleStatus.FOLLOW and d.viewpoint is None
    np.testing.assert_allclose(d.path.waypoints[-1], [1.0, 4.0, 1.5], atol=1e-9)


def test_outside_free_space_rejoins_nearest_sphere_or_holds_when_too_far():
    cycle = make_cycle(rejoin_distance=3.0)
    c, r = corridor(10.0, radius=3.0)
    snap = snapshot_from_spheres(c, r, frontiers=frontier_cluster([14, 0, 0], 30, 2.0))
    near = cycle.step(snap, np.array([0.0, 4.0, 0.0]), 0.0, 0.0)  # 1.8 m outside the free ball
    assert near.status == CycleStatus.FOLLOW
    np.testing.assert_allclose(near.path.waypoints[-1], [0.0, 0.0, 0.0])
    far = cycle.step(snap, np.array([0.0, 20.0, 0.0]), 0.0, 0.25)
    assert far.status == CycleStatus.HOLD


def test_non_finite_pose_holds():
    d = make_cycle().step(corridor_map(), np.array([np.nan, 0, 0]), 0.0, 0.0)
    assert d.status == CycleStatus.HOLD and "finite" in d.reason


def test_viewpoints_too_close_to_the_vehicle_are_not_chosen():
    cycle = make_cycle()
    c, r = corridor(30.0, radius=3.0)
    snap = snapshot_from_spheres(c, r, frontiers=frontier_cluster([3, 0, 0], 40, 1.5))
    d = cycle.step(snap, np.zeros(3), 0.0, 0.0)
    assert d.viewpoint is not None
    assert np.linalg.norm(d.viewpoint.position) >= cycle.explorer.options.min_viewpoint_distance


def test_home_just_outside_free_space_is_reached_by_a_final_straight_segment():
    cycle = make_cycle(rejoin_distance=3.0)
    c, r = corridor(20.0, radius=3.0)
    snap = snapshot_from_spheres(c, r)
    home = np.array([-3.5, 0.0, 0.0])  # 1.3 m beyond the free ball of the first sphere
    path = cycle.explorer.plan_home(snap, np.array([18.0, 0, 0]), home)
    assert path is not None
    np.testing.assert_allclose(path.waypoints[-1], home)
    assert path.length == pytest.approx(float(np.linalg.norm(np.diff(path.waypoints, axis=0), axis=1).sum()))
    assert cycle.explorer.plan_home(snap, np.array([18.0, 0, 0]), np.array([-9.0, 0, 0])) is None  # too far out


def test_done_in_a_map_the_vehicle_cannot_traverse_first_flies_to_the_unreachable_part():
    """A young map in a narrow tunnel: the vehicle's sphere and the next one overlap, but neither do their
    free balls (radius minus the vehicle's) nor is their waist wide enough, so the graph reaches nothing
    from the vehicle; a sphere too small to plan with covers the line between them."""
    cycle = make_cycle(done_confirmations=2)
    snap = snapshot_from_spheres([[0.0, 0, 0], [3.2, 0, 0], [1.6, 0, 0]], [1.7, 1.7, 1.55])
    assert cycle.explorer.reconnect_target(snap, np.zeros(3)) is not None
    assert cycle.step(snap, np.zeros(3), 0.0, 0.0).status == CycleStatus.HOLD
    move = cycle.step(snap, np.zeros(3), 0.0, 0.25)
    assert move.status == CycleStatus.FOLLOW and move.viewpoint is None
    np.testing.assert_allclose(move.path.waypoints[-1], [3.2, 0, 0])
    on_the_way = cycle.step(snap, np.array([1.0, 0, 0]), 0.0, 0.5)  # kept until reached
    assert on_the_way.status == CycleStatus.FOLLOW
    np.testing.assert_allclose(on_the_way.path.waypoints, [[1.0, 0, 0], [3.2, 0, 0]])
    statuses = [cycle.step(snap, np.array([3.2, 0, 0]) if k % 2 else np.zeros(3), 0.0, 1.0 + k).status
                for k in range(40)]
    assert statuses[-1] == CycleStatus.DONE  # a bounded number of such moves, then exploration is done
    assert statuses.count(CycleStatus.DONE) >= 1


def test_no_straight_move_to_an_unreachable_part_that_leaves_the_spheres():
    cycle = make_cycle(done_confirmations=1)
    snap = snapshot_from_spheres([[0.0, 0, 0], [6.0, 0, 0]], [1.9, 1.9])  # 2.2 m of unknown between them
    assert cycle.explorer.reconnect_target(snap, np.zeros(3)) is not None
    assert cycle.step(snap, np.zeros(3), 0.0, 0.0).status == CycleStatus.DONE


def two_tunnels(gap: float) -> MapSnapshot:
    """Two sphere corridors along x whose free balls (radius 1.7) are ``gap`` apart between x = 10 and the next."""
    a_c, a_r = corridor(10.0, radius=2.5)
    b_c, b_r = corridor(10.0, radius=2.5)
    b_c = b_c + [10.0 + 3.4 + gap, 0.0, 0.0]
    return snapshot_from_spheres(np.vstack([a_c, b_c]), np.concatenate([a_r, b_r]))


def test_bridge_viewpoint_faces_the_narrowest_gap_from_inside_the_reachable_ball():
    explorer = make_cycle().explorer
    bridge = explorer.bridge_viewpoint(two_tunnels(2.6), np.zeros(3))
    assert bridge is not None
    np.testing.assert_allclose(bridge.viewpoint.position, [10.0 + 0.9 * 1.7, 0.0, 0.0], atol=1e-9)
    assert bridge.viewpoint.heading == pytest.approx(0.0)
    assert bridge.gap == pytest.approx(2.6)
    np.testing.assert_allclose(bridge.across, [16.0, 0.0, 0.0])
    assert explorer.bridge_viewpoint(two_tunnels(4.5), np.zeros(3)) is None  # wider than BRIDGE_GAP
    assert explorer.bridge_viewpoint(two_tunnels(2.6), np.array([10.0, 0, 0])) is None  # no room to approach it
    assert explorer.bridge_viewpoint(two_tunnels(2.6), np.zeros(3), tried=np.array([[16.0, 0, 0]])) is None


def test_done_with_a_gap_in_the_graph_flies_to_a_bridge_viewpoint_once_without_blocking_it():
    cycle = make_cycle(done_confirmations=1)
    snap = two_tunnels(2.6)
    first = cycle.step(snap, np.zeros(3), 0.0, 0.0)
    assert first.status == CycleStatus.FOLLOW and first.new_goal and first.viewpoint is not None
    assert "gap" in first.reason
    np.testing.assert_allclose(first.path.waypoints[-1], [11.53, 0.0, 0.0], atol=1e-9)
    at_bridge = cycle.step(snap, np.array([11.5, 0.0, 0.0]), 0.0, 10.0)
    assert at_bridge.reached is not None
    assert cycle.explorer.blocked_viewpoints == ()  # views across the gap stay available once it is mapped
    assert at_bridge.status == CycleStatus.DONE  # that gap was looked at; no other gap is narrow enough


def test_done_while_blocking_hides_the_viewpoints_on_some_frontiers_looks_again_a_bounded_number_of_times():
    """A tunnel's end seen from a viewpoint short of it: every viewpoint that sees the frontiers beyond
    lies within the blocking distance of the visited one."""
    cycle = make_cycle(done_confirmations=1)
    snap = corridor_map(frontier_x=27.0)  # free to x = 32.2, frontiers at x = 29 to 33, seen from x >= 19
    visited = Viewpoint(np.array([26.0, 0.0, 0.0]), 0.0)  # blocks x = 19 to 33, looked at in every direction
    for heading in np.linspace(-np.pi, np.pi, 16, endpoint=False):
        cycle.explorer.mark_reached(Viewpoint(visited.position, float(heading)))
    assert cycle.explorer.plan(snap, np.zeros(3), 0.0, 0.0).status == PlanStatus.DONE
    again = cycle.step(snap, np.zeros(3), 0.0, 0.0)
    assert again.status == CycleStatus.FOLLOW and again.new_goal and "one more look" in again.reason
    assert np.linalg.norm(again.viewpoint.position - visited.position) < cycle.explorer.options.blocking_distance
    statuses = []
    for k in range(30):  # reach each such goal: it blocks as usual, and the looks run out
        decision = cycle.step(snap, np.zeros(3) if cycle.goal is None else cycle.goal.position, 0.0, 1.0 + k)
        statuses.append(decision.status)
    assert statuses[-1] == CycleStatus.DONE
    assert cycle.reconnect_moves == RECONNECT_MOVES


def split_tunnel(frontiers: bool = True) -> MapSnapshot:
    """A tunnel whose spheres between x = 10 and x = 20 shrank below the planning radius after the vehicle
    flew through: two corridors whose free balls are 6.6 m apart, frontiers beyond the far one."""
    a_c, a_r = corridor(10.0, radius=2.5)
    gap_c, gap_r = corridor(8.0, radius=1.2)
    b_c, b_r = corridor(10.0, radius=2.5)
    f = frontier_cluster([32.0, 0, 0], 30, 0.8) if frontiers else None
    return snapshot_from_spheres(np.vstack([a_c, gap_c + [11.0, 0, 0], b_c + [20.0, 0, 0]]),
                                 np.concatenate([a_r, gap_r, b_r]), frontiers=f)


def fly_trail(cycle: PlanningCycle, *xs: float) -> None:
    for x0, x1 in zip(xs[:-1], xs[1:], strict=True):
        for x in np.linspace(x0, x1, int(abs(x1 - x0) * 4) + 1):
            cycle.trail.add(np.array([x, 0.0, 0.0]))


def test_done_with_a_split_graph_flies_back_along_the_flown_trail_into_the_part_with_frontiers():
    cycle = make_cycle(done_confirmations=1)
    snap = split_tunnel()
    assert cycle.explorer.bridge_viewpoint(snap, np.zeros(3)) is None  # too wide a gap to look across
    assert cycle.step(snap, np.zeros(3), 0.0, 0.0).status == CycleStatus.DONE  # no trail through it yet

    cycle = make_cycle(done_confirmations=1)
    fly_trail(cycle, 0.0, 30.0, 2.0)  # out through the tunnel and back, before its middle shrank
    back = cycle.step(snap, np.array([2.0, 0, 0]), 0.0, 0.0)
    assert back.status == CycleStatus.FOLLOW and back.viewpoint is None and "flown trail" in back.reason
    w = back.path.waypoints
    np.testing.assert_allclose(w[0], [2.0, 0, 0])
    assert 18.3 <= w[-1][0] < 18.3 + cycle.trail.spacing  # the first trail point in the far part's free balls
    inside_gap = w[(w[:, 0] > 11.7) & (w[:, 0] < 18.3)]
    assert len(inside_gap) >= 5  # through the gap the path is the trail itself, a point a metre
    np.testing.assert_allclose(inside_gap[:, 1:], 0.0, atol=1e-9)
    assert back.path.length == pytest.approx(float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum()))

    on_the_way = cycle.step(snap, np.array([14.0, 0.2, 0]), 0.0, 5.0)  # kept, from where the vehicle is
    assert on_the_way.status == CycleStatus.FOLLOW and "flown trail" in on_the_way.reason
    np.testing.assert_allclose(on_the_way.path.waypoints[0], [14.0, 0.2, 0])
    assert (on_the_way.path.waypoints[1:, 0] > 14.0 - 1e-9).all()  # what was flown already is dropped
    arrived = cycle.step(snap, w[-1], 0.0, 10.0)  # over: the frontiers are reachable from there
    assert arrived.status == CycleStatus.FOLLOW and arrived.new_goal
    assert arrived.viewpoint.position[0] > 20.0


def test_no_trail_back_into_a_part_without_frontiers_and_a_refused_path_drops_the_trail_being_flown():
    cycle = make_cycle(done_confirmations=1)
    fly_trail(cycle, 0.0, 30.0, 2.0)
    assert cycle.step(split_tunnel(frontiers=False), np.array([2.0, 0, 0]), 0.0, 0.0).status == CycleStatus.DONE

    cycle = make_cycle(done_confirmations=1)
    fly_trail(cycle, 0.0, 30.0, 2.0)
    snap = split_tunnel()
    assert "flown trail" in cycle.step(snap, np.array([2.0, 0, 0]), 0.0, 0.0).reason
    cycle.abandon_goal(block=False)  # a collision stop on the way: flown on from where the vehicle stopped
    on = cycle.step(snap, np.array([6.0, 0, 0]), 0.0, 1.0)
    assert on.status == CycleStatus.FOLLOW and "back along" in on.reason and "looks done" not in on.reason
    np.testing.assert_allclose(on.path.waypoints[0], [6.0, 0, 0])
    cycle.abandon_goal(block=True)  # a refused path: live points in its first metres
    again = cycle.step(snap, np.array([6.0, 0, 0]), 0.0, 2.0)
    assert again.status == CycleStatus.FOLLOW and "looks done" in again.reason  # planned anew: a second move
    assert cycle.moves["trail"] == 2
    for k in range(TRAIL_MOVES):  # each refused: the moves run out, then exploration is done
        cycle.abandon_goal(block=True)
        last = cycle.step(snap, np.array([6.0, 0, 0]), 0.0, 3.0 + k)
    assert last.status == CycleStatus.DONE and cycle.moves["trail"] == TRAIL_MOVES
    assert cycle.reconnect_moves == 0  # the other moves keep their own budget


def test_a_bridge_across_a_narrow_gap_comes_before_the_trail():
    a_c, a_r = corridor(10.0, radius=2.5)
    b_c, b_r = corridor(10.0, radius=2.5)
    snap = snapshot_from_spheres(np.vstack([a_c, b_c + [16.0, 0, 0]]), np.concatenate([a_r, b_r]),
                                 frontiers=frontier_cluster([28.0, 0, 0], 30, 0.8))  # free balls 2.6 m apart
    cycle = make_cycle(done_confirmations=1)
    fly_trail(cycle, 0.0, 26.0, 2.0)
    first = cycle.step(snap, np.array([2.0, 0, 0]), 0.0, 0.0)
    assert "gap" in first.reason and cycle.moves == {"straight": 0, "bridge": 1, "look": 0, "trail": 0}


def test_planning_cycle_records_the_flown_trail():
    cycle = make_cycle()
    snap = corridor_map()
    for k, x in enumerate(np.arange(0.0, 4.01, 0.5)):
        cycle.step(snap, np.array([x, 0.0, 0.0]), 0.0, 0.25 * k)
    np.testing.assert_allclose(cycle.trail.points[:, 0], [0, 1, 2, 3, 4])
