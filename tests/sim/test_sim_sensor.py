import numpy as np

from monospheres_daemon.geometry import RigidTransform
from monospheres_daemon.sim.dynamics import MulticopterState
from monospheres_daemon.sim.options import CameraOptions, SensorOptions, camera_model
from monospheres_daemon.sim.sensor import SparseVioSensor, camera_mount
from monospheres_daemon.sim.world import world_from_spec

CAMERA = camera_model(CameraOptions())
MOUNT = camera_mount()


def _world(primitives: list[dict], hi_z: float = 10.0):
    return world_from_spec(
        {
            "name": "t",
            "bounds": {"lo": [-30.0, -30.0, 0.0], "hi": [30.0, 30.0, hi_z]},
            "start": {"position": [0.0, 0.0, 2.0], "yaw": 0.0},
            "primitives": primitives,
        },
        "test",
    )


def _walls(near_texture: float = 1.0, far_texture: float = 1.0, far_height: float = 9.0):
    return _world(
        [
            {"type": "box", "base": [6.0, 0.0, 0.0], "size": [0.5, 40.0, 2.0], "texture": near_texture},
            {"type": "box", "base": [20.0, 0.0, 0.0], "size": [0.5, 40.0, far_height], "texture": far_texture},
        ]
    )


def _cam(position, yaw: float = 0.0) -> RigidTransform:
    return RigidTransform.from_yaw(yaw, np.asarray(position, dtype=float)) @ MOUNT


def _strafe(sensor: SparseVioSensor, seconds: float = 4.0, speed: float = 1.0, z: float = 4.0, rate: float = 20.0):
    frames = []
    for k in range(int(seconds * rate)):
        t = k / rate
        frames.append(sensor.observe(_cam([0.0, -2.0 + speed * t, z]), t))
    return frames


def test_textureless_world_gives_no_points():
    sensor = SparseVioSensor(_walls(0.0, 0.0), CAMERA, SensorOptions(), seed=0)
    assert len(sensor.landmarks) == 0
    assert all(len(f) == 0 for f in _strafe(sensor))


def test_landmarks_only_on_textured_faces():
    w = _walls(0.0, 1.0)
    sensor = SparseVioSensor(w, CAMERA, SensorOptions(), seed=0)
    assert len(sensor.landmarks) > 100
    assert (np.abs(sensor.landmarks[:, 0] - 20.0) < 0.26).all()  # all on the far, textured wall


def test_occluded_points_are_not_reported():
    def fly(z: float) -> np.ndarray:
        sensor = SparseVioSensor(_walls(0.0, 1.0, far_height=2.0), CAMERA, SensorOptions(), seed=0)
        frames = _strafe(sensor, z=z)
        return np.concatenate([f.positions for f in frames])

    assert len(fly(1.0)) == 0  # the textureless near wall hides the far one completely
    seen = fly(2.5)
    assert len(seen) > 100
    # Over the near wall's top (2 m at x = 5.75) the line of sight from 2.5 m reaches x = 19.75 above 0.78 m.
    assert seen[:, 2].min() > 0.6 and seen[:, 2].min() < 1.2


def test_no_depth_before_parallax_and_pure_rotation_gives_none():
    sensor = SparseVioSensor(_walls(), CAMERA, SensorOptions(), seed=0)
    still = [sensor.observe(_cam([0.0, 0.0, 4.0]), k / 20) for k in range(40)]
    assert all(len(f) == 0 for f in still)
    turning = [sensor.observe(_cam([0.0, 0.0, 4.0], yaw=0.4 * np.sin(k / 10)), 2.0 + k / 20) for k in range(60)]
    assert all(len(f) == 0 for f in turning)
    moving = _strafe(SparseVioSensor(_walls(), CAMERA, SensorOptions(), seed=0))
    counts = [len(f) for f in moving]
    assert counts[0] == 0 and max(counts) > 50


def test_depth_error_grows_with_distance():
    frames = _strafe(SparseVioSensor(_walls(), CAMERA, SensorOptions(), seed=2), seconds=6.0)
    f = frames[-1]
    on_near_wall = f.positions[:, 0] < 13.0
    err = np.where(on_near_wall, np.abs(f.positions[:, 0] - 5.75), np.abs(f.positions[:, 0] - 19.75))
    dist = np.linalg.norm(f.positions - f.T_world_cam.translation, axis=1)
    close, far = dist < 10.0, dist > 18.0
    assert close.sum() > 5 and far.sum() > 20
    assert err[far].mean() > 3.0 * err[close].mean()
    assert np.median(f.quality[far]) > 3.0 * np.median(f.quality[close])


