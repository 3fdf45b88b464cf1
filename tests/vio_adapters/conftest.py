import socket
from pathlib import Path

import numpy as np
import pytest

from vio_adapters.calibration import CameraCalibration, load_kalibr

#: A forward-looking camera 10 cm ahead of an FLU IMU (OpenCV optical axes), as Kalibr writes T_cam_imu.
R_IMU_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
T_IMU_CAM = np.eye(4)
T_IMU_CAM[:3, :3] = R_IMU_CAM
T_IMU_CAM[:3, 3] = [0.1, 0.0, 0.0]

KALIBR = """cam0:
  T_cam_imu:
{rows}
  cam_overlaps: []
  camera_model: pinhole
  distortion_coeffs: [-0.01, 0.02, -0.005, 0.001]
  distortion_model: {distortion}
  intrinsics: [458.6, 457.3, 367.2, 248.4]
  resolution: [752, 480]
  rostopic: /cam0/image_raw
"""


def kalibr_text(distortion: str = "equidistant") -> str:
    T_cam_imu = np.linalg.inv(T_IMU_CAM)
    rows = "\n".join(f"  - [{', '.join(repr(float(v)) for v in row)}]" for row in T_cam_imu)
    return KALIBR.format(rows=rows, distortion=distortion)


@pytest.fixture
def calibration_path(tmp_path: Path) -> Path:
    p = tmp_path / "kalibr_imucam_chain.yaml"
    p.write_text(kalibr_text())
    return p


@pytest.fixture
def calibration(calibration_path: Path) -> CameraCalibration:
    return load_kalibr(calibration_path)


@pytest.fixture
def free_port():
    def pick() -> int:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]

    return pick
