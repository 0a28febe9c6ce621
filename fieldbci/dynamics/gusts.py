"""Seeded gusts: a first-order Gauss-Markov process per vehicle and axis.

dg = -g / tau dt + sigma sqrt(2 / tau) dW keeps a stationary standard deviation `sigma`
with correlation time `tau`; stepped exactly (not Euler) so the statistics do not depend
on the step size.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


class GaussMarkovGusts:
    def __init__(self, n_vehicles: int, std_mps: float, *, tau_s: float = 2.0, seed: int = 0) -> None:
        self.std_mps = float(std_mps)
        self.tau_s = float(tau_s)
        self.rng = np.random.default_rng(seed)
        # Horizontal and vertical gusts both use `std_mps`; the vertical is halved, as near
        # the ground vertical turbulence is weaker.
        self.axis_scale = np.array([1.0, 1.0, 0.5])
        self.gust_ned_mps = (
            self.rng.standard_normal((n_vehicles, 3)) * self.std_mps * self.axis_scale
            if self.std_mps > 0 else np.zeros((n_vehicles, 3))
        )

    def step(self, dt_s: float) -> NDArray[np.float64]:
        """Advance by `dt_s` and return the gusts (n, 3) NED m/s."""
        if self.std_mps <= 0.0:
            return self.gust_ned_mps
        a = np.exp(-dt_s / self.tau_s)
        noise = self.rng.standard_normal(self.gust_ned_mps.shape)
        self.gust_ned_mps = a * self.gust_ned_mps + np.sqrt(1.0 - a * a) * self.std_mps * self.axis_scale * noise
        return self.gust_ned_mps
