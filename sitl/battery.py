"""The simulated flight battery: charge drawn by the throttle, voltage under load (pure).

A deliberately simple model, for what a ground station shows (SYS_STATUS,
BATTERY_STATUS), not for endurance studies. The current is the avionics' draw plus a
part proportional to throttle, I = I_idle + I_full * throttle; the charge drawn is its
integral. Each cell's open-circuit voltage falls linearly with the charge drawn, from
:data:`CELL_FULL_V` to :data:`CELL_EMPTY_V`, and the terminal voltage sags by I R
(R = :data:`CELL_RESISTANCE_OHM` per cell). The pack starts full; capacity and cell
count are the config's ``sim.battery_capacity_mah`` and ``sim.battery_cells``.
"""

from __future__ import annotations

from dataclasses import dataclass

CELL_FULL_V = 4.2
"""A LiPo cell's open-circuit voltage when full, V."""
CELL_EMPTY_V = 3.5
"""... and at the rated capacity drawn (a cautious empty), V."""
CELL_RESISTANCE_OHM = 0.015
"""Internal resistance per cell (a sag of 0.15 V per cell at 10 A), ohm."""
IDLE_CURRENT_A = 1.0
"""Avionics, servos and camera, A."""
FULL_THROTTLE_CURRENT_A = 30.0
"""Motor current at full throttle, A (half throttle, the usual trim, draws 16 A in all)."""


@dataclass(frozen=True, slots=True)
class BatteryState:
    """The pack at one instant."""

    voltage_v: float
    """Terminal voltage under the present load."""
    current_a: float
    consumed_mah: float
    energy_j: float
    """Energy delivered since the start."""
    remaining_fraction: float
    """Of the capacity, in [0, 1]."""
    cells: int
    capacity_mah: float

    @property
    def time_remaining_s(self) -> float:
        """At the present current (the current is never zero: the avionics draw)."""
        return self.capacity_mah * self.remaining_fraction / (self.current_a * 1000.0) * 3600.0


class Battery:
    """The pack, stepped with the throttle of each simulation step."""

    def __init__(self, capacity_mah: float, cells: int):
        self.capacity_mah = capacity_mah
        self.cells = cells
        self._consumed_mah = 0.0
        self._energy_j = 0.0
        self._current_a = IDLE_CURRENT_A

    def step(self, throttle: float, dt_s: float) -> None:
        self._current_a = IDLE_CURRENT_A + FULL_THROTTLE_CURRENT_A * min(max(throttle, 0.0), 1.0)
        self._energy_j += self._voltage_v() * self._current_a * dt_s
        self._consumed_mah += self._current_a * dt_s / 3.6

    def _remaining_fraction(self) -> float:
        return min(max(1.0 - self._consumed_mah / self.capacity_mah, 0.0), 1.0)

    def _voltage_v(self) -> float:
        cell_v = CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * self._remaining_fraction()
        return self.cells * (cell_v - self._current_a * CELL_RESISTANCE_OHM)

    def state(self) -> BatteryState:
        return BatteryState(self._voltage_v(), self._current_a, self._consumed_mah, self._energy_j,
                            self._remaining_fraction(), self.cells, self.capacity_mah)
