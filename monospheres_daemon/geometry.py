"""Rigid transforms, world ENU <-> autopilot NED, and camera models.

Frames:
    world   the VIO's gravity-aligned frame, ENU-like (x forward at start, y left, z up), metres.
    ned     the autopilot's local frame (x north, y east, z down), metres.
    camera  OpenCV optical frame (z forward, x right, y down).
    body    FLU (x forward, y left, z up) in the world convention; FRD in the autopilot convention.

All functions are vectorised over N points given as ``(N, 3)`` float arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class RigidTransform:
    """A rigid transform ``T_a_b``: maps points expressed in frame b into frame a.

    ``rotation`` is a 3x3 rotation matrix, ``translation`` the position of b's origin in a (metres).
    """

    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    translation: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        r = np.asarray(self.rotation, dtype=np.float64).reshape(3, 3)
        t = np.asarray(self.translation, dtype=np.float64).reshape(3)
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)

    @staticmethod
    def identity() -> RigidTransform:
        return RigidTransform()

    @staticmethod
    def from_quaternion(xyzw: FloatArray, translation: FloatArray) -> RigidTransform:
        """From a unit quaternion in (x, y, z, w) order (ROS / scipy convention)."""
        return RigidTransform(Rotation.from_quat(np.asarray(xyzw, dtype=np.float64)).as_matrix(), translation)

    @staticmethod
    def from_matrix(matrix: FloatArray) -> RigidTransform:
        m = np.asarray(matrix, dtype=np.float64)
        return RigidTransform(m[:3, :3], m[:3, 3])

    @staticmethod
    def from_yaw(yaw: float, translation: FloatArray) -> RigidTransform:
        """A body pose with heading ``yaw`` (rad, CCW about world z) and zero roll and pitch."""
        c, s = np.cos(yaw), np.sin(yaw)
        return RigidTransform(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), translation)

    def quaternion(self) -> FloatArray:
        """Rotation as a unit quaternion (x, y, z, w)."""
        return Rotation.from_matrix(self.rotation).as_quat()

    def matrix(self) -> FloatArray:
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation
        return m

    def inverse(self) -> RigidTransform:
        rt = self.rotation.T
        return RigidTransform(rt, -rt @ self.translation)

    def __matmul__(self, other: RigidTransform) -> RigidTransform:
        return RigidTransform(self.rotation @ other.rotation, self.rotation @ other.translation + self.translation)

    def apply(self, points: FloatArray) -> FloatArray:
        """Transform ``(N, 3)`` points (or one ``(3,)`` point) from frame b into frame a."""
        p = np.asarray(points, dtype=np.float64)
        return p @ self.rotation.T + self.translation

    def yaw(self) -> float:
        """Heading of the x axis in the a frame (rad, CCW about z)."""
        return float(np.arctan2(self.rotation[1, 0], self.rotation[0, 0]))

    def is_finite(self) -> bool:
        return bool(np.isfinite(self.rotation).all() and np.isfinite(self.translation).all())


# --- world ENU <-> autopilot NED -------------------------------------------------------------------

_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])


def enu_to_ned(v: FloatArray) -> FloatArray:
    """Positions or velocities, ``(N, 3)`` or ``(3,)``, from world ENU to local NED."""
    return np.asarray(v, dtype=np.float64) @ _ENU_TO_NED.T


def ned_to_enu(v: FloatArray) -> FloatArray:
    """Positions or velocities from local NED to world ENU (the map is its own inverse)."""
    return np.asarray(v, dtype=np.float64) @ _ENU_TO_NED.T


def yaw_enu_to_ned(yaw: float | FloatArray) -> float | FloatArray:
    """ENU yaw (rad, CCW from east/x) to NED yaw (rad, CW from north), wrapped to [-pi, pi)."""
    return wrap_angle(np.pi / 2 - np.asarray(yaw))


def yaw_ned_to_enu(yaw: float | FloatArray) -> float | FloatArray:
    """NED yaw to ENU yaw (the map is its own inverse)."""
    return wrap_angle(np.pi / 2 - np.asarray(yaw))


def rotation_flu_enu_to_frd_ned(r_enu_flu: FloatArray) -> FloatArray:
    """Body attitude ``R_enu_flu`` to the autopilot's ``R_ned_frd``."""
    return _ENU_TO_NED @ np.asarray(r_enu_flu) @ _FLU_TO_FRD


def rotation_frd_ned_to_flu_enu(r_ned_frd: FloatArray) -> FloatArray:
    """Autopilot attitude ``R_ned_frd`` to the world's ``R_enu_flu``."""
    return _ENU_TO_NED @ np.asarray(r_ned_frd) @ _FLU_TO_FRD


