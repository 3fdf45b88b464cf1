"""The one place where vehicle commands and telemetry cross between world ENU and the autopilot's NED.

World: ENU-like (x east / forward at start, y north / left, z up), body FLU. Autopilot: local NED, body FRD.
Both backends (PX4, ArduPilot) use these functions and nothing else to convert.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.geometry import (
    FloatArray,
    enu_to_ned,
    ned_to_enu,
    rotation_flu_enu_to_frd_ned,
    rotation_frd_ned_to_flu_enu,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)
from monospheres_daemon.vio import Odometry

_FLU_TO_FRD = np.array([1.0, -1.0, -1.0])
_ENU_TO_NED = enu_to_ned(np.eye(3))  # symmetric: row i of the identity maps to column i


@dataclass(frozen=True)
class NedSetpoint:
    """A setpoint in local NED: position (m), velocity (m/s), acceleration (m/s^2), yaw (rad, CW from north)."""

    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    yaw: float
    yaw_rate: float

    @property
    def yaw_deg(self) -> float:
        return math.degrees(self.yaw)


@dataclass(frozen=True)
class NedOdometry:
    """A body state for the autopilot's external-vision input.

    Attributes:
        position: ``(3,)`` local NED (m).
        quaternion_wxyz: rotation body FRD -> local NED as (w, x, y, z).
        velocity_body: ``(3,)`` linear velocity in body FRD (m/s).
        angular_velocity_body: ``(3,)`` body FRD rates (rad/s).
        pose_covariance: 21 upper-triangle entries of the (x, y, z, roll, pitch, yaw) covariance,
            first entry NaN when unknown (the MAVLink convention).
    """

    position: FloatArray
    quaternion_wxyz: FloatArray
    velocity_body: FloatArray
    angular_velocity_body: FloatArray
    pose_covariance: FloatArray


def setpoint_to_ned(sp: Setpoint) -> NedSetpoint:
    """A world-ENU :class:`Setpoint` as a NED setpoint; the yaw rate flips sign (CCW up -> CW down)."""
    return NedSetpoint(
        position=enu_to_ned(sp.position),
        velocity=enu_to_ned(sp.velocity),
        acceleration=enu_to_ned(sp.acceleration),
        yaw=float(yaw_enu_to_ned(sp.yaw)),
        yaw_rate=-sp.yaw_rate,
    )


def setpoint_from_ned(sp: NedSetpoint) -> Setpoint:
    """Inverse of :func:`setpoint_to_ned`."""
    return Setpoint(
        ned_to_enu(sp.position),
        ned_to_enu(sp.velocity),
        ned_to_enu(sp.acceleration),
        float(yaw_ned_to_enu(sp.yaw)),
        -sp.yaw_rate,
    )


def odometry_to_ned(odom: Odometry) -> NedOdometry:
    """World-ENU body odometry (FLU body, world velocity) as NED/FRD for the autopilot."""
    r_ned_frd = rotation_flu_enu_to_frd_ned(odom.T_world_body.rotation)
    q = quaternion_wxyz_from_rotation(r_ned_frd)
    v_body = r_ned_frd.T @ enu_to_ned(odom.velocity)
    w_body = odom.angular_velocity * _FLU_TO_FRD
    cov = odom.pose_covariance
    if np.isfinite(cov).all():
        m = np.zeros((6, 6))
        m[:3, :3] = _ENU_TO_NED
        m[3:, 3:] = np.diag(_FLU_TO_FRD)
        c = m @ cov @ m.T
        upper = c[np.triu_indices(6)]
    else:
        upper = np.full(21, np.nan)
    return NedOdometry(enu_to_ned(odom.T_world_body.translation), q, v_body, w_body, upper)


def attitude_from_ned(quaternion_wxyz: FloatArray) -> FloatArray:
    """``R_world_body`` (ENU, FLU) from the autopilot's body FRD -> NED quaternion (w, x, y, z)."""
    return rotation_frd_ned_to_flu_enu(rotation_from_quaternion_wxyz(quaternion_wxyz))


def quaternion_wxyz_from_rotation(r: FloatArray) -> FloatArray:
    """A unit quaternion (w, x, y, z) with w >= 0 for the rotation matrix ``r``."""
    x, y, z, w = Rotation.from_matrix(r).as_quat()
    q = np.array([w, x, y, z])
    return -q if w < 0 else q


def rotation_from_quaternion_wxyz(q: FloatArray) -> FloatArray:
    """The rotation matrix of a quaternion (w, x, y, z); normalised first."""
    w, x, y, z = np.asarray(q, dtype=np.float64)
    return Rotation.from_quat([x, y, z, w]).as_matrix()
