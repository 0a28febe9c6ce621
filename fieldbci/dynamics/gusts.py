"""Seeded gusts: a first-order Gauss-Markov process per vehicle and axis.

dg = -g / tau dt + sigma sqrt(2 / tau) dW keeps a stationary standard deviation `sigma`
with correlation time `tau`; stepped exactly (not Euler) so the statistics do not depend
on the step size.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

# Normals drawn per refill: the JSBSim swarm steps the process at 400 Hz, where one
# `standard_normal` call per step cost more than the arithmetic. A Generator fills a block in
# the order that successive calls would, so the gusts are the same numbers either way.
_BLOCK_STEPS = 512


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
        self._noise = np.empty((0, n_vehicles, 3))
        self._next = 0
        self._dt_s = float("nan")  # the step size the coefficients below are for
        self._decay = 0.0
        self._noise_scale = np.zeros(3)

    def step(self, dt_s: float) -> NDArray[np.float64]:
        """Advance by `dt_s` and return the gusts (n, 3) NED m/s."""
        if self.std_mps <= 0.0:
            return self.gust_ned_mps
        if dt_s != self._dt_s:
            a = np.exp(-dt_s / self.tau_s)
            self._dt_s, self._decay = dt_s, a
            # The same products in the same order as a * g + sqrt(1 - a^2) * sigma * scale * noise.
            self._noise_scale = np.sqrt(1.0 - a * a) * self.std_mps * self.axis_scale
        if self._next == len(self._noise):
            self._noise = self.rng.standard_normal((_BLOCK_STEPS,) + self.gust_ned_mps.shape)
            self._next = 0
        noise = self._noise[self._next]
        self._next += 1
        self.gust_ned_mps = self._decay * self.gust_ned_mps + self._noise_scale * noise
        return self.gust_ned_mps
