import numpy as np
from scipy.spatial.transform import Rotation

from monospheres_daemon.geometry import RigidTransform
from monospheres_daemon.vio import Odometry
from vio_adapters.odometry_buffer import Lookup, OdometryBuffer


def sample(t, yaw, x):
    return Odometry(t, RigidTransform.from_yaw(yaw, [x, 0.0, 1.0]))


def test_pose_between_samples_is_slerped_and_lerped():
    buf = OdometryBuffer(history=2.0, max_gap=0.2, stamp_tolerance=1e-3)
    buf.add(sample(1.0, 0.0, 0.0))
    buf.add(sample(1.1, 0.4, 1.0))
    out = buf.pose_at(1.025)
    assert out.status is Lookup.FOUND
    np.testing.assert_allclose(out.pose.yaw(), 0.1, atol=1e-9)
    np.testing.assert_allclose(out.pose.translation, [0.25, 0.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(Rotation.from_matrix(out.pose.rotation).magnitude(), 0.1, atol=1e-9)


def test_exact_sample_within_tolerance_and_the_other_outcomes():
    buf = OdometryBuffer(history=1.0, max_gap=0.2, stamp_tolerance=1e-3)
    assert buf.pose_at(1.0).status is Lookup.WAIT
    for t, yaw in ((1.0, 0.0), (1.1, 0.1), (1.6, 0.2)):
        buf.add(sample(t, yaw, t))
    np.testing.assert_allclose(buf.pose_at(1.1004).pose.yaw(), 0.1)
    assert buf.pose_at(1.7).status is Lookup.WAIT
    assert buf.pose_at(1.3).status is Lookup.GAP
    assert buf.pose_at(0.5).status is Lookup.TOO_OLD
    buf.add(sample(2.3, 0.3, 2.3))  # history of 1 s drops the samples before 1.3 s
    assert len(buf) == 2
    assert buf.pose_at(1.05).status is Lookup.TOO_OLD
