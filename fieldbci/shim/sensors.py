"""What the vehicles believe about themselves: the true state plus the mission's sensor noise.

The estimate errors are the world's one navigation error model
(`fieldbci.dynamics.sensors.NavErrorModel`, the one the headless runner and the POMDP use):
the position estimate (GLOBAL_POSITION_INT, LOCAL_POSITION_NED) carries a first-order
Gauss-Markov error of stationary std `sensors.gps_noise_m` and time constant
`sensors.pos_error_tau_s`; velocity carries white noise of `sensors.vel_noise_mps`. On top,
GPS_RAW_INT carries fresh white noise of `gps_noise_m` on every fix. One object holds the
errors of every vehicle, (n, 3) arrays stepped together once per 50 ms control period, as the
headless runner steps them (the server's `_step_nav`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fieldbci.dynamics.sensors import NavErrorModel
from fieldbci.mission.schema import Sensors


class NavEstimate(NavErrorModel):
    """Estimate errors of `n_vehicles` (row k is vehicle k's) and their raw GPS fixes."""

    def __init__(self, n_vehicles: int, sensors: Sensors, rng: np.random.Generator,
                 fix_rng: np.random.Generator | None = None) -> None:
        super().__init__((n_vehicles,), gps_noise_m=sensors.gps_noise_m, vel_noise_mps=sensors.vel_noise_mps,
                         tau_s=sensors.pos_error_tau_s, rng=rng)
        # The fixes draw from their own stream: how many GPS_RAW_INT a client asks for must not
        # change the estimate errors (`rng`, the headless runner's error process).
        self.fix_rng = rng if fix_rng is None else fix_rng

    def gps_fix(self, true_pos_ned_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """One raw fix of one vehicle: the truth plus fresh noise (no drift: what a receiver reports)."""
        if self.gps_noise_m <= 0:
            return np.array(true_pos_ned_m, dtype=np.float64)
        return true_pos_ned_m + self.fix_rng.normal(0.0, self.gps_noise_m, 3)