def wrap_angle(a: float | FloatArray) -> float | FloatArray:
    """Wrap angles (rad) to [-pi, pi)."""
    out = (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
    return float(out) if np.ndim(out) == 0 else out


#: Rotation from the FLU body frame to the OpenCV camera frame of a forward-looking camera.
R_BODY_FLU_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


# --- camera models -----------------------------------------------------------------------------------

CameraModelName = Literal["pinhole", "equidistant"]


@dataclass(frozen=True)
class CameraModel:
    """A calibrated camera in the OpenCV optical frame.

    ``model`` is ``"pinhole"`` (radial-tangential distortion ``k1, k2, p1, p2``) or ``"equidistant"``
    (Kannala-Brandt fisheye, ``k1..k4``, as in OpenVINS and Kalibr). Intrinsics in pixels, image size
    ``width`` x ``height`` pixels. Both models share one interface so the whole pipeline projects
    every point with the same model.
    """

    model: CameraModelName
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    #: Rays more than this angle (rad) from the optical axis are outside the field of view.
    max_incidence: float = 1.45

    def __post_init__(self) -> None:
        if self.model not in ("pinhole", "equidistant"):
            raise ValueError(f"unknown camera model {self.model!r}")
        if self.width <= 0 or self.height <= 0 or self.fx <= 0 or self.fy <= 0:
            raise ValueError("camera width, height, fx and fy must be positive")
        object.__setattr__(self, "distortion", tuple(float(d) for d in self.distortion))

    def project(self, points_cam: FloatArray) -> tuple[FloatArray, BoolArray]:
        """Project ``(N, 3)`` camera-frame points to pixels.

        Returns ``(uv, valid)`` where ``uv`` is ``(N, 2)`` and ``valid`` marks finite points in front of
        the camera within ``max_incidence`` (the pixel may still lie outside the image; see
        :meth:`in_fov`).
        """
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        rho = np.hypot(x, y)
        with np.errstate(divide="ignore", invalid="ignore"):
            theta = np.arctan2(rho, z)
            valid = np.isfinite(p).all(axis=1) & (theta < self.max_incidence) & (z > 1e-9)
            if self.model == "equidistant":
                k1, k2, k3, k4 = self.distortion
                t2 = theta * theta
                theta_d = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
                scale = np.where(rho > 1e-12, theta_d / np.maximum(rho, 1e-12), 1.0 / np.maximum(z, 1e-12))
                xd, yd = x * scale, y * scale
            else:
                k1, k2, p1, p2 = self.distortion
                xn, yn = x / z, y / z
                r2 = xn * xn + yn * yn
                radial = 1 + k1 * r2 + k2 * r2 * r2
                xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
                yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
        uv = np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=1)
        valid &= np.isfinite(uv).all(axis=1)
        return uv, valid

    def unproject(self, uv: FloatArray) -> FloatArray:
        """Unit viewing rays ``(N, 3)`` in the camera frame for pixels ``(N, 2)``."""
        q = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        xd = (q[:, 0] - self.cx) / self.fx
        yd = (q[:, 1] - self.cy) / self.fy
        if self.model == "equidistant":
            theta_d = np.hypot(xd, yd)
            theta = theta_d.copy()
            k1, k2, k3, k4 = self.distortion
            for _ in range(10):  # Newton on theta_d = theta (1 + k1 t^2 + k2 t^4 + k3 t^6 + k4 t^8)
                t2 = theta * theta
                f = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
                df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
                theta = theta - f / df
            with np.errstate(divide="ignore", invalid="ignore"):
                s = np.where(theta_d > 1e-12, np.sin(theta) / np.maximum(theta_d, 1e-12), 1.0)
            rays = np.stack([xd * s, yd * s, np.cos(theta)], axis=1)
        else:
            k1, k2, p1, p2 = self.distortion
            xn, yn = xd.copy(), yd.copy()
            for _ in range(30):  # fixed-point undistortion, as OpenCV does
                r2 = xn * xn + yn * yn
                radial = 1 + k1 * r2 + k2 * r2 * r2
                dx = 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
                dy = p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
                xn = (xd - dx) / radial
                yn = (yd - dy) / radial
            rays = np.stack([xn, yn, np.ones_like(xn)], axis=1)
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def vertical_half_fov(self) -> float:
        """Angle (rad) from the optical axis to the nearer of the image's top and bottom edges, at column cx."""
        rays = self.unproject(np.array([[self.cx, 0.0], [self.cx, self.height - 1.0]]))
        return float(np.arccos(np.clip(rays[:, 2], -1.0, 1.0)).min())

    def in_fov(self, points_cam: FloatArray, margin_px: float = 0.0) -> BoolArray:
        """Whether camera-frame points project inside the image (shrunk by ``margin_px``)."""
        uv, valid = self.project(points_cam)
        m = margin_px
        with np.errstate(invalid="ignore"):
            inside = (
                (uv[:, 0] >= m) & (uv[:, 0] <= self.width - 1 - m) & (uv[:, 1] >= m) & (uv[:, 1] <= self.height - 1 - m)
            )
        return valid & inside

    def in_image(self, uv: FloatArray) -> BoolArray:
        """Whether pixels lie inside the image."""
        q = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        return (q[:, 0] >= 0) & (q[:, 0] <= self.width - 1) & (q[:, 1] >= 0) & (q[:, 1] <= self.height - 1)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in the world frame: corners ``lo`` and ``hi`` (m), e.g. the exploration bounds."""

    lo: FloatArray
    hi: FloatArray

    def __post_init__(self) -> None:
        lo = np.asarray(self.lo, dtype=np.float64).reshape(3)
        hi = np.asarray(self.hi, dtype=np.float64).reshape(3)
        if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (hi > lo).all()):
            raise ValueError(f"invalid box lo={lo.tolist()} hi={hi.tolist()}: need finite lo < hi")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def contains(self, points: FloatArray, margin: float = 0.0) -> BoolArray:
        """Whether ``(N, 3)`` points lie inside the box shrunk by ``margin`` (m) on every side."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return ((p >= self.lo + margin) & (p <= self.hi - margin)).all(axis=1)

    @property
    def size(self) -> FloatArray:
        return self.hi - self.lo

    def shrink(self, margin: float) -> Box:
        """The box shrunk by ``margin`` (m) on every side (at most to a 1 cm box around its centre)."""
        centre = (self.lo + self.hi) / 2
        half = np.maximum((self.hi - self.lo) / 2 - margin, 0.005)
        return Box(centre - half, centre + half)
