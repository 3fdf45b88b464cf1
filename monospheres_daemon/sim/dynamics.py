"""Point-mass multicopter with yaw, tilt and acceleration limits and a PX4-like position controller.

The controller is the cascade of PX4's multicopter position controller: a P position loop gives a
velocity setpoint (plus the velocity feed-forward), limited to the horizontal and vertical speed
limits; a PID velocity loop gives an acceleration (plus the acceleration feed-forward), limited by the
tilt and the vertical acceleration limits. The achieved acceleration follows the command with a
first-order lag (the attitude loop). World frame ENU, metres, seconds, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.geometry import FloatArray, RigidTransform, wrap_angle
from monospheres_daemon.sim.options import DynamicsOptions

GRAVITY = 9.80665  # m/s^2
_EZ = np.array([0.0, 0.0, 1.0])
#: Vertical position within this of the ground (m) counts as touching it.
_GROUND_EPS = 1e-3


@dataclass(frozen=True)
class MulticopterState:
    """The simulated vehicle at ``stamp`` (s), world ENU.

    Attributes:
        position, velocity, acceleration: ``(3,)`` m, m/s, m/s^2 (acceleration excludes gravity).
        yaw: ENU heading of the body x axis (rad); yaw_rate: rad/s.
        attitude: ``R_world_body`` (FLU), tilted along the thrust direction.
        on_ground: resting on the ground.
    """

    stamp: float
    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    yaw: float
    yaw_rate: float
    attitude: FloatArray
    on_ground: bool

    def T_world_body(self) -> RigidTransform:
        """The body (FLU) pose in the world frame."""
        return RigidTransform(self.attitude, self.position)


def attitude_from_thrust(thrust: FloatArray, yaw: float) -> FloatArray:
    """``R_world_body`` whose body z axis is along ``thrust`` (world, any length) and heading is ``yaw``."""
    n = float(np.linalg.norm(thrust))
    z_b = thrust / n if n > 1e-9 else _EZ
    y_c = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    x_b = np.cross(y_c, z_b)
    nx = float(np.linalg.norm(x_b))
    x_b = x_b / nx if nx > 1e-9 else np.array([math.cos(yaw), math.sin(yaw), 0.0])
    y_b = np.cross(z_b, x_b)
    return np.column_stack([x_b, y_b, z_b])


class MulticopterDynamics:
    """The vehicle and its position controller, stepped with the time passed in.

    ``step(setpoint, dt)``: components of ``setpoint.position`` that are NaN select velocity control on
    that axis (velocity feed-forward only); NaN velocity or acceleration components count as zero; a NaN
    yaw holds the current heading with ``yaw_rate`` as a rate command. ``None`` means no control input:
    the vehicle holds the position where the input stopped. The vehicle never exceeds its speed
    limits, never sinks below ``ground_height`` and rests (``on_ground``) when pushed down onto it.
    """

    def __init__(
        self,
        options: DynamicsOptions,
        position: FloatArray,
        yaw: float,
        seed: int = 0,
        ground_height: float = 0.0,
    ) -> None:
        self._o = options
        self._ground = float(ground_height)
        p = np.asarray(position, dtype=np.float64).reshape(3).copy()
        if not np.isfinite(p).all() or not math.isfinite(yaw):
            raise ValueError(f"initial position {p.tolist()} and yaw {yaw!r} must be finite")
        p[2] = max(p[2], self._ground)
        self._p = p
        self._v = np.zeros(3)
        self._a = np.zeros(3)
        self._yaw = float(wrap_angle(yaw))
        self._yaw_rate = 0.0
        self._t = 0.0
        self._integral = np.zeros(3)
        self._hold: tuple[FloatArray, float] | None = None
        self._rng = np.random.default_rng(seed)
        self._disturbance = np.zeros(3)
        self._thrust_ratio = 0.0 if self._at_ground() else 1.0
        self._on_ground = self._at_ground()

    @property
    def state(self) -> MulticopterState:
        thrust = self._a + GRAVITY * _EZ
        return MulticopterState(
            stamp=self._t,
            position=self._p.copy(),
            velocity=self._v.copy(),
            acceleration=self._a.copy(),
            yaw=self._yaw,
            yaw_rate=self._yaw_rate,
            attitude=attitude_from_thrust(thrust, self._yaw),
            on_ground=self._on_ground,
        )

    @property
    def thrust_ratio(self) -> float:
        """Current thrust over hover thrust (0 when resting on the ground with the motors idle)."""
        return self._thrust_ratio

    def step(self, setpoint: Setpoint | None, dt: float) -> MulticopterState:
        """Advance by ``dt`` seconds towards ``setpoint``; a non-positive or non-finite ``dt`` changes nothing."""
        if not (math.isfinite(dt) and dt > 0.0):
            return self.state
        sp = self._resolve(setpoint)
        n = max(1, math.ceil(dt / self._o.max_substep - 1e-9))
        h = dt / n
        for _ in range(n):
            self._substep(sp, h)
        return self.state

    def _resolve(self, setpoint: Setpoint | None) -> tuple[FloatArray, FloatArray, FloatArray, float, float]:
        if setpoint is None:
            if self._hold is None:
                self._hold = (self._p.copy(), self._yaw)
            pos, yaw = self._hold
            return pos, np.zeros(3), np.zeros(3), yaw, 0.0
        self._hold = None
        vel = np.nan_to_num(setpoint.velocity, nan=0.0, posinf=0.0, neginf=0.0)
        acc = np.nan_to_num(setpoint.acceleration, nan=0.0, posinf=0.0, neginf=0.0)
        pos = np.where(np.isfinite(setpoint.position), setpoint.position, np.nan)
        yaw_rate = setpoint.yaw_rate if math.isfinite(setpoint.yaw_rate) else 0.0
        return pos, vel, acc, setpoint.yaw, yaw_rate

    def _substep(self, sp: tuple[FloatArray, FloatArray, FloatArray, float, float], h: float) -> None:
        o = self._o
        pos_sp, vel_ff, acc_ff, yaw_sp, yaw_rate_ff = sp
        # Position loop (P) with velocity feed-forward; NaN position axes are velocity-controlled.
        gains_p = np.array([o.xy_p, o.xy_p, o.z_p])
        err_p = pos_sp - self._p
        vel_sp = vel_ff + np.where(np.isfinite(err_p), gains_p * np.nan_to_num(err_p), 0.0)
        vel_sp = self._limit_velocity(vel_sp)
        # Velocity loop (PID) with acceleration feed-forward.
        err_v = vel_sp - self._v
        kp = np.array([o.xy_vel_p, o.xy_vel_p, o.z_vel_p])
        ki = np.array([o.xy_vel_i, o.xy_vel_i, o.z_vel_i])
        kd = np.array([o.xy_vel_d, o.xy_vel_d, o.z_vel_d])
        acc_unsat = acc_ff + kp * err_v + ki * self._integral - kd * self._a
        acc_cmd = self._limit_acceleration(acc_unsat)
        # Anti-windup: integrate only while the command is not saturated in the error's direction.
        saturated = (np.abs(acc_cmd - acc_unsat) > 1e-9) & (np.sign(err_v) == np.sign(acc_unsat - acc_cmd))
        self._integral = np.where(saturated, self._integral, self._integral + err_v * h)
        grounded = self._at_ground() and acc_cmd[2] <= 0.0 and vel_sp[2] <= 0.0
        if grounded:
            self._integral[:] = 0.0
        # Attitude loop: the achieved acceleration lags the command.
        tau = o.attitude_time_constant
        blend = 1.0 - math.exp(-h / tau) if tau > 0 else 1.0
        self._a = self._a + blend * (acc_cmd - self._a)
        self._thrust_ratio = float(np.linalg.norm(self._a + GRAVITY * _EZ) / GRAVITY)
        # Seeded Ornstein-Uhlenbeck disturbance (wind gusts).
        if o.disturbance_accel > 0.0:
            decay = math.exp(-h / o.disturbance_time_constant)
            kick = o.disturbance_accel * math.sqrt(1.0 - decay * decay)
            self._disturbance = decay * self._disturbance + kick * self._rng.standard_normal(3)
        total_acc = self._a + self._disturbance
        self._v = self._limit_velocity(self._v + total_acc * h)
        self._p = self._p + self._v * h
        self._apply_ground(grounded)
        # Yaw: P on the heading error plus feed-forward, rate-limited.
        yaw_err = float(wrap_angle(yaw_sp - self._yaw)) if math.isfinite(yaw_sp) else 0.0
        rate = float(np.clip(o.yaw_p * yaw_err + yaw_rate_ff, -o.yaw_rate_max, o.yaw_rate_max))
        self._yaw_rate = 0.0 if self._on_ground else rate
        self._yaw = float(wrap_angle(self._yaw + self._yaw_rate * h))
        self._t += h

    def _apply_ground(self, grounded: bool) -> None:
        if self._p[2] <= self._ground + _GROUND_EPS and (grounded or self._v[2] <= 0.0):
            self._p[2] = self._ground
            if self._v[2] < 0.0:
                self._v[2] = 0.0
        self._on_ground = grounded and self._p[2] <= self._ground + _GROUND_EPS
        if self._on_ground:
            self._v[:] = 0.0
            self._a[:] = 0.0
            self._disturbance[:] = 0.0
            self._thrust_ratio = 0.0

    def _at_ground(self) -> bool:
        return bool(self._p[2] <= self._ground + _GROUND_EPS)

    def _limit_velocity(self, v: FloatArray) -> FloatArray:
        o = self._o
        out = v.copy()
        speed_xy = math.hypot(out[0], out[1])
        if speed_xy > o.xy_vel_max:
            out[:2] *= o.xy_vel_max / speed_xy
        out[2] = min(max(out[2], -o.z_vel_max_dn), o.z_vel_max_up)
        return out

    def _limit_acceleration(self, a: FloatArray) -> FloatArray:
        o = self._o
        out = a.copy()
        out[2] = min(max(out[2], -o.acc_down_max), o.acc_up_max)
        max_xy = (out[2] + GRAVITY) * math.tan(o.tilt_max)
        norm_xy = math.hypot(out[0], out[1])
        if norm_xy > max_xy:
            out[:2] *= max_xy / norm_xy
        return out
