import dataclasses

import numpy as np

from monospheres_daemon.mapping.options import OvdeOptions
from monospheres_daemon.mapping.ovde import VirtualDepth
from tests.mapping.mapping_frames import FISHEYE, camera_pose, visible

ROOF_Z = 1.0  # a sparsely textured roof 4 m below the camera


def virtual_points_through_the_roof(cone_angle: float, density: float = 0.3) -> tuple[int, int]:
    """(virtual points accepted, of them below the roof plane) after flying level over a roof textured
    with ``density`` features/m^2, every feature in view tracked."""
    rng = np.random.default_rng(3)
    area = 60.0 * 60.0
    xy = rng.uniform([-10.0, -30.0], [50.0, 30.0], size=(rng.poisson(density * area), 2))
    roof = np.column_stack([xy, np.full(len(xy), ROOF_Z)])
    ovde = VirtualDepth(dataclasses.replace(OvdeOptions(), obstacle_cone_angle=cone_angle), gamma=2.0)
    for x in np.linspace(0.0, 4.0, 12):  # forward flight: parallax for the virtual points
        ovde.observe(camera_pose([x, 0.0, 5.0]))
    pose = camera_pose([4.0, 0.0, 5.0])
    tracked = roof[visible(roof, pose, FISHEYE)]
    x_cam = ovde.virtual_points(pose, FISHEYE, pose.inverse().apply(tracked), None)
    below = pose.apply(x_cam)[:, 2] < ROOF_Z
    return len(x_cam), int(below.sum())


def test_the_default_cone_keeps_virtual_depth_out_of_a_sparsely_textured_roof():
    narrow_total, narrow_below = virtual_points_through_the_roof(0.15)
    assert narrow_below > 0  # a 0.15 rad cone lets virtual depth pass between the roof's features
    total, below = virtual_points_through_the_roof(OvdeOptions().obstacle_cone_angle)
    assert below == 0
    assert total > 0  # the rays above the roof keep their virtual depth
