import dataclasses
import logging

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore

from monospheres_daemon.geometry import RigidTransform
from monospheres_daemon.vio import Odometry, TrackingStatus, VioFrame
from monospheres_daemon.wire import DropCounter, VioStatus
from vio_adapters.openvins_assembler import CLOUD_TYPE, ODOMETRY_TYPE, ros2_typestore
from vio_adapters.openvins_bag import BagError, bag_outputs, frames_from_bag
from vio_adapters.openvins_messages import cloud_message, odometry_message

XYZ = np.random.default_rng(2).uniform(-3, 3, (25, 3)) + [6.0, 0.0, 0.0]
N = 8


def recording(bad_cloud_at: int | None = None):
    """(topic, msgtype, record time s, ROS 2 message) as OpenVINS publishes them, at 10 Hz."""
    for i in range(N):
        t = 100.0 + 0.1 * i
        pose = RigidTransform.from_yaw(0.05 * i, [0.1 * i, 0.0, 1.0])
        yield "/ov_msckf/odomimu", ODOMETRY_TYPE, t + 0.002, odometry_message(t, pose)
        xyz = XYZ + 0.001 * i
        if i == bad_cloud_at:
            xyz = np.full_like(XYZ, np.nan)
        yield "/ov_msckf/points_slam", CLOUD_TYPE, t + 0.003, cloud_message(t, np.vstack([xyz, [[0, 0, 0]]]))
        yield "/ov_msckf/points_msckf", CLOUD_TYPE, t + 0.004, cloud_message(t, XYZ[:4] + 1.0)


def write_ros2(path, storage, messages):
    ts = ros2_typestore()
    with Ros2Writer(path, version=9, storage_plugin=storage) as w:
        conns = {}
        for topic, msgtype, t, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
            w.write(conns[topic], int(t * 1e9), bytes(ts.serialize_cdr(msg, msgtype)))


def to_ros1(msg, ts1):
    """The same message built from ROS 1 types (ROS 1 headers carry a seq)."""
    if not dataclasses.is_dataclass(msg):
        return [to_ros1(m, ts1) for m in msg] if isinstance(msg, list) else msg
    cls = ts1.types[msg.__msgtype__]
    fields = dataclasses.fields(cls)
    values = {f.name: to_ros1(getattr(msg, f.name), ts1) if hasattr(msg, f.name) else 0 for f in fields}
    return cls(**values)


def write_ros1(path, messages):
    ts1 = get_typestore(Stores.ROS1_NOETIC)
    with Ros1Writer(path) as w:
        conns = {}
        for topic, msgtype, t, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=ts1)
            w.write(conns[topic], int(t * 1e9), bytes(ts1.serialize_ros1(to_ros1(msg, ts1), msgtype)))


@pytest.fixture(params=["ros2-sqlite3", "ros2-mcap", "ros1"])
def bag(request, tmp_path):
    if request.param == "ros1":
        path = tmp_path / "ov.bag"
        write_ros1(path, recording())
    else:
        path = tmp_path / "ov_ros2"
        storage = StoragePlugin.SQLITE3 if request.param.endswith("sqlite3") else StoragePlugin.MCAP
        write_ros2(path, storage, recording())
    return path


def test_bags_of_every_format_give_the_same_frames(bag, calibration):
    out = list(frames_from_bag(bag, calibration))
    odometry = [o for o in out if isinstance(o, Odometry)]
    frames = [f for f in out if isinstance(f, VioFrame)]
    assert len(odometry) == N and len(frames) == N
    assert [f.stamp for f in frames] == pytest.approx([100.0 + 0.1 * i for i in range(N)])
    for f in frames:
        assert len(f) == 29  # 25 SLAM points without the origin point + 4 MSCKF points
        np.testing.assert_allclose(f.positions[:25], XYZ + 0.001 * round((f.stamp - 100.0) / 0.1), atol=1e-5)
    np.testing.assert_array_equal(frames[0].ids[:25], frames[-1].ids[:25])


def test_bag_outputs_report_status_and_count_bad_clouds(tmp_path, calibration):
    path = tmp_path / "bad"
    write_ros2(path, StoragePlugin.SQLITE3, recording(bad_cloud_at=3))
    drops = DropCounter(logging.getLogger("test.bag"))
    out = list(bag_outputs(path, calibration, drops=drops))
    statuses = [item for _, item in out if isinstance(item, VioStatus)]
    assert [s.status for s in statuses] == [TrackingStatus.OK]
    frames = [item for _, item in out if isinstance(item, VioFrame)]
    assert len(frames) == N
    # at the NaN stamp (cloud 3) only the MSCKF points survive, and the SLAM points of the frame before are
    # held in (vio.openvins.point_hold): the same ids and positions, after the frame's own points
    bad, before = frames[3], frames[2]
    assert len(bad) == 29 and not np.isin(before.ids[:25], bad.ids[:4]).any()
    np.testing.assert_array_equal(bad.ids[4:], before.ids[:25])
    np.testing.assert_array_equal(bad.positions[4:], before.positions[:25])
    assert bad.held.tolist() == [False] * 4 + [True] * 25 and not before.held.any()
    assert drops.counts == {("ov_msckf/points_slam", "non_finite"): 1}
    times = [t for t, _ in out]
    assert times == sorted(times)


def test_bag_without_odometry_or_with_wrong_types_is_refused(tmp_path, calibration):
    path = tmp_path / "noodom"
    write_ros2(path, StoragePlugin.SQLITE3, [m for m in recording() if m[1] == CLOUD_TYPE])
    with pytest.raises(BagError, match="no nav_msgs/msg/Odometry"):
        list(frames_from_bag(path, calibration))
    wrong = tmp_path / "wrong"
    swapped = [("/ov_msckf/odomimu" if t == "/ov_msckf/points_slam" else "/x", mt, s, m) for t, mt, s, m in recording()]
    write_ros2(wrong, StoragePlugin.SQLITE3, [m for m in swapped if m[0] != "/x"])
    drops = DropCounter(logging.getLogger("test.bag"))
    with pytest.raises(BagError):
        list(frames_from_bag(wrong, calibration, drops=drops))
    assert drops.counts == {("ov_msckf/odomimu", "wrong_type"): 1}


def test_unreadable_bag_is_refused(tmp_path, calibration):
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag")
    with pytest.raises(BagError, match="cannot read"):
        list(frames_from_bag(junk, calibration))
