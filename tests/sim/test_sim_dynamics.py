import math

import numpy as np

from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.sim.battery import Battery
from monospheres_daemon.sim.dynamics import MulticopterDynamics
from monospheres_daemon.sim.options import BatteryOptions, DynamicsOptions


def _fly(dyn: MulticopterDynamics, sp: Setpoint | None, seconds: float, dt: float = 0.02):
    states = [dyn.step(sp, dt) for _ in range(int(round(seconds / dt)))]
    return states


def test_step_response_settles_within_speed_limits():
    o = DynamicsOptions(disturbance_accel=0.0)
    dyn = MulticopterDynamics(o, np.array([0.0, 0.0, 2.0]), 0.0)
    states = _fly(dyn, Setpoint.hold(np.array([30.0, -10.0, 8.0]), 1.0), 30.0)
    vel = np.array([s.velocity for s in states])
    assert np.hypot(vel[:, 0], vel[:, 1]).max() <= o.xy_vel_max + 1e-9
    assert vel[:, 2].max() <= o.z_vel_max_up + 1e-9 and vel[:, 2].min() >= -o.z_vel_max_dn - 1e-9
    final = states[-1]
    assert np.linalg.norm(final.position - [30.0, -10.0, 8.0]) < 0.05
    assert abs(final.yaw - 1.0) < 0.01
    yaw_rates = np.array([s.yaw_rate for s in states])
    assert np.abs(yaw_rates).max() <= o.yaw_rate_max + 1e-9


def test_tilt_limited_and_attitude_follows_acceleration():
    o = DynamicsOptions(disturbance_accel=0.0)
    dyn = MulticopterDynamics(o, np.array([0.0, 0.0, 5.0]), 0.0)
    states = _fly(dyn, Setpoint.hold(np.array([100.0, 0.0, 5.0]), 0.0), 2.0)
    tilts = [math.acos(np.clip(s.attitude[2, 2], -1, 1)) for s in states]
    assert max(tilts) <= o.tilt_max + 1e-6
    assert max(tilts) > 0.2  # accelerating forward pitches the body
    assert states[-1].attitude[0, 2] > 0.0  # thrust (body z) tilted towards +x
    assert states[-1].attitude[2, 0] < 0.0  # the nose points below the horizon
    r = states[-1].attitude
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)


def test_velocity_control_with_nan_position():
    dyn = MulticopterDynamics(DynamicsOptions(disturbance_accel=0.0), np.array([0.0, 0.0, 3.0]), 0.0)
    sp = Setpoint(np.array([np.nan, np.nan, 3.0]), np.array([1.5, 0.0, 0.0]), np.zeros(3), 0.0)
    states = _fly(dyn, sp, 20.0)
    np.testing.assert_allclose(states[-1].velocity[:2], [1.5, 0.0], atol=0.02)
    assert abs(states[-1].position[2] - 3.0) < 0.05


def test_none_holds_position():
    dyn = MulticopterDynamics(DynamicsOptions(disturbance_accel=0.0), np.array([0.0, 0.0, 3.0]), 0.0)
    _fly(dyn, Setpoint(np.full(3, np.nan), np.array([2.0, 0.0, 0.0]), np.zeros(3), 0.0), 3.0)
    held_from = dyn.state.position.copy()
    states = _fly(dyn, None, 15.0)
    assert np.linalg.norm(states[-1].velocity) < 0.05
    assert np.linalg.norm(states[-1].position - held_from) < 3.0  # stops after braking, then holds
    before = states[-1].position.copy()
    assert np.linalg.norm(_fly(dyn, None, 2.0)[-1].position - before) < 0.02


def test_ground_contact():
    dyn = MulticopterDynamics(DynamicsOptions(), np.array([0.0, 0.0, 3.0]), 0.0, ground_height=1.0)
    states = _fly(dyn, Setpoint.hold(np.array([0.0, 0.0, -5.0]), 0.0), 10.0)
    assert min(s.position[2] for s in states) >= 1.0
    assert states[-1].on_ground and dyn.thrust_ratio == 0.0
    assert np.all(states[-1].velocity == 0.0)
    lifted = _fly(dyn, Setpoint.hold(np.array([0.0, 0.0, 4.0]), 0.0), 8.0)[-1]
    assert not lifted.on_ground and abs(lifted.position[2] - 4.0) < 0.1


def test_seeded_disturbance_is_deterministic():
    def run(seed: int) -> np.ndarray:
        dyn = MulticopterDynamics(DynamicsOptions(disturbance_accel=0.5), np.array([0.0, 0.0, 3.0]), 0.0, seed=seed)
        return _fly(dyn, Setpoint.hold(np.array([0.0, 0.0, 3.0]), 0.0), 5.0)[-1].position

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_battery_drains_faster_with_more_thrust():
    hover, hard = Battery(BatteryOptions()), Battery(BatteryOptions())
    for _ in range(600):
        hover.step(1.0, 0.1)
        hard.step(1.5, 0.1)
    assert hard.energy_used_wh > hover.energy_used_wh > 0.0
    assert hard.remaining < hover.remaining < 1.0
    assert hard.current_a > hover.current_a
    o = BatteryOptions()
    expected = (o.hover_power_w + o.base_load_w) * 60.0 / 3600.0
    assert abs(hover.energy_used_wh - expected) < 1e-9


def test_battery_voltage_falls_with_charge_and_set_remaining():
    b = Battery(BatteryOptions())
    b.step(1.0, 0.1)
    full = b.voltage
    b.set_remaining(0.1)
    b.step(1.0, 0.1)
    assert b.voltage < full
    assert 0.0 < b.remaining < 0.1
    b.set_remaining(-3.0)
    assert b.remaining == 0.0
