import numpy as np

from monospheres_daemon.geometry import CameraModel, RigidTransform
from monospheres_daemon.vio import Odometry, TrackingStatus, VioFrame
from monospheres_daemon.vio_inbox import VioInbox

CAM = CameraModel("pinhole", 100, 100, 50.0, 50.0, 50.0, 50.0)


def frame(stamp: float) -> VioFrame:
    return VioFrame(stamp, RigidTransform(), CAM, np.arange(3), np.ones((3, 3)), np.ones(3))


def test_newest_frame_wins_and_superseded_are_counted():
    box = VioInbox()
    assert box.offer_frame(frame(1.0), now=10.0)
    assert box.offer_frame(frame(1.1), now=10.1)
    assert box.take_frame().stamp == 1.1
    assert box.take_frame() is None
    assert box.dropped["frame_superseded"] == 1


def test_out_of_order_and_repeated_stamps_dropped():
    box = VioInbox()
    box.offer_frame(frame(2.0), 0.0)
    assert not box.offer_frame(frame(2.0), 0.1)
    assert not box.offer_frame(frame(1.5), 0.2)
    assert box.dropped["frame_out_of_order"] == 2
    assert box.take_frame().stamp == 2.0


def test_clock_jump_dropped_then_accepted_as_restart():
    box = VioInbox(max_stamp_jump_s=5.0)
    box.offer_odometry(Odometry(100.0, RigidTransform()), 0.0)
    assert not box.offer_odometry(Odometry(0.1, RigidTransform()), 0.1)  # VIO restarted its clock
    assert box.offer_odometry(Odometry(0.2, RigidTransform()), 0.2)
    assert box.dropped["odometry_out_of_order"] == 1
    assert box.dropped["odometry_clock_reset"] == 1
    assert not box.offer_odometry(Odometry(1000.0, RigidTransform()), 0.3)
    assert box.dropped["odometry_stamp_jump"] == 1


def test_tracking_needs_ok_status_and_fresh_odometry():
    box = VioInbox()
    assert not box.tracking(now=0.0, timeout_s=1.0)
    box.offer_odometry(Odometry(1.0, RigidTransform()), now=5.0)
    box.offer_status(TrackingStatus.OK, now=5.0)
    assert box.tracking(now=5.5, timeout_s=1.0)
    assert not box.tracking(now=6.5, timeout_s=1.0)
    assert box.vio_age(6.5) == 1.5
