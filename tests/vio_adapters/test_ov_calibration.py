import numpy as np
import pytest
from conftest import T_IMU_CAM, kalibr_text

from vio_adapters.calibration import CalibrationError, load_kalibr


def test_kalibr_file_gives_camera_pose_and_model(calibration_path):
    cal = load_kalibr(calibration_path)
    np.testing.assert_allclose(cal.T_imu_cam.matrix(), T_IMU_CAM, atol=1e-12)
    c = cal.camera
    assert (c.model, c.width, c.height) == ("equidistant", 752, 480)
    assert (c.fx, c.fy, c.cx, c.cy) == (458.6, 457.3, 367.2, 248.4)
    assert c.distortion == (-0.01, 0.02, -0.005, 0.001)


def test_radtan_is_pinhole_and_openvins_header_and_t_imu_cam_are_read(tmp_path):
    rows = "\n".join(f"    - [{', '.join(repr(float(v)) for v in row)}]" for row in T_IMU_CAM)
    kalibr_tail = kalibr_text("radtan").split("\n", 6)[6]  # everything after the four T_cam_imu rows
    text = "%YAML:1.0\n\ncam0:\n  T_imu_cam:\n" + rows + "\n" + kalibr_tail
    p = tmp_path / "ov.yaml"
    p.write_text(text)
    cal = load_kalibr(p)
    assert cal.camera.model == "pinhole"
    np.testing.assert_allclose(cal.T_imu_cam.matrix(), T_IMU_CAM, atol=1e-12)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace("distortion_model: equidistant", "distortion_model: fov"), "distortion_model"),
        (lambda t: t.replace("camera_model: pinhole", "camera_model: omni"), "camera_model"),
        (lambda t: t.replace("intrinsics: [458.6,", "intrinsics: [.nan,"), "intrinsics"),
        (lambda t: t.replace("resolution: [752, 480]", "resolution: [752]"), "resolution"),
        (lambda t: t.replace("distortion_coeffs: [-0.01, 0.02, -0.005, 0.001]", "distortion_coeffs: []"), "coeffs"),
        (lambda t: t.replace("  - [-0.0, -1.0, -0.0, -0.0]", "  - [0.0, -2.0, 0.0, 0.0]"), "not a rigid"),
        (lambda t: t.replace("T_cam_imu", "T_x"), "T_cam_imu"),
        (lambda t: t.replace("cam0:", "cam1:"), "no camera 'cam0'"),
        (lambda t: t + "  bad: [\n", "invalid YAML"),
        (lambda t: t.replace("intrinsics: [458.6,", "intrinsics: [-458.6,"), "positive"),
    ],
)
def test_invalid_calibration_is_refused_with_the_reason(tmp_path, edit, message):
    p = tmp_path / "bad.yaml"
    p.write_text(edit(kalibr_text()))
    with pytest.raises(CalibrationError, match=message) as e:
        load_kalibr(p)
    assert "bad.yaml" in str(e.value)


def test_unreadable_calibration_is_refused(tmp_path):
    with pytest.raises(CalibrationError, match="cannot read"):
        load_kalibr(tmp_path / "missing.yaml")