def test_estimates_refine_as_parallax_grows():
    frames = _strafe(SparseVioSensor(_walls(), CAMERA, SensorOptions(), seed=1), seconds=6.0)
    history: dict[int, list[float]] = {}
    for f in frames:
        for i, q in zip(f.ids.tolist(), f.quality.tolist(), strict=True):
            history.setdefault(i, []).append(q)
    long_tracks = [q for q in history.values() if len(q) > 10]
    assert long_tracks
    for q in long_tracks:
        assert q[-1] < q[0]


def test_same_seed_same_frames_and_cap():
    opts = SensorOptions(max_tracked=40)
    a = _strafe(SparseVioSensor(_walls(), CAMERA, opts, seed=5))
    b = _strafe(SparseVioSensor(_walls(), CAMERA, opts, seed=5))
    c = _strafe(SparseVioSensor(_walls(), CAMERA, opts, seed=6))
    for fa, fb in zip(a, b, strict=True):
        np.testing.assert_array_equal(fa.ids, fb.ids)
        np.testing.assert_array_equal(fa.positions, fb.positions)
    assert max(len(f) for f in a) <= 40
    assert not np.array_equal(a[-1].positions, c[-1].positions)


def test_tracking_loss_empties_frames_and_restarts_tracks():
    opts = SensorOptions(tracking_loss_rate=1.0, tracking_loss_duration=0.3)
    sensor = SparseVioSensor(_walls(), CAMERA, opts, seed=0)
    frames = _strafe(sensor, seconds=8.0)
    assert sensor.frames_lost >= 1
    assert any(len(f) == 0 for f in frames[20:])
    assert max(len(f) for f in frames) > 0


def test_drift_applies_to_odometry_and_frames_alike():
    opts = SensorOptions(drift_position=0.2, drift_yaw=0.02)
    sensor = SparseVioSensor(_walls(), CAMERA, opts, seed=0)
    frames = _strafe(sensor, seconds=3.0)
    last = frames[-1]
    true_body = RigidTransform.from_yaw(0.0, last.T_world_cam.translation)
    state = MulticopterState(last.stamp, np.array([0.0, 0.95, 4.0]), np.zeros(3), np.zeros(3), 0.0, 0.0,
                             np.eye(3), False)
    odo = sensor.odometry(state)
    drift = sensor.drift()
    assert np.linalg.norm(drift.translation) > 0.0
    np.testing.assert_allclose(odo.T_world_body.translation, drift.apply(state.position))
    cam_from_odo = odo.T_world_body @ MOUNT
    expected_cam = drift @ _cam(state.position)
    np.testing.assert_allclose(cam_from_odo.matrix(), expected_cam.matrix(), atol=1e-12)
    assert true_body.is_finite()


def _visible_reference(sensor: SparseVioSensor, T_world_cam: RigidTransform) -> np.ndarray:
    """The tracked-set rule by brute force: every landmark in range, ahead, in the image and unoccluded,
    longest-tracked first (then the stable priority) in each image grid cell, the cells taken in turns
    (turns are dealt before the occlusion test), at most ``max_tracked``."""
    o = sensor.options
    cam = T_world_cam.translation
    near = np.flatnonzero(np.linalg.norm(sensor.landmarks - cam, axis=1) <= o.max_range)
    pts_cam = T_world_cam.inverse().apply(sensor.landmarks[near])
    dist = np.linalg.norm(pts_cam, axis=1)
    ok = (dist >= o.min_range) & (pts_cam[:, 2] > dist * np.cos(sensor.camera.max_incidence))
    ok &= sensor.camera.in_fov(pts_cam, o.image_margin)
    cand = near[ok]
    start = sensor._track_start[cand]
    cand = cand[np.lexsort((sensor._priority[cand], np.where(np.isnan(start), np.inf, start)))]
    uv, _ = sensor.camera.project(T_world_cam.inverse().apply(sensor.landmarks[cand]))
    g = o.feature_grid
    cell = [min(int(v * g / sensor.camera.height), g - 1) * g + min(int(u * g / sensor.camera.width), g - 1)
            for u, v in uv]
    turns: dict[int, int] = {}
    rank = []
    for c in cell:
        rank.append(turns.get(c, 0))
        turns[c] = rank[-1] + 1
    cand = cand[np.lexsort((np.arange(len(cand)), rank))]
    cand = cand[~sensor.world.occluded(cam, sensor.landmarks[cand], o.occlusion_tolerance)]
    return cand[: o.max_tracked]


