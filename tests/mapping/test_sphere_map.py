"""Behaviour of the sphere map on synthetic frames: free space, DBOF, OVDE, frontiers, persistence, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
from mapping_frames import camera_pose, frame, ground, visible, wall

from monospheres_daemon.geometry import RigidTransform
from monospheres_daemon.mapping.options import MappingOptions, OvdeOptions
from monospheres_daemon.mapping.report import UpdateCounts
from monospheres_daemon.mapping.sphere_map import SphereMap
from monospheres_daemon.mapping.sphere_passage import passable
from monospheres_daemon.vio import VioFrame

NO_OVDE = MappingOptions(ovde=OvdeOptions(enabled=False))


def _inside_any_sphere(points: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    if len(centres) == 0:
        return np.zeros(len(points), dtype=bool)
    d = np.linalg.norm(points[:, None, :] - centres[None, :, :], axis=2)
    return (d < radii[None, :]).any(axis=1)


def test_spheres_fill_the_space_before_a_wall_and_never_cross_it() -> None:
    m = SphereMap(NO_OVDE)
    w = wall(10.0, spacing=1.0)
    for k in range(10):
        report = m.update(frame(w, camera_pose((0.0, 0.0, 2.0)), stamp=0.1 * k))
        assert not report.skipped
    s = m.snapshot()
    assert len(s.sphere_radii) >= 5
    assert (s.sphere_centers[:, 0] + s.sphere_radii <= 10.0 + 1e-6).all()
    assert (s.sphere_radii >= NO_OVDE.r_min).all() and (s.sphere_radii <= NO_OVDE.r_max).all()
    assert s.sphere_centers[:, 0].max() > 5.0
    probe = np.array([[5.0, 0.0, 2.0], [3.0, 1.0, 2.0]])
    assert _inside_any_sphere(probe, s.sphere_centers, s.sphere_radii).all()
    # graph: exactly the pairs the vehicle can pass between, a subset of the intersecting ones
    c, r = s.sphere_centers, s.sphere_radii
    d = np.linalg.norm(c[:, None] - c[None, :], axis=2)
    i, j = np.nonzero(np.triu(d < r[:, None] + r[None, :], k=1))
    ok = passable(d[i, j], r[i], r[j], NO_OVDE.vehicle_radius)
    assert {tuple(e) for e in s.edges.tolist()} == set(zip(i[ok].tolist(), j[ok].tolist(), strict=True))
    assert s.version == 10


def _wall_run(depth_shrink: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = SphereMap(dataclasses.replace(NO_OVDE, depth_shrink=depth_shrink))
    for k in range(10):
        m.update(frame(wall(10.0, spacing=1.0), camera_pose((0.0, 0.0, 2.0)), stamp=0.1 * k))
    s = m.snapshot()
    return s.sphere_centers, s.sphere_radii, s.obstacle_points


def test_depth_shrink_ends_free_space_short_of_the_surface_and_leaves_the_points_on_it() -> None:
    # P_f is scaled about the camera (x = 0): the wall at x = 10 m bounds it at x = 9 m.
    c, r, points = _wall_run(0.1)
    assert len(r) >= 5
    assert (c[:, 0] + r <= 9.0 + 1e-6).all()
    assert np.allclose(points[:, 0], 10.0)
    c0, r0, _ = _wall_run(0.0)
    assert (c0[:, 0] + r0).max() > 9.3


def _pole(x: float = 6.0) -> np.ndarray:
    """A thin pole: one column of texture points, spaced wider than xi."""
    z = np.arange(0.2, 4.0, 0.4)
    return np.stack([np.full(len(z), x), np.zeros(len(z)), z], axis=1)


def _near(points: np.ndarray, targets: np.ndarray, tol: float = 0.2) -> np.ndarray:
    return (np.linalg.norm(points[:, None] - targets[None], axis=2) < tol).any(axis=1)


def _pole_scenario(options: MappingOptions) -> tuple[int, int, int]:
    m = SphereMap(options)
    w, pole = wall(14.0, spacing=1.0), _pole()
    for k in range(3):  # seen from 3 m
        m.update(frame(np.vstack([w, pole]), camera_pose((3.0, 0.0, 2.0)), stamp=k))
    seen = int(_near(m.snapshot().obstacle_points, pole).sum())
    m.update(frame(w, camera_pose((-3.0, 0.0, 2.0)), stamp=3))  # from 9 m the pole is not detected
    after_far = int(_near(m.snapshot().obstacle_points, pole).sum())
    m.update(frame(w, camera_pose((2.8, 0.0, 2.0)), stamp=4))  # from 3.2 m < alpha * 3 m: sees through
    after_close = int(_near(m.snapshot().obstacle_points, pole).sum())
    return seen, after_far, after_close


def test_dbof_keeps_a_thin_pole_missed_from_afar_and_deletes_it_seen_through_from_close() -> None:
    seen, after_far, after_close = _pole_scenario(NO_OVDE)
    assert seen >= 8
    assert after_far == seen
    assert after_close == 0


def test_without_dbof_the_missed_pole_is_deleted_at_once() -> None:
    seen, after_far, _ = _pole_scenario(dataclasses.replace(NO_OVDE, dbof_enabled=False))
    assert seen >= 8
    assert after_far == 0


def test_far_points_are_replaced_by_the_same_surface_seen_from_closer() -> None:
    m = SphereMap(NO_OVDE)
    w = wall(15.0, y_half=3.0, z_lo=0.5, z_hi=3.5, spacing=1.0)
    far_pose, close_pose = camera_pose((0.0, 0.0, 2.0)), camera_pose((11.0, 0.0, 2.0))
    shift = np.array([-0.1, 0.0, 0.0])  # far estimates sit 10 cm in front of the wall, within xi
    m.update(frame(w + shift, far_pose, stamp=0, cull=False))
    s = m.snapshot()
    assert len(s.obstacle_points) == len(w)
    assert (s.obstacle_distances > 12.0).all()
    m.update(frame(w, close_pose, stamp=1, cull=False))
    s = m.snapshot()
    assert len(s.obstacle_points) == len(w)
    assert (s.obstacle_distances < 6.0).all()
    m.update(frame(w + shift, far_pose, stamp=2, cull=False))  # a far view does not add next to better points
    s2 = m.snapshot()
    assert len(s2.obstacle_points) == len(w)
    np.testing.assert_array_equal(np.sort(s2.obstacle_distances), np.sort(s.obstacle_distances))



def _panel_run(held_part: str) -> tuple[int, int, UpdateCounts]:
    """A far wall seen past a sparse panel; ``held_part`` ("hidden", "visible" or "none") of the far wall
    comes as held points, the rest as measured ones.

    Returns the probes behind the panel inside a sphere, the hidden points in the map, and the counts.
    """
    m = SphereMap(NO_OVDE)
    eye = np.array([0.0, 0.0, 2.0])
    panel = wall(5.0, y_half=2.0, z_lo=0.0, z_hi=4.0, spacing=1.5)
    f = frame(np.vstack([panel, wall(14.0, spacing=1.0)]), camera_pose(eye))
    on_panel = eye + (f.positions - eye) * (5.0 / np.maximum(f.positions[:, :1] - eye[0], 1e-9))
    behind_panel = (np.abs(on_panel[:, 1]) < 2.0) & (on_panel[:, 2] > 0.0) & (on_panel[:, 2] < 4.0)
    far = f.positions[:, 0] > 13.0
    hidden = far & behind_panel
    held = {"hidden": hidden, "visible": far & ~behind_panel, "none": None}[held_part]
    f = dataclasses.replace(f, held=held)
    for k in range(5):
        report = m.update(dataclasses.replace(f, stamp=0.1 * k))
    s = m.snapshot()
    behind = np.stack(np.meshgrid(np.arange(5.5, 13.5, 0.5), np.arange(-1.5, 1.6, 0.5), np.arange(0.5, 3.6, 0.5)), -1)
    in_sphere = _inside_any_sphere(behind.reshape(-1, 3), s.sphere_centers, s.sphere_radii)
    mapped = _near(f.positions[hidden], s.obstacle_points, tol=0.05)
    return int(in_sphere.sum()), int(mapped.sum()), report.counts


def test_held_points_hidden_behind_a_surface_are_obstacles_but_open_no_free_space_through_it() -> None:
    opened, mapped, counts = _panel_run("hidden")
    # all but a few next to the panel's edge, where a measured triangle joins the panel to the far wall
    assert counts.held_points > 50 and counts.held_hidden >= 0.9 * counts.held_points
    assert mapped == counts.held_points  # every hidden point is in the map as an obstacle point
    assert opened == 0
    opened_measured, _, counts_measured = _panel_run("none")
    assert counts_measured.held_points == 0 and opened_measured > 20  # as lines of sight they open the panel


def test_held_points_in_sight_span_the_depth_mesh_like_measured_ones() -> None:
    _, _, counts = _panel_run("visible")
    _, _, measured = _panel_run("none")
    # a few far points beside the panel's edge lie behind such a joining triangle and count as hidden
    assert counts.held_points > 50 and counts.held_hidden <= 0.05 * counts.held_points
    assert counts.mesh_points == measured.mesh_points - counts.held_hidden


def _field_run(options: MappingOptions, poses: list[RigidTransform]) -> tuple[np.ndarray, int]:
    m = SphereMap(options)
    g = ground(-40, 60, 60, spacing=1.0)
    used = 0
    for k, pose in enumerate(poses):
        r = m.update(frame(g, pose, stamp=0.1 * k))
        used += r.counts.virtual_points_used
    s = m.snapshot()
    return s.sphere_centers[:, 2], used


def test_ovde_adds_free_space_above_an_open_field_when_translating() -> None:
    poses = [camera_pose((0.0, 0.4 * k, 2.0)) for k in range(20)]
    heights, used = _field_run(MappingOptions(), poses)
    assert used > 0
    assert (heights > 4.0).any()
    heights_off, used_off = _field_run(NO_OVDE, poses)
    assert used_off == 0
    assert not (heights_off > 2.5).any()


def test_a_mapped_wall_no_longer_tracked_still_vetoes_virtual_depth_towards_it() -> None:
    g = ground(-5, 40, 30, spacing=1.5)  # with the wall, fewer than max_points_per_frame
    w = wall(10.0, y_half=20.0, z_lo=0.0, z_hi=12.0, spacing=1.0)
    poses = [camera_pose((0.0, 0.4 * k, 2.0)) for k in range(20)]

    def later_virtual_points(saw_the_wall: bool) -> int:
        m = SphereMap(MappingOptions())
        used = 0
        for k, pose in enumerate(poses):
            points = np.vstack([g, w]) if saw_the_wall and k < 4 else g  # the wall is tracked only at first
            r = m.update(frame(points, pose, stamp=0.1 * k))
            used += r.counts.virtual_points_used if k >= 4 else 0
        return used

    assert later_virtual_points(saw_the_wall=False) > 0
    assert later_virtual_points(saw_the_wall=True) < later_virtual_points(saw_the_wall=False)


def test_ovde_adds_nothing_under_pure_rotation() -> None:
    poses = [camera_pose((0.0, 0.0, 2.0), yaw=0.3 * k) for k in range(25)]
    heights, used = _field_run(MappingOptions(), poses)
    assert used == 0
    assert not (heights > 2.5).any()


def test_frontiers_appear_at_the_edge_of_the_visible_volume_and_vanish_once_covered() -> None:
    m = SphereMap(NO_OVDE)
    w = wall(12.0, y_half=40.0, spacing=1.0)
    left = wall(0.0, y_half=40.0, spacing=1.0)  # second wall behind, seen when turning around
    scene = np.vstack([w, left[:, [0, 1, 2]] + [-12.0, 0.0, 0.0]])
    m.update(frame(scene, camera_pose((0.0, 0.0, 2.0)), stamp=0))
    s0 = m.snapshot()
    assert len(s0.frontiers) > 0
    assert not _inside_any_sphere(s0.frontiers, s0.sphere_centers, s0.sphere_radii).any()
    gap = np.min(np.linalg.norm(s0.frontiers[:, None] - s0.sphere_centers[None], axis=2) - s0.sphere_radii, axis=1)
    o = NO_OVDE
    assert (gap >= o.frontier_band_min * o.r_min - 1e-9).all() and (gap <= o.frontier_band_max * o.r_min + 1e-9).all()
    for k, yaw in enumerate(np.linspace(-1.2, 1.2, 13)):
        m.update(frame(scene, camera_pose((0.0, 0.0, 2.0), yaw=float(yaw)), stamp=1 + k))
    s = m.snapshot()
    covered = _inside_any_sphere(s0.frontiers, s.sphere_centers, s.sphere_radii)
    assert covered.any()
    assert not _near(s.frontiers, s0.frontiers[covered], tol=1e-9).any()
    assert not _inside_any_sphere(s.frontiers, s.sphere_centers, s.sphere_radii).any()
    if len(s.frontiers) > 1:
        d = np.linalg.norm(s.frontiers[:, None] - s.frontiers[None], axis=2)
        assert d[np.triu_indices(len(d), 1)].min() >= o.frontier_resolution


def test_save_then_load_gives_the_same_map_and_the_same_next_update(tmp_path) -> None:
    opts = MappingOptions()
    m = SphereMap(opts, seed=5)
    w = wall(10.0, spacing=1.0)
    for k in range(6):
        m.update(frame(w, camera_pose((0.0, 0.3 * k, 2.0)), stamp=k))
    path = tmp_path / "map.npz"
    m.save(path)
    assert [p.name for p in tmp_path.iterdir()] == ["map.npz"]
    loaded = SphereMap.load(path, opts)
    for a, b in ((m.snapshot(), loaded.snapshot()),):
        for f in dataclasses.fields(a):
            np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name))
    nxt = frame(w, camera_pose((0.0, 2.0, 2.0)), stamp=7)
    reports = [m.update(nxt), loaded.update(nxt)]
    a, b = m.snapshot(), loaded.snapshot()
    for f in dataclasses.fields(a):
        np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name))
    assert len(a.edges) > 0
    assert [r.edges for r in reports] == [len(a.edges), len(b.edges)]  # the kept edge count matches the graph


# --- bad input ---------------------------------------------------------------------------------------

POSE = camera_pose((0.0, 0.0, 2.0))


def _raw(points: np.ndarray, quality: float | np.ndarray = 0.1, pose: RigidTransform = POSE) -> VioFrame:
    return frame(points, pose, cull=False, quality=quality)


def _good_points(n: int = 50) -> np.ndarray:
    w = wall(10.0, spacing=1.0)
    return w[visible(w, POSE)][:n]


def test_nonfinite_points_are_dropped_and_the_rest_used() -> None:
    pts = _good_points()
    bad = pts.copy()
    bad[:5, 0] = np.nan
    bad[5:8, 2] = np.inf
    q = np.full(len(pts), 0.1)
    q[10] = np.nan
    r = SphereMap(NO_OVDE).update(_raw(bad, q))
    assert r.counts.dropped_nonfinite == 9
    assert r.counts.mesh_points == len(pts) - 9


def test_points_behind_the_camera_unstable_and_far_points_are_dropped() -> None:
    pts = _good_points()
    behind = np.array([[-5.0, 0.0, 2.0], [-1.0, 1.0, 2.0]])
    far = np.array([[30.0, 0.0, 2.0]])
    q = np.r_[np.full(len(pts), 0.1), [0.1, 0.1], [0.1]]
    q[:4] = 5.0
    r = SphereMap(NO_OVDE).update(_raw(np.vstack([pts, behind, far]), q))
    c = r.counts
    assert (c.dropped_behind_camera, c.dropped_unstable, c.dropped_too_far) == (2, 4, 1)
    assert c.mesh_points == len(pts) - 4


def test_too_few_collinear_or_duplicate_points_do_not_raise() -> None:
    m = SphereMap(NO_OVDE)
    r = m.update(_raw(np.array([[10.0, 0.0, 2.0], [10.0, 1.0, 2.0]])))
    assert not r.skipped and r.counts.mesh_points == 0 and r.spheres == 0
    line = np.array([[10.0, y, 2.0] for y in np.linspace(-2, 2, 9)])
    r = m.update(_raw(line))
    assert r.counts.degenerate_triangulation == 1
    r = m.update(_raw(np.repeat([[10.0, 0.5, 2.5]], 6, axis=0)))
    assert r.counts.degenerate_triangulation == 1
    r = m.update(_raw(np.zeros((0, 3))))
    assert r.counts.input_points == 0 and not r.skipped
    assert m.version == 4


def test_frames_over_the_point_limit_are_truncated_to_the_best_points() -> None:
    opts = dataclasses.replace(NO_OVDE, max_points_per_frame=20)
    pts = _good_points(50)
    q = np.linspace(0.01, 1.0, 50)
    r = SphereMap(opts).update(_raw(pts, q))
    assert r.counts.truncated == 30
    assert r.counts.mesh_points == 20


def test_a_frame_with_a_nonfinite_pose_is_skipped_and_changes_nothing() -> None:
    m = SphereMap(NO_OVDE)
    m.update(_raw(_good_points()))
    before = m.snapshot()
    bad_pose = RigidTransform(POSE.rotation, np.array([np.nan, 0.0, 0.0]))
    r = m.update(_raw(_good_points(), pose=bad_pose))
    assert r.skipped
    after = m.snapshot()
    assert after.version == before.version
    np.testing.assert_array_equal(after.sphere_radii, before.sphere_radii)
    r = m.update(_raw(_good_points(), pose=RigidTransform(np.eye(3) * 2.0, POSE.translation)))
    assert r.skipped
