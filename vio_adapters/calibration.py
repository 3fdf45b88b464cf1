"""Camera-IMU calibration from a Kalibr ``imucam_chain`` YAML file (as Kalibr writes it and OpenVINS reads it)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from monospheres_daemon.geometry import CameraModel, RigidTransform

_DISTORTION_MODELS = {"radtan": "pinhole", "equidistant": "equidistant"}


class CalibrationError(ValueError):
    """An unreadable or invalid calibration file; the message names the file and the entry."""


@dataclass(frozen=True)
class CameraCalibration:
    """One camera of the rig.

    ``T_imu_cam`` maps camera (OpenCV optical) coordinates to IMU coordinates (m); ``camera`` is the intrinsic
    model with its distortion.
    """

    T_imu_cam: RigidTransform
    camera: CameraModel


def load_kalibr(path: Path | str, camera: str = "cam0") -> CameraCalibration:
    """Read ``camera`` from a Kalibr ``kalibr_imucam_chain.yaml``.

    Accepts Kalibr's ``T_cam_imu`` or OpenVINS's ``T_imu_cam`` (4x4 rows), ``intrinsics [fu, fv, pu, pv]``,
    ``distortion_model`` radtan (pinhole model) or equidistant, four ``distortion_coeffs`` and
    ``resolution [width, height]``. OpenVINS's leading ``%YAML:1.0`` line is skipped.

    Raises:
        CalibrationError: unreadable file, missing camera or entry, wrong shapes, non-finite numbers, a transform
            that is not rigid, an unsupported camera or distortion model.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise CalibrationError(f"{p}: cannot read calibration: {e.strerror or e}") from e
    if text.lstrip().startswith("%YAML:"):
        text = text.split("\n", 1)[1] if "\n" in text else ""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise CalibrationError(f"{p}: invalid YAML: {e}") from e
    if not isinstance(doc, Mapping) or not isinstance(doc.get(camera), Mapping):
        entries = sorted(doc) if isinstance(doc, Mapping) else []
        raise CalibrationError(f"{p}: no camera {camera!r} (entries: {entries})")
    return parse_camera(doc[camera], f"{p}: {camera}")


def parse_camera(entry: Mapping[str, Any], where: str) -> CameraCalibration:
    """Build a :class:`CameraCalibration` from one camera entry; ``where`` prefixes error messages."""
    if "T_imu_cam" in entry:
        T_imu_cam = _rigid(entry["T_imu_cam"], f"{where}: T_imu_cam")
    elif "T_cam_imu" in entry:
        T_imu_cam = _rigid(entry["T_cam_imu"], f"{where}: T_cam_imu").inverse()
    else:
        raise CalibrationError(f"{where}: needs T_cam_imu (Kalibr) or T_imu_cam (OpenVINS)")
    camera_model = entry.get("camera_model", "pinhole")
    if camera_model != "pinhole":
        raise CalibrationError(f"{where}: camera_model {camera_model!r} is not supported (pinhole only)")
    distortion_model = entry.get("distortion_model")
    if distortion_model not in _DISTORTION_MODELS:
        raise CalibrationError(f"{where}: distortion_model {distortion_model!r}: use radtan or equidistant")
    intrinsics = _numbers(entry.get("intrinsics"), 4, f"{where}: intrinsics")
    coeffs = _numbers(entry.get("distortion_coeffs"), 4, f"{where}: distortion_coeffs")
    resolution = _numbers(entry.get("resolution"), 2, f"{where}: resolution")
    if (resolution != np.round(resolution)).any():
        raise CalibrationError(f"{where}: resolution must be integers, got {resolution.tolist()}")
    fu, fv, pu, pv = intrinsics.tolist()
    try:
        model = CameraModel(
            _DISTORTION_MODELS[distortion_model],
            int(resolution[0]),
            int(resolution[1]),
            fu,
            fv,
            pu,
            pv,
            tuple(coeffs.tolist()),
        )
    except ValueError as e:
        raise CalibrationError(f"{where}: {e}") from e
    return CameraCalibration(T_imu_cam, model)


def _numbers(value: object, n: int, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: must be {n} numbers, got {value!r}") from None
    if arr.shape != (n,) or not np.isfinite(arr).all():
        raise CalibrationError(f"{where}: must be {n} finite numbers, got {value!r}")
    return arr


def _rigid(value: object, where: str) -> RigidTransform:
    try:
        m = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: must be a 4x4 matrix of numbers") from None
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise CalibrationError(f"{where}: must be a finite 4x4 matrix, got shape {m.shape}")
    r = m[:3, :3]
    if not (np.allclose(r @ r.T, np.eye(3), atol=1e-3) and np.linalg.det(r) > 0 and np.allclose(m[3], [0, 0, 0, 1])):
        raise CalibrationError(f"{where}: is not a rigid transform (rotation not orthonormal or last row not 0 0 0 1)")
    u, _, vt = np.linalg.svd(r)  # re-orthonormalise the printed digits
    return RigidTransform(u @ vt, m[:3, 3])
