"""Battery discharge: charge drawn by the propulsion power plus the avionics, voltage from charge.

A LiPo pack of `n_cells` in series: open-circuit cell voltage linear in the state of charge
between BAT_V_EMPTY and BAT_V_CHARGED, minus an internal-resistance drop under load. That is
coarse, but monotone and cheap, which is what the low/critical failsafes need.
"""

from __future__ import annotations

from dataclasses import dataclass

AVIONICS_POWER_W = 5.0  # flight controller, companion computer and radio
CELL_RESISTANCE_OHM = 0.01


@dataclass
class BatteryModel:
    capacity_mah: float = 5000.0
    n_cells: int = 3
    v_charged: float = 4.2
    v_empty: float = 3.5
    drain_s: float = 0.0  # >0: full to empty in this many seconds, whatever the load (SIM_BAT_DRAIN)
    remaining: float = 1.0  # state of charge, 0..1
    current_a: float = 0.0
    consumed_mah: float = 0.0

    def step(self, dt_s: float, propulsion_power_w: float, armed: bool) -> None:
        power_w = AVIONICS_POWER_W + (max(0.0, propulsion_power_w) if armed else 0.0)
        self.current_a = power_w / max(self.voltage_v, 1.0)
        if self.drain_s > 0.0:
            drawn = dt_s / self.drain_s
        else:
            drawn = self.current_a * dt_s / 3.6 / self.capacity_mah  # A s -> mAh is / 3.6
        self.consumed_mah += drawn * self.capacity_mah
        self.remaining = max(0.0, self.remaining - drawn)

    @property
    def cell_voltage_v(self) -> float:
        ocv = self.v_empty + (self.v_charged - self.v_empty) * self.remaining
        return max(0.0, ocv - self.current_a * CELL_RESISTANCE_OHM)

    @property
    def voltage_v(self) -> float:
        return self.cell_voltage_v * self.n_cells
