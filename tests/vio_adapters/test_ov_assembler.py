import logging

import numpy as np
import pytest
from conftest import T_IMU_CAM

from monospheres_daemon.geometry import RigidTransform
from monospheres_daemon.vio import TrackingStatus
from monospheres_daemon.wire import DropCounter
from vio_adapters.openvins_assembler import (
    CLOUD_TYPE,
    ODOMETRY_TYPE,
    CdrError,
    OpenVinsFrameAssembler,
    deserialize_cdr,
)
from vio_adapters.openvins_messages import cloud_message, odometry_message, to_cdr
from vio_adapters.options import OpenVinsOptions

SLAM, MSCKF = "ov_msckf/points_slam", "ov_msckf/points_msckf"
RNG = np.random.default_rng(5)


def imu_pose(t):
    return RigidTransform.from_yaw(0.2 * t, [t, 0.5 * t, 1.0])


def make(calibration, **overrides):
    drops = DropCounter(logging.getLogger("test.assembler"), log_interval=0.0)
    return OpenVinsFrameAssembler(OpenVinsOptions(**overrides), calibration, drops), drops


def odom(t, **kw):
    return deserialize_cdr(to_cdr(odometry_message(t, imu_pose(t), **kw)), ODOMETRY_TYPE)


def cloud(t, xyz, **kw):
    return deserialize_cdr(to_cdr(cloud_message(t, xyz, **kw)), CLOUD_TYPE)


def points(n=30):
    return RNG.uniform(-5, 5, (n, 3)) + [8.0, 0.0, 0.0]


def test_cloud_with_its_odometry_becomes_a_frame(calibration):
    asm, drops = make(calibration)
    xyz = points()
    assert asm.feed_odometry(odom(10.0), now=0.0) is not None
    asm.feed_cloud(SLAM, cloud(10.0, np.vstack([xyz, np.zeros((1, 3))])), now=0.01)  # + OpenVINS's origin point
    assert asm.poll(0.01) == []  # waits for the MSCKF cloud of the same stamp
    asm.feed_cloud(MSCKF, cloud(10.0, xyz[:5] + 0.5), now=0.02)
    (frame,) = asm.poll(0.02)
    assert frame.stamp == pytest.approx(10.0)
    expected_cam = imu_pose(10.0) @ RigidTransform.from_matrix(T_IMU_CAM)
    np.testing.assert_allclose(frame.T_world_cam.matrix(), expected_cam.matrix(), atol=1e-9)
    assert frame.camera == calibration.camera
    assert len(frame) == 35 and len(np.unique(frame.ids)) == 35
    np.testing.assert_allclose(frame.positions[:30], xyz, atol=1e-5)
    np.testing.assert_allclose(frame.quality[:30], np.linalg.norm(xyz - expected_cam.translation, axis=1), atol=1e-5)
    assert drops.total() == 0


def test_cloud_between_odometry_samples_waits_for_the_later_one_and_interpolates(calibration):
    asm, drops = make(calibration, cloud_topics=(SLAM,))
    asm.feed_odometry(odom(10.0), now=0.0)
    asm.feed_cloud(SLAM, cloud(10.05, points()), now=0.06)
    assert asm.poll(0.07) == []
    asm.feed_odometry(odom(10.1), now=0.11)
    (frame,) = asm.poll(0.11)
    T_world_imu = RigidTransform.from_matrix(frame.T_world_cam.matrix() @ np.linalg.inv(T_IMU_CAM))
    np.testing.assert_allclose(T_world_imu.translation, [10.05, 5.025, 1.0], atol=1e-6)
    np.testing.assert_allclose(T_world_imu.yaw(), 2.01, atol=1e-6)
    assert drops.total() == 0


