import numpy as np

from monospheres_daemon.control.collision_check import check_trajectory
from monospheres_daemon.control.exploration_pilot import ExplorationPilot, PilotState
from monospheres_daemon.control.options import ControlOptions
from monospheres_daemon.geometry import Box

OPTS = ControlOptions()
STRAIGHT = np.array([[0.0, 0, 2], [20.0, 0, 2]])


def flying_pilot(bounds=None) -> tuple[ExplorationPilot, float]:
    pilot = ExplorationPilot(OPTS, bounds)
    pilot.reset(np.array([0.0, 0, 2]), np.zeros(3), 0.0)
    assert pilot.follow(STRAIGHT, None, planned_at=0.0)
    t = 0.0
    for _ in range(150):  # 3 s: cruising along x
        t += 0.02
        pilot.step(t)
    return pilot, t


def test_live_point_ahead_stops_and_brakes_before_it():
    pilot, t = flying_pilot()
    x0 = pilot.tracker.setpoint.position[0]
    obstacle = np.array([[x0 + 4.0, 0.0, 2.0]])
    verdict = pilot.check(obstacle, t)
    assert verdict.stopped and verdict.collision.hit and "live point" in verdict.reason
    assert pilot.state == PilotState.STOPPED
    for _ in range(300):
        t += 0.02
        sp = pilot.step(t)
    assert np.linalg.norm(sp.velocity) < 0.05
    assert np.linalg.norm(sp.position - obstacle[0]) > OPTS.safety_distance


def test_points_off_the_path_do_not_stop():
    pilot, t = flying_pilot()
    verdict = pilot.check(np.array([[5.0, 8.0, 2.0], [np.nan, 0, 0]]), t)
    assert not verdict.stopped and pilot.state == PilotState.FOLLOWING


def test_after_a_stop_only_a_newer_clear_path_is_accepted():
    pilot, t = flying_pilot()
    x0 = pilot.tracker.setpoint.position[0]
    blocked = np.array([[x0 + 3.0, 0.0, 2.0]])
    pilot.check(blocked, t)
    assert not pilot.follow(STRAIGHT, None, planned_at=t - 1.0)  # planned before the stop
    assert not pilot.follow(STRAIGHT, None, planned_at=t + 0.5)  # still through the live point
    detour = np.array([[x0, 0, 2], [x0, 5, 2], [x0 + 6, 5, 2]])
    assert pilot.follow(detour, None, planned_at=t + 0.5)
    assert pilot.state == PilotState.FOLLOWING
    assert pilot.refused_paths == 2


def test_geofence_breach_stops():
    pilot, t = flying_pilot(bounds=Box([-5, -5, 0], [8, 5, 5]))
    verdict = pilot.check(np.zeros((0, 3)), t)
    assert verdict.stopped and verdict.geofence.breach and "exploration box" in verdict.reason


def test_a_stop_that_overshot_the_fence_does_not_keep_the_vehicle_there():
    bounds = Box([-5, -5, 0], [8, 5, 5])  # fence at x = 7
    pilot, t = flying_pilot(bounds)
    assert pilot.check(np.zeros((0, 3)), t).stopped
    for _ in range(300):
        t += 0.02
        pilot.step(t)
    pilot.reset(np.array([7.3, 0.0, 2.0]), np.zeros(3), 0.0)  # braking carried it 0.3 m past the fence
    back = np.array([[7.3, 0.0, 2.0], [2.0, 0.0, 2.0]])
    assert pilot.follow(back, None, planned_at=t + 0.1)
    for _ in range(10):
        t += 0.02
        pilot.step(t)
        assert not pilot.check(np.zeros((0, 3)), t).stopped
    onwards = np.array([[pilot.tracker.setpoint.position[0], 0.0, 2.0], [12.0, 0.0, 2.0]])
    assert pilot.follow(onwards, None, planned_at=t + 0.1)
    for _ in range(50):
        t += 0.02
        pilot.step(t)
    verdict = pilot.check(np.zeros((0, 3)), t)
    assert verdict.stopped and verdict.geofence.breach


def test_preview_follows_the_path_ahead():
    pilot, _ = flying_pilot()
    pts = pilot.tracker.preview(3.0, 0.1)
    assert pts.shape == (31, 3)
    assert (np.diff(pts[:, 0]) >= -1e-9).all() and pts[-1, 0] > pts[0, 0] + 3.0
    np.testing.assert_allclose(pts[:, 1:], [[0.0, 2.0]] * 31, atol=1e-6)


def test_home_paths_are_not_stopped_by_the_geofence():
    pilot = ExplorationPilot(OPTS, Box([-5, -5, 0], [8, 5, 5]))
    pilot.reset(np.array([0.0, 0, 2]), np.zeros(3), 0.0)
    assert pilot.follow(STRAIGHT, None, planned_at=0.0, require_clear=False, fenced=False)
    assert not pilot.check(np.zeros((0, 3)), 0.1).stopped  # leaves the box at x = 7, but it is the way home


