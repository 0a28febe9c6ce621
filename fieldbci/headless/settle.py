"""The master's "formation settled" judgement, made as the field trial makes it.

In SITL the master cannot see the truth: it judges each follower's distance to its slot
from the vehicles' raw GPS fixes (GPS_RAW_INT at `GPS_FIX_HZ`, fresh noise of `gps_noise_m`
on every fix), averaged over the last `GPS_AVG_FIXES` fixes of each vehicle, with the slot
rotated by the master's reported heading (`fieldbci.controllers.fleet.Fleet.
follower_slot_errors_m`). The headless runner judges the same way, so hovers last as long
in both and `fieldbci eval` predicts the completion time a SITL trial will see.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.rates import GPS_AVG_FIXES, GPS_FIX_HZ
from fieldbci.core.units import period_ns
from fieldbci.mission.formation import slot_errors_m


class GpsSettleJudge:
    """Raw GPS fixes of `n_vehicles` (0 = master) and the slot errors they show."""

    def __init__(self, n_vehicles: int, gps_noise_m: float, rng: np.random.Generator) -> None:
        self.n = n_vehicles
        self.gps_noise_m = float(gps_noise_m)
        self.rng = rng
        self.period_ns = period_ns(GPS_FIX_HZ)
        self.next_fix_ns: int | None = None
        self.fixes: list[NDArray[np.float64]] = []  # newest last, each (n, 3)

    def sample(self, t_ns: int, true_pos_ned_m: NDArray[np.float64]) -> None:
        """Take the fixes due by `t_ns` (call once per control step with the true positions)."""
        if self.next_fix_ns is None:
            self.next_fix_ns = t_ns
        while t_ns >= self.next_fix_ns:
            noise = self.rng.normal(0.0, self.gps_noise_m, (self.n, 3)) if self.gps_noise_m > 0 else 0.0
            self.fixes = [*self.fixes[-(GPS_AVG_FIXES - 1):], true_pos_ned_m + noise]
            self.next_fix_ns += self.period_ns

    def slot_errors_m(self, master_yaw_rad: float, offsets_frd_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N,) followers' distances to their slots as the averaged fixes show them."""
        if not self.fixes:
            return np.full(self.n - 1, np.inf)
        avg = np.mean(self.fixes, axis=0)
        return slot_errors_m(avg[0][None], np.array([master_yaw_rad]), avg[None, 1:], offsets_frd_m)[0]

    def settled(self, master_yaw_rad: float, offsets_frd_m: NDArray[np.float64], tol_m: float) -> bool:
        return bool(self.slot_errors_m(master_yaw_rad, offsets_frd_m).max() <= tol_m)
