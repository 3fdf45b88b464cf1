"""A LiPo battery whose electrical power grows with thrust: ``hover_power * thrust_ratio^1.5 + base_load``.

The thrust^1.5 law is momentum theory (rotor power ~ thrust^(3/2)). The open-circuit voltage follows a
typical LiPo discharge curve per cell, minus the sag over the pack's internal resistance.
"""

from __future__ import annotations

import math

import numpy as np

from monospheres_daemon.sim.options import BatteryOptions

#: Open-circuit voltage of one LiPo cell (V) against state of charge (fraction).
_SOC = np.array([0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0])
_CELL_OCV = np.array([3.27, 3.61, 3.69, 3.73, 3.77, 3.79, 3.82, 3.87, 3.92, 3.97, 4.06, 4.20])


def lipo_cell_voltage(remaining: float) -> float:
    """Open-circuit voltage (V) of one LiPo cell at state of charge ``remaining`` (0..1)."""
    return float(np.interp(min(max(remaining, 0.0), 1.0), _SOC, _CELL_OCV))


class Battery:
    """Energy bookkeeping of the pack; time passed in as ``dt``.

    Attributes (read-only properties): ``remaining`` state of charge (0..1), ``voltage`` pack voltage
    under load (V), ``energy_used_wh`` energy drawn since start (Wh), ``current_a`` current draw (A).
    """

    def __init__(self, options: BatteryOptions) -> None:
        self._o = options
        self._remaining = options.initial_remaining
        self._energy_used_wh = 0.0
        self._power_w = 0.0

    def step(self, thrust_ratio: float, dt: float) -> None:
        """Drain the pack for ``dt`` seconds at ``thrust_ratio`` (thrust / hover thrust; 0 = motors idle)."""
        if not (math.isfinite(dt) and dt > 0.0):
            return
        ratio = max(thrust_ratio, 0.0) if math.isfinite(thrust_ratio) else 1.0
        self._power_w = self._o.hover_power_w * ratio**1.5 + self._o.base_load_w
        used = self._power_w * dt / 3600.0
        self._energy_used_wh += used
        self._remaining = max(0.0, self._remaining - used / self._o.capacity_wh)

    def set_remaining(self, fraction: float) -> None:
        """Force the state of charge (tests inject a low battery)."""
        self._remaining = min(max(float(fraction), 0.0), 1.0)

    @property
    def remaining(self) -> float:
        return self._remaining

    @property
    def open_circuit_voltage(self) -> float:
        return self._o.cells * lipo_cell_voltage(self._remaining)

    @property
    def current_a(self) -> float:
        """Current for the last step's power: solves ``P = I (V_oc - I R)`` for the smaller root."""
        v_oc = self.open_circuit_voltage
        r = self._o.cells * self._o.internal_resistance
        if r <= 0.0:
            return self._power_w / v_oc
        disc = v_oc * v_oc - 4.0 * r * self._power_w
        if disc <= 0.0:
            return v_oc / (2.0 * r)
        return (v_oc - math.sqrt(disc)) / (2.0 * r)

    @property
    def voltage(self) -> float:
        """Pack voltage under the last step's load (V)."""
        return self.open_circuit_voltage - self.current_a * self._o.cells * self._o.internal_resistance

    @property
    def energy_used_wh(self) -> float:
        return self._energy_used_wh
