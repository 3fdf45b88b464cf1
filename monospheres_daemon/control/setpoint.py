"""The trajectory setpoint streamed to the autopilot's position controller."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from monospheres_daemon.geometry import FloatArray


@dataclass(frozen=True)
class Setpoint:
    """A world-frame (ENU) setpoint: position (m), velocity (m/s), acceleration (m/s^2) and yaw.

    ``yaw`` is the ENU heading of the body x axis (rad, CCW from world x); ``yaw_rate`` in rad/s is a
    feed-forward. The vehicle backend converts to NED in one place.
    """

    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    yaw: float
    yaw_rate: float = 0.0

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "acceleration"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=np.float64).reshape(3))
        object.__setattr__(self, "yaw", float(self.yaw))
        object.__setattr__(self, "yaw_rate", float(self.yaw_rate))

    @staticmethod
    def hold(position: FloatArray, yaw: float) -> Setpoint:
        """Stand still at ``position`` facing ``yaw``."""
        return Setpoint(position, np.zeros(3), np.zeros(3), yaw)

    def is_finite(self) -> bool:
        return bool(
            np.isfinite(self.position).all()
            and np.isfinite(self.velocity).all()
            and np.isfinite(self.acceleration).all()
            and np.isfinite(self.yaw)
            and np.isfinite(self.yaw_rate)
        )
