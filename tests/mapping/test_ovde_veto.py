"""OVDE's veto: no virtual point where an obstacle point is known in that direction, tracked now or mapped."""

import numpy as np

from monospheres_daemon.mapping.options import OvdeOptions
from monospheres_daemon.mapping.ovde import VirtualDepth, _nearest_beside
from tests.mapping.mapping_frames import camera_pose
from tests.mapping.test_ovde_elevation import FISHEYE


def _ovde_after_a_sideways_pass() -> VirtualDepth:
    ovde = VirtualDepth(OvdeOptions(), gamma=2.0)
    for y in np.linspace(0.0, 4.0, 12):  # parallax for the far virtual points
        ovde.observe(camera_pose([0.0, y, 5.0]))
    return ovde


def _directions(points: np.ndarray) -> set[tuple[float, ...]]:
    return {tuple(np.round(p / np.linalg.norm(p), 6)) for p in points}


def test_a_mapped_obstacle_point_vetoes_the_virtual_point_in_its_direction_like_a_tracked_one():
    ovde = _ovde_after_a_sideways_pass()
    pose = camera_pose([0.0, 4.0, 5.0])
    free = ovde.virtual_points(pose, FISHEYE, np.zeros((0, 3)), None)
    assert len(free) > 4
    blocker = free[0] * (5.0 / np.linalg.norm(free[0]))  # a surface 5 m away along the first ray
    by_map = ovde.virtual_points(pose, FISHEYE, np.zeros((0, 3)), None, mapped_cam=blocker[None])
    by_track = ovde.virtual_points(pose, FISHEYE, blocker[None], None)
    assert _directions(by_map) == _directions(free) - _directions(free[:1])
    assert _directions(by_track) == _directions(by_map)
    # a mapped point off every ray by more than the cone angle vetoes nothing
    aside = np.array([0.0, -4.9, 1.0])  # far above the image's central grid
    assert len(ovde.virtual_points(pose, FISHEYE, np.zeros((0, 3)), None, mapped_cam=aside[None])) == len(free)


def test_a_known_point_beside_a_ray_stops_its_virtual_depth_at_that_point():
    ovde = _ovde_after_a_sideways_pass()
    pose = camera_pose([0.0, 4.0, 5.0])
    free = ovde.virtual_points(pose, FISHEYE, np.zeros((0, 3)), None)
    assert np.allclose(np.linalg.norm(free, axis=1), OvdeOptions().distance)
    ray = free[0] / np.linalg.norm(free[0])
    side = np.cross(ray, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    angle = 0.2  # outside the veto cone (0.15 rad), 1.19 m from the ray: within the depth cap's 1.5 m
    beside = 6.0 * (np.cos(angle) * ray + np.sin(angle) * side)
    capped = ovde.virtual_points(pose, FISHEYE, np.zeros((0, 3)), None, mapped_cam=beside[None])
    on_ray = capped[np.isclose(capped @ ray / np.linalg.norm(capped, axis=1), 1.0)]
    assert len(on_ray) == 1
    assert abs(np.linalg.norm(on_ray[0]) - 6.0 * np.cos(angle)) < 1e-9  # its depth along the ray
    assert len(capped) == len(free)  # nothing vetoed; the other rays keep their full depth
    others = capped[~np.isclose(capped @ ray / np.linalg.norm(capped, axis=1), 1.0)]
    assert np.allclose(np.linalg.norm(others, axis=1), OvdeOptions().distance)


def test_the_depth_cap_equals_the_brute_force_rule_on_random_points_and_on_the_cap_boundary():
    rng = np.random.default_rng(4)
    cap = OvdeOptions().depth_cap_distance
    for _ in range(30):
        rays = rng.normal(size=(60, 3))
        rays[:, 2] = np.abs(rays[:, 2]) + 0.3
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        known = rng.normal(size=(int(rng.integers(0, 400)), 3)) * rng.uniform(1.0, 12.0)
        if len(known) > 5:  # points exactly cap metres beside a ray
            k = rng.integers(0, len(rays), 5)
            side = np.cross(rays[k], [0.0, 0.0, 1.0])
            known[:5] = 5.0 * rays[k] + cap * side / np.linalg.norm(side, axis=1, keepdims=True)
        along = rays @ known.T
        beside = np.linalg.norm(known[None, :, :] - along[:, :, None] * rays[:, None, :], axis=2)
        expected = np.where((along > 0.0) & (beside <= cap), along, np.inf).min(axis=1, initial=np.inf)
        np.testing.assert_array_equal(_nearest_beside(rays, known, cap), expected)