def test_ids_are_stable_across_clouds(calibration):
    asm, _ = make(calibration, cloud_topics=(SLAM,))
    xyz = points()
    ids = []
    for k in range(3):
        asm.feed_odometry(odom(10.0 + k * 0.1), now=k * 0.1)
        asm.feed_cloud(SLAM, cloud(10.0 + k * 0.1, xyz + 0.001 * k), now=k * 0.1)
        (frame,) = asm.poll(k * 0.1)
        ids.append(frame.ids)
    np.testing.assert_array_equal(ids[0], ids[2])


def test_variance_and_id_fields_are_used_when_present(calibration):
    asm, _ = make(calibration, cloud_topics=(SLAM,))
    xyz = points(4)
    extra = {"id": np.array([5, 6, 7, 8], dtype="<u4"), "covariance": np.array([0.01, 0.04, 0.09, 0.16], "<f4")}
    asm.feed_odometry(odom(10.0), now=0.0)
    asm.feed_cloud(SLAM, cloud(10.0, xyz, extra=extra), now=0.0)
    (frame,) = asm.poll(0.0)
    np.testing.assert_array_equal(frame.ids, [5, 6, 7, 8])
    np.testing.assert_allclose(frame.quality, [0.1, 0.2, 0.3, 0.4], atol=1e-6)