def _turned_at_cruise(angle: float = 0.6) -> tuple[ExplorationPilot, float, np.ndarray]:
    """A pilot at cruise speed along +x that has just been given a path turning ``angle`` (rad) left."""
    pilot, t = flying_pilot()
    p0 = pilot.tracker.setpoint.position.copy()
    assert pilot.tracker.setpoint.velocity[0] > 1.5
    turn = np.array([p0, p0 + 10.0 * np.array([np.cos(angle), np.sin(angle), 0.0])])
    assert pilot.follow(turn, None, planned_at=t)
    pilot.step(t + 0.02)
    return pilot, t + 0.02, p0


def test_a_point_in_the_way_of_the_momentum_stops_even_if_the_new_path_turns_away_from_it():
    """After a replan that turns the path at cruise speed the reference overshoots for metres before it
    follows the new path: a live point there must stop the vehicle, though the path ahead misses it."""
    pilot, t, p0 = _turned_at_cruise()
    point = (p0 + np.array([3.5, 0.0, 0.0]))[None]
    path_ahead = pilot.tracker.preview(OPTS.safety_horizon, OPTS.prediction_step)
    assert not check_trajectory(path_ahead, point, OPTS.safety_distance, OPTS.prediction_step).hit
    coasting = pilot.tracker.motion_preview(OPTS.safety_horizon, OPTS.prediction_step)
    assert coasting[10, 0] > p0[0] + 1.5  # a second later it is still well along +x
    verdict = pilot.check(point, t)
    assert verdict.stopped and verdict.collision.hit and pilot.state == PilotState.STOPPED


def test_the_momentum_stops_the_vehicle_only_where_braking_keeps_it_farther():
    pilot, t, p0 = _turned_at_cruise()
    o = OPTS
    path_ahead = pilot.tracker.preview(o.safety_horizon, o.prediction_step)
    coasting = pilot.tracker.motion_preview(o.safety_horizon, o.prediction_step)
    stopping = pilot.tracker.motion_preview(o.safety_horizon, o.prediction_step, braking=True)
    # beside the first metre, which braking and coasting both fly: a stop would not help
    beside = (p0 + np.array([1.0, -1.3, 0.0]))[None]
    # on the coasting line beyond where a brake ends (~1.45 m on): a stop keeps the vehicle away from it
    beyond = (p0 + np.array([2.5, -0.6, 0.0]))[None]
    for point in (beside, beyond):
        assert not check_trajectory(path_ahead, point, o.safety_distance, o.prediction_step).hit
        assert check_trajectory(coasting, point, o.safety_distance, o.prediction_step).hit
    near = check_trajectory(stopping, beside, o.safety_distance, o.prediction_step)
    assert near.hit and near.closest_distance < check_trajectory(coasting, beside, o.safety_distance,
                                                                 o.prediction_step).closest_distance + 0.1
    assert not pilot.check(beside, t).stopped and pilot.state == PilotState.FOLLOWING
    assert pilot.check(beyond, t).stopped and pilot.state == PilotState.STOPPED


def test_a_stop_in_a_turn_brakes_within_the_braking_distance():
    """Each axis brakes on its own: a lateral acceleration left over from the turn must not stretch the stop."""
    pilot, t, p0 = _turned_at_cruise()
    v0 = float(np.linalg.norm(pilot.tracker.setpoint.velocity))
    a, j = OPTS.max_acceleration, OPTS.max_jerk
    pilot.tracker.brake(t)
    for _ in range(200):
        t += 0.02
        sp = pilot.step(t)
    assert np.linalg.norm(sp.velocity) < 0.05
    assert np.linalg.norm(sp.position - p0) <= v0**2 / (2 * a) + v0 * a / (2 * j) + 0.2


def test_motion_preview_holds_still_without_a_trajectory_and_ends_at_the_carrot():
    pilot = ExplorationPilot(OPTS, None)
    pilot.reset(np.array([1.0, 2.0, 3.0]), np.zeros(3), 0.0)
    np.testing.assert_allclose(pilot.tracker.motion_preview(1.0, 0.1), [[1.0, 2.0, 3.0]] * 11)
    cruising, _ = flying_pilot()
    ahead = cruising.tracker.motion_preview(3.0, 0.1)
    assert abs((ahead[-1, 0] - ahead[0, 0]) - OPTS.carrot_lookahead) < 0.15
    np.testing.assert_allclose(ahead[:, 1:], [[0.0, 2.0]] * 31, atol=1e-6)


def test_a_stop_in_the_middle_of_a_turn_does_not_drift_sideways():
    """Braking along +x while the reference still accelerates sideways (a turn, 1 m/s^2 along +y): the
    lateral acceleration is undone quickly instead of at the 1 % lateral share of a straight stop."""
    pilot = ExplorationPilot(OPTS, None)
    pilot.tracker.reset(np.array([0.0, 0.0, 2.0]), np.array([1.9, 0.0, 0.0]), 0.0, np.array([0.0, 1.0, 0.0]))
    t = 0.0
    pilot.tracker.brake(t)
    for _ in range(300):
        t += 0.02
        end = pilot.step(t)
    assert np.linalg.norm(end.velocity) < 0.05
    assert abs(end.position[1]) < 0.4  # 0.61 m at the 1 % share
    a, j = OPTS.max_acceleration, OPTS.max_jerk
    assert end.position[0] < 1.9**2 / (2 * a) + 1.9 * a / (2 * j) + 0.2