def test_tracked_set_matches_the_brute_force_rule_while_flying_past_occluders():
    # A textured low wall in front of a textured far wall: most landmarks in view are hidden, so the
    # sensor needs several ray casts per frame; few max_tracked make the cap bind too.
    world = _walls(1.0, 1.0)
    for max_tracked in (15, 250):
        sensor = SparseVioSensor(world, CAMERA, SensorOptions(max_tracked=max_tracked), seed=3)
        for k in range(60):
            pose = _cam([0.0, -6.0 + 0.25 * k, 1.0 + 0.05 * k], yaw=0.3 * np.sin(k / 9))
            expected = _visible_reference(sensor, pose)
            frame = sensor.observe(pose, k / 20)
            tracked = sensor._track_id[sensor._track_id >= 0]
            np.testing.assert_array_equal(np.sort(sensor._track_id[expected]), np.sort(tracked))
            assert len(expected) <= max_tracked
            assert len(frame) <= len(expected)


def test_a_near_surface_gets_tracks_while_a_dense_far_wall_fills_the_view():
    """The image grid gives a near surface its share of the tracks, which a uniform draw over landmarks
    (mostly on the far, dense wall) does not."""
    w = _world(
        [
            {"type": "box", "base": [3.0, 6.0, 0.0], "size": [0.3, 10.0, 10.0], "texture": 1.0},
            {"type": "box", "base": [20.0, 0.0, 0.0], "size": [0.5, 60.0, 10.0], "texture": 4.0},
        ]
    )

    def near_tracks(grid: int) -> int:
        sensor = SparseVioSensor(w, CAMERA, SensorOptions(max_tracked=100, feature_grid=grid), seed=1)
        tracked = sensor._visible(_cam([0.0, 0.0, 4.0]))
        assert len(tracked) == 100
        return int((sensor.landmarks[tracked, 0] < 5.0).sum())

    with_grid, without = near_tracks(5), near_tracks(1)
    assert with_grid >= 15
    assert with_grid >= 4 * max(without, 1)


def test_openvins_style_reports_slam_points_every_frame_and_the_rest_once_per_period():
    every = _strafe(SparseVioSensor(_walls(), CAMERA, SensorOptions(), seed=3), seconds=6.0)
    opts = SensorOptions(slam_points=10, msckf_period=0.5)
    frames = _strafe(SparseVioSensor(_walls(), CAMERA, opts, seed=3), seconds=6.0)
    late = range(40, len(frames))
    for k in late:  # a subset of what the every-frame sensor reports, at the same estimates
        ids, pos = every[k].ids, every[k].positions
        sub = np.isin(ids, frames[k].ids)
        assert sub.sum() == len(frames[k])
        np.testing.assert_array_equal(pos[sub], frames[k].positions)
    assert np.mean([len(frames[k]) for k in late]) < 0.5 * np.mean([len(every[k]) for k in late])
    seen: dict[int, list[int]] = {}
    for k in late:
        for i in frames[k].ids.tolist():
            seen.setdefault(i, []).append(k)
    steady = {i: ks for i, ks in seen.items() if all(i in every[k].ids for k in range(ks[0], ks[-1] + 1))}
    every_frame = [i for i, ks in steady.items() if len(ks) == ks[-1] - ks[0] + 1 and len(ks) > 20]
    assert 1 <= len(every_frame) <= 10 + 2  # the SLAM points (a few more as tracks hand over)
    gaps = np.concatenate([np.diff(ks) for i, ks in steady.items() if i not in every_frame])
    assert len(gaps) and gaps.min() == 10  # 0.5 s at 20 frames per second


def test_point_hold_keeps_each_reported_landmark_in_the_frames_for_the_hold():
    opts = SensorOptions(slam_points=10, msckf_period=0.5)
    bare = _strafe(SparseVioSensor(_walls(), CAMERA, opts, seed=3), seconds=6.0)
    held = _strafe(SparseVioSensor(_walls(), CAMERA, SensorOptions(slam_points=10, msckf_period=0.5, point_hold=0.475),
                                   seed=3), seconds=6.0)
    for k in range(40, len(held)):
        recent = set()
        for j in range(k - 9, k + 1):  # the reports of the last 0.475 s (frames at 20 per second)
            recent |= set(bare[j].ids.tolist())
        assert set(held[k].ids.tolist()) == recent
        np.testing.assert_array_equal(held[k].ids[: len(bare[k])], bare[k].ids)
        assert held[k].held.tolist() == [False] * len(bare[k]) + [True] * (len(held[k]) - len(bare[k]))
    assert np.mean([len(f) for f in held[40:]]) > 2 * np.mean([len(f) for f in bare[40:]])