def test_odometry_is_the_body_pose_with_world_velocity(calibration):
    asm, _ = make(calibration, body_imu_rpy=(0.0, 0.0, np.pi / 2))  # IMU x axis points left in the body
    out = asm.feed_odometry(odom(10.0, velocity_imu=(1.0, 0.0, 0.0), angular_velocity_imu=(0.0, 0.0, 0.3)), now=0.0)
    np.testing.assert_allclose(out.velocity, imu_pose(10.0).rotation @ [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(out.angular_velocity, [0.0, 0.0, 0.3], atol=1e-12)
    np.testing.assert_allclose(out.T_world_body.yaw(), 2.0 - np.pi / 2, atol=1e-9)
    assert out.pose_covariance[0, 0] == pytest.approx(1e-4)


def test_tracking_status_initialising_ok_lost_and_recovery(calibration):
    asm, drops = make(calibration, lost_timeout=1.0)
    assert asm.status(0.0).status is TrackingStatus.INITIALISING
    asm.feed_odometry(odom(10.0), now=0.0)
    assert asm.status(0.5).status is TrackingStatus.OK
    assert asm.status(0.5).stamp == pytest.approx(10.5)
    asm.poll(1.6)
    lost = asm.status(1.6)
    assert lost.status is TrackingStatus.LOST and "no odometry" in lost.message
    assert asm.feed_odometry(odom(3.0), now=2.0) is not None  # OpenVINS restarted with an earlier clock
    assert asm.status(2.0).status is TrackingStatus.OK
    assert drops.total() == 0


BAD_ODOMETRY = [
    (lambda: odom(10.2, frame_id="map"), "unknown_frame"),
    (lambda: odom(10.2, child_frame_id="cam0"), "unknown_frame"),
    (lambda: odom(10.2, quaternion=(0.0, 0.0, 0.0, 0.0)), "bad_rotation"),
    (lambda: odom(10.2, velocity_imu=(np.nan, 0.0, 0.0)), "non_finite"),
    (lambda: odom(10.2, quaternion=(np.inf, 0.0, 0.0, 1.0)), "non_finite"),
    (lambda: odom(9.0), "stamp_backwards"),
    (lambda: odom(10.0), "duplicate_stamp"),
    (lambda: odom(500.0), "future_stamp"),
    (lambda: cloud(10.2, points()), "wrong_type"),
]


@pytest.mark.parametrize(("build", "reason"), BAD_ODOMETRY, ids=[r for _, r in BAD_ODOMETRY])
def test_bad_odometry_is_counted_and_dropped(calibration, build, reason):
    asm, drops = make(calibration)
    asm.feed_odometry(odom(10.0), now=0.0)
    assert asm.feed_odometry(build(), now=0.1) is None
    assert drops.counts == {("ov_msckf/odomimu", reason): 1}
    assert asm.odometry.newest.stamp == 10.0


def nan_cloud():
    xyz = points(10)
    xyz[3, 0] = np.nan
    return cloud(10.0, xyz)


BAD_CLOUDS = [
    (lambda: cloud(10.0, points(), frame_id="imu"), "unknown_frame"),
    (lambda: cloud(10.0, np.zeros((0, 3))), "empty_cloud"),
    (lambda: cloud(10.0, np.zeros((1, 3))), "empty_cloud"),  # only the origin point
    (lambda: cloud(10.0, points(60)), "too_many_points"),
    (lambda: cloud(900.0, points()), "future_stamp"),
    (lambda: cloud(9.0, points()), "odometry_too_old"),
    (lambda: cloud(10.5, points()), "no_odometry"),
    (lambda: odom(10.0), "wrong_type"),
]


@pytest.mark.parametrize(("build", "reason"), BAD_CLOUDS, ids=[r for _, r in BAD_CLOUDS])
def test_bad_clouds_are_counted_and_dropped(calibration, build, reason):
    asm, drops = make(calibration, cloud_topics=(SLAM,), max_points=50)
    asm.feed_odometry(odom(10.0), now=0.0)
    asm.feed_cloud(SLAM, build(), now=0.0)
    assert asm.poll(1.0) == []
    assert [r for (_, r) in drops.counts] == [reason]


def test_odometry_gap_around_a_cloud_drops_it(calibration):
    asm, drops = make(calibration, cloud_topics=(SLAM,), max_odometry_gap=0.2)
    asm.feed_odometry(odom(10.0), now=0.0)
    asm.feed_cloud(SLAM, cloud(10.3, points()), now=0.3)
    asm.feed_odometry(odom(10.6), now=0.6)
    assert asm.poll(0.6) == []
    assert drops.counts == {(SLAM, "odometry_gap"): 1}


def test_nan_points_are_dropped_and_the_rest_kept(calibration):
    asm, drops = make(calibration, cloud_topics=(SLAM,))
    asm.feed_odometry(odom(10.0), now=0.0)
    asm.feed_cloud(SLAM, nan_cloud(), now=0.0)
    (frame,) = asm.poll(0.0)
    assert len(frame) == 9 and np.isfinite(frame.positions).all()
    assert drops.counts == {(SLAM, "non_finite"): 1}


def test_unknown_topic_and_duplicate_cloud_are_dropped(calibration):
    asm, drops = make(calibration)
    asm.feed_cloud("ov_msckf/other", cloud(10.0, points()), now=0.0)
    asm.feed_cloud(SLAM, cloud(10.0, points()), now=0.0)
    asm.feed_cloud(SLAM, cloud(10.0, points()), now=0.0)
    assert drops.counts == {("ov_msckf/other", "unknown_topic"): 1, (SLAM, "duplicate_stamp"): 1}


def test_cdr_of_the_wrong_type_or_truncated_is_a_cdr_error():
    raw_cloud = to_cdr(cloud_message(1.0, points()))
    with pytest.raises(CdrError, match="nav_msgs/msg/Odometry"):
        deserialize_cdr(raw_cloud, ODOMETRY_TYPE)
    with pytest.raises(CdrError):
        deserialize_cdr(raw_cloud[:-7], CLOUD_TYPE)
    with pytest.raises(CdrError):
        deserialize_cdr(b"", ODOMETRY_TYPE)


def test_merged_frame_lists_clouds_in_configured_topic_order(calibration):
    asm, _ = make(calibration)
    xyz = points(6)
    asm.feed_odometry(odom(10.0), now=0.0)
    asm.feed_cloud(MSCKF, cloud(10.0, xyz[:2] + 1.0), now=0.0)
    asm.feed_cloud(SLAM, cloud(10.0, xyz), now=0.0)
    (frame,) = asm.poll(0.0)
    np.testing.assert_allclose(frame.positions, np.vstack([xyz, xyz[:2] + 1.0]), atol=1e-5)
