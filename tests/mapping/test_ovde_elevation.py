import dataclasses

import numpy as np

from monospheres_daemon.geometry import CameraModel
from monospheres_daemon.mapping.options import OvdeOptions
from monospheres_daemon.mapping.ovde import VirtualDepth
from tests.mapping.mapping_frames import camera_pose

FISHEYE = CameraModel("equidistant", 752, 480, 227.4, 227.4, 376.0, 240.0)


def accepted_elevations(min_elevation: float) -> np.ndarray:
    """Elevations (rad, world frame) of the virtual points accepted after a sideways translation."""
    ovde = VirtualDepth(dataclasses.replace(OvdeOptions(), min_elevation=min_elevation), gamma=2.0)
    for y in np.linspace(0.0, 4.0, 12):  # translate sideways: parallax for far virtual points
        ovde.observe(camera_pose([0.0, y, 5.0]))
    pose = camera_pose([0.0, 4.0, 5.0])
    x_cam = ovde.virtual_points(pose, FISHEYE, np.zeros((0, 3)), None)
    rays = pose.apply(x_cam) - pose.translation
    return np.arcsin(rays[:, 2] / np.linalg.norm(rays, axis=1))


def test_virtual_points_below_the_horizon_are_not_used():
    assert len(accepted_elevations(-1.5)) > 0 and (accepted_elevations(-1.5) < -0.05).any()
    level_only = accepted_elevations(0.0)
    assert len(level_only) > 0
    assert (level_only >= -1e-9).all()
