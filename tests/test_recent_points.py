"""RecentPoints: points of earlier frames held in the stream for ``hold`` seconds."""

import numpy as np

from monospheres_daemon.geometry import CameraModel, RigidTransform
from monospheres_daemon.recent_points import RecentPoints
from monospheres_daemon.vio import VioFrame

CAM = CameraModel("pinhole", 64, 48, 50.0, 50.0, 32.0, 24.0)


def _frame(stamp: float, ids: list[int], x: float = 0.0) -> VioFrame:
    pos = np.array([[float(i), x, 5.0] for i in ids]).reshape(-1, 3)
    return VioFrame(stamp, RigidTransform(), CAM, np.array(ids, dtype=np.int64), pos, np.full(len(ids), 0.1 + x))


def test_no_hold_passes_frames_unchanged():
    hold = RecentPoints(0.0)
    hold.apply(_frame(0.0, [1, 2, 3]))
    f = _frame(0.1, [4])
    assert hold.apply(f) is f


def test_a_point_stays_for_the_hold_at_its_last_report_and_then_goes():
    hold = RecentPoints(0.5)
    hold.apply(_frame(0.0, [1, 2], x=0.0))
    hold.apply(_frame(0.2, [2], x=1.0))  # 2 reported again, moved: the held copy follows
    out = hold.apply(_frame(0.4, [3], x=2.0))
    assert out.ids.tolist() == [3, 2, 1]  # the frame's own points first
    np.testing.assert_array_equal(out.positions[1], [2.0, 1.0, 5.0])
    assert out.quality.tolist() == [2.1, 1.1, 0.1]
    assert out.held.tolist() == [False, True, True]  # 2 and 1 are repeated, not measured in this frame
    assert hold.apply(_frame(0.6, [3], x=2.0)).ids.tolist() == [3, 2]  # 1 was last reported at 0.0 s
    assert hold.apply(_frame(0.75, [], x=2.0)).ids.tolist() == [3]


def test_an_out_of_order_frame_passes_unchanged_and_changes_nothing():
    hold = RecentPoints(0.5)
    hold.apply(_frame(1.0, [1]))
    late = _frame(0.9, [7])
    assert hold.apply(late) is late
    assert hold.apply(_frame(1.1, [])).ids.tolist() == [1]
    assert hold.apply(_frame(2.0, [])).ids.tolist() == []  # 1 expired: nothing held, yet 2.0 s is the newest
    stale = _frame(1.9, [8])
    assert hold.apply(stale) is stale
    assert hold.apply(_frame(2.1, [])).ids.tolist() == []


def test_reset_forgets_every_point():
    hold = RecentPoints(0.5)
    hold.apply(_frame(0.0, [1, 2]))
    hold.reset()
    assert len(hold.apply(_frame(0.1, []))) == 0
