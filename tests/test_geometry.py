import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from monospheres_daemon.geometry import (
    R_BODY_FLU_CAM,
    CameraModel,
    RigidTransform,
    enu_to_ned,
    ned_to_enu,
    rotation_flu_enu_to_frd_ned,
    rotation_frd_ned_to_flu_enu,
    wrap_angle,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)

FISHEYE = CameraModel("equidistant", 752, 480, 227.4, 227.4, 376.0, 240.0, (-0.01, 0.002, -0.001, 0.0001))
PINHOLE = CameraModel("pinhole", 640, 480, 400.0, 410.0, 320.0, 240.0, (-0.2, 0.05, 0.001, -0.001))


def test_transform_compose_inverse_and_apply():
    rng = np.random.default_rng(0)
    a = RigidTransform(Rotation.random(random_state=1).as_matrix(), rng.normal(size=3))
    b = RigidTransform(Rotation.random(random_state=2).as_matrix(), rng.normal(size=3))
    p = rng.normal(size=(50, 3))
    np.testing.assert_allclose((a @ b).apply(p), a.apply(b.apply(p)), atol=1e-12)
    np.testing.assert_allclose(a.inverse().apply(a.apply(p)), p, atol=1e-12)
    q = a.quaternion()
    np.testing.assert_allclose(RigidTransform.from_quaternion(q, a.translation).matrix(), a.matrix(), atol=1e-12)


def test_enu_ned_positions_and_yaw():
    np.testing.assert_allclose(enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_allclose(ned_to_enu(enu_to_ned([[1.0, 2.0, 3.0]])), [[1.0, 2.0, 3.0]])
    # facing east (ENU yaw 0) is NED yaw +90 deg; facing north (ENU yaw 90 deg) is NED yaw 0
    assert yaw_enu_to_ned(0.0) == pytest.approx(np.pi / 2)
    assert yaw_enu_to_ned(np.pi / 2) == pytest.approx(0.0)
    assert yaw_ned_to_enu(yaw_enu_to_ned(0.3)) == pytest.approx(0.3)


def test_attitude_conversion_agrees_with_yaw_conversion():
    yaw = 0.7
    r_enu_flu = RigidTransform.from_yaw(yaw, np.zeros(3)).rotation
    r_ned_frd = rotation_flu_enu_to_frd_ned(r_enu_flu)
    assert np.linalg.det(r_ned_frd) == pytest.approx(1.0)
    ned_yaw = np.arctan2(r_ned_frd[1, 0], r_ned_frd[0, 0])
    assert ned_yaw == pytest.approx(yaw_enu_to_ned(yaw))
    np.testing.assert_allclose(rotation_frd_ned_to_flu_enu(r_ned_frd), r_enu_flu, atol=1e-12)


def test_wrap_angle():
    np.testing.assert_allclose(wrap_angle(np.array([0.0, 3 * np.pi, -3 * np.pi / 2])), [0.0, -np.pi, np.pi / 2])


def test_forward_camera_looks_along_body_x():
    assert R_BODY_FLU_CAM @ np.array([0.0, 0.0, 1.0]) == pytest.approx([1.0, 0.0, 0.0])
    assert np.linalg.det(R_BODY_FLU_CAM) == pytest.approx(1.0)


@pytest.mark.parametrize("cam", [FISHEYE, PINHOLE], ids=["equidistant", "pinhole"])
def test_unproject_inverts_project(cam: CameraModel):
    rng = np.random.default_rng(3)
    uv = np.stack([rng.uniform(0, cam.width - 1, 500), rng.uniform(0, cam.height - 1, 500)], axis=1)
    rays = cam.unproject(uv)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0)
    uv2, valid = cam.project(rays * rng.uniform(0.5, 30.0, (500, 1)))
    in_cone = np.arccos(rays[:, 2]) < cam.max_incidence
    assert in_cone.mean() > 0.7
    assert (valid == in_cone).all()
    np.testing.assert_allclose(uv2[in_cone], uv[in_cone], atol=1e-6)


@given(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2))
def test_fisheye_projection_matches_equidistant_formula(ax: float, ay: float):
    cam = CameraModel("equidistant", 752, 480, 227.4, 227.4, 376.0, 240.0)
    d = np.array([np.tan(ax), np.tan(ay), 1.0])
    theta = np.arctan2(np.hypot(d[0], d[1]), d[2])
    uv, valid = cam.project(d[None])
    assert valid[0]
    r_px = np.hypot(uv[0, 0] - 376.0, uv[0, 1] - 240.0)
    assert r_px == pytest.approx(227.4 * theta, abs=1e-6)


def test_fov_rejects_behind_nan_and_outside():
    pts = np.array(
        [[0.0, 0.0, 5.0], [0.0, 0.0, -5.0], [np.nan, 0.0, 1.0], [100.0, 0.0, 1.0], [0.0, 0.0, np.inf]]
    )
    for cam in (FISHEYE, PINHOLE):
        assert cam.in_fov(pts).tolist() == [True, False, False, False, False]


def test_fisheye_sees_wider_than_pinhole():
    angle = np.deg2rad(60)
    p = np.array([[np.sin(angle), 0.0, np.cos(angle)]])
    assert FISHEYE.in_fov(p)[0]
    assert not CameraModel("pinhole", 752, 480, 227.4 * 2, 227.4 * 2, 376.0, 240.0).in_fov(p)[0]


def test_invalid_camera_refused():
    with pytest.raises(ValueError, match="unknown camera model"):
        CameraModel("orthographic", 10, 10, 1.0, 1.0, 5.0, 5.0)  # type: ignore[arg-type]


def test_box_contains_and_shrink():
    from monospheres_daemon.geometry import Box

    box = Box([0, 0, 0], [10, 4, 4])
    inner = box.shrink(1.0)
    np.testing.assert_allclose(inner.lo, [1, 1, 1])
    np.testing.assert_allclose(inner.hi, [9, 3, 3])
    assert box.contains(np.array([[0.5, 0.5, 0.5]])).tolist() == [True]
    assert inner.contains(np.array([[0.5, 0.5, 0.5]])).tolist() == [False]
    assert (box.shrink(5.0).size > 0).all()
    with pytest.raises(ValueError, match="lo < hi"):
        Box([0, 0, 0], [0, 1, 1])


def test_vertical_half_fov_of_pinhole_and_fisheye_cameras():
    pinhole = CameraModel("pinhole", 640, 480, 320.0, 320.0, 320.0, 240.0)
    assert pinhole.vertical_half_fov() == pytest.approx(np.arctan(239.0 / 320.0))  # the bottom edge is nearer
    fisheye = CameraModel("equidistant", 752, 480, 227.4, 227.4, 376.0, 240.0)
    assert fisheye.vertical_half_fov() == pytest.approx(239.0 / 227.4)  # equidistant: angle = radius / f
