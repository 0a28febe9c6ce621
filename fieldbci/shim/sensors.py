"""What the vehicles believe about themselves: the true state plus the mission's sensor noise.

The position estimate (GLOBAL_POSITION_INT, LOCAL_POSITION_NED) carries a slowly varying
error, a first-order Gauss-Markov process with stationary std `gps_noise_m` and time constant
ESTIMATE_TAU_S, as an EKF fed by GPS has; velocity carries white noise of `vel_noise_mps`.
GPS_RAW_INT carries fresh white noise of `gps_noise_m` on every fix. One object holds the
errors of every vehicle, (n, 3) arrays stepped together once per tick.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

ESTIMATE_TAU_S = 2.0


class NavEstimate:
    def __init__(self, n_vehicles: int, gps_noise_m: float, vel_noise_mps: float,
                 rng: np.random.Generator) -> None:
        self.n = n_vehicles
        self.gps_noise_m = gps_noise_m
        self.vel_noise_mps = vel_noise_mps
        self.rng = rng
        self.pos_err_m = rng.normal(0.0, gps_noise_m, (n_vehicles, 3)) if gps_noise_m > 0 else np.zeros((n_vehicles, 3))
        self.vel_err_mps = np.zeros((n_vehicles, 3))

    def step(self, dt_s: float) -> None:
        if self.gps_noise_m > 0:
            a = math.exp(-dt_s / ESTIMATE_TAU_S)
            self.pos_err_m = a * self.pos_err_m + self.rng.normal(
                0.0, self.gps_noise_m * math.sqrt(1.0 - a * a), (self.n, 3)
            )
        if self.vel_noise_mps > 0:
            self.vel_err_mps = self.rng.normal(0.0, self.vel_noise_mps, (self.n, 3))

    def gps_fix(self, true_pos_ned_m: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.gps_noise_m <= 0:
            return true_pos_ned_m.copy()
        return true_pos_ned_m + self.rng.normal(0.0, self.gps_noise_m, 3)
