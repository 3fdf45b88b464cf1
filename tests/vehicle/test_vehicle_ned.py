import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.geometry import RigidTransform
from monospheres_daemon.vehicle.ned import (
    attitude_from_ned,
    odometry_to_ned,
    quaternion_wxyz_from_rotation,
    rotation_from_quaternion_wxyz,
    setpoint_from_ned,
    setpoint_to_ned,
)
from monospheres_daemon.vio import Odometry

finite = st.floats(-100, 100, allow_nan=False)
vec = st.tuples(finite, finite, finite)


def test_east_north_up_become_north_east_down():
    sp = setpoint_to_ned(Setpoint([1.0, 2.0, 3.0], [0.1, 0.2, 0.3], [0.0, 0.0, 1.0], yaw=0.0, yaw_rate=0.5))
    assert sp.position == pytest.approx([2.0, 1.0, -3.0])
    assert sp.velocity == pytest.approx([0.2, 0.1, -0.3])
    assert sp.acceleration == pytest.approx([0.0, 0.0, -1.0])
    assert sp.yaw_deg == pytest.approx(90.0)  # facing east
    assert sp.yaw_rate == pytest.approx(-0.5)  # CCW seen from above is negative about NED down
    assert setpoint_to_ned(Setpoint.hold(np.zeros(3), math.pi / 2)).yaw_deg == pytest.approx(0.0)  # north


@given(vec, vec, vec, st.floats(-3.1, 3.1), st.floats(-2, 2))
def test_setpoint_round_trip(p, v, a, yaw, yaw_rate):
    sp = Setpoint(p, v, a, yaw, yaw_rate)
    back = setpoint_from_ned(setpoint_to_ned(sp))
    assert back.position == pytest.approx(sp.position)
    assert back.velocity == pytest.approx(sp.velocity)
    assert back.acceleration == pytest.approx(sp.acceleration)
    assert math.cos(back.yaw - yaw) == pytest.approx(1.0)
    assert back.yaw_rate == pytest.approx(yaw_rate)


def test_odometry_of_a_vehicle_flying_forward_facing_north():
    pose = RigidTransform.from_yaw(math.pi / 2, [1.0, 2.0, 3.0])  # facing north (world y)
    cov = np.diag([0.01, 0.04, 0.09, 0.001, 0.002, 0.003])
    ned = odometry_to_ned(Odometry(0.0, pose, velocity=[0.0, 2.0, 0.0], angular_velocity=[0, 0, 0.3],
                                   pose_covariance=cov))
    assert ned.position == pytest.approx([2.0, 1.0, -3.0])
    assert ned.quaternion_wxyz == pytest.approx([1.0, 0.0, 0.0, 0.0], abs=1e-9)  # FRD aligned with NED
    assert ned.velocity_body == pytest.approx([2.0, 0.0, 0.0])  # forward
    assert ned.angular_velocity_body == pytest.approx([0.0, 0.0, -0.3])
    full = np.zeros((6, 6))
    full[np.triu_indices(6)] = ned.pose_covariance
    assert np.diag(full) == pytest.approx([0.04, 0.01, 0.09, 0.001, 0.002, 0.003])  # x and y swap


def test_unknown_covariance_is_nan():
    ned = odometry_to_ned(Odometry(0.0, RigidTransform.identity()))
    assert len(ned.pose_covariance) == 21 and np.isnan(ned.pose_covariance).all()


@given(st.floats(-3.1, 3.1), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5))
def test_attitude_round_trip(yaw, pitch, roll):
    from scipy.spatial.transform import Rotation

    r = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    ned = odometry_to_ned(Odometry(0.0, RigidTransform(r, np.zeros(3))))
    assert attitude_from_ned(ned.quaternion_wxyz) == pytest.approx(r, abs=1e-9)
    q = quaternion_wxyz_from_rotation(r)
    assert q[0] >= 0 and rotation_from_quaternion_wxyz(q) == pytest.approx(r, abs=1e-9)
