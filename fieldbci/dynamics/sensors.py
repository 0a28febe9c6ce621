"""The navigation error model every part of the world shares: shim, headless runner, POMDP.

A vehicle's position estimate (what PX4's EKF publishes and a follower believes about
itself) is the truth plus a slowly varying error: a first-order Gauss-Markov process per axis
with stationary std `gps_noise_m` and time constant `pos_error_tau_s`, as an EKF fed by GPS
has. Its velocity estimate carries white noise of `vel_noise_mps`. One model, vectorised over
any leading shape, so a policy trained on the POMDP sees the same error statistics that it
meets through MAVSDK in SITL and in the headless runner.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


class NavErrorModel:
    """Estimate errors for a batch of vehicles, arrays of shape (*batch, 3)."""

    def __init__(self, batch_shape: tuple[int, ...], *, gps_noise_m: float, vel_noise_mps: float,
                 tau_s: float, rng: np.random.Generator) -> None:
        self.shape = (*batch_shape, 3)
        self.gps_noise_m = float(gps_noise_m)
        self.vel_noise_mps = float(vel_noise_mps)
        self.tau_s = float(tau_s)
        self.rng = rng
        self.pos_err_m = np.zeros(self.shape)
        self.vel_err_mps = np.zeros(self.shape)
        # Scripted faults (fieldbci.faults.nav): a drift or jump on top of the error above, and
        # which vehicles have no GPS fix. Zero / False unless a fault sets them.
        self.bias_m = np.zeros(self.shape)
        self.gps_lost = np.zeros(batch_shape, dtype=bool)
        self.lost_s = np.full(batch_shape, -1.0)  # seconds without a fix; < 0: has one
        self.reset()

    def reset(self, mask: NDArray[np.bool_] | None = None) -> None:
        """Draw fresh stationary errors (everywhere, or where `mask` (*batch) is True)."""
        pos = self.rng.normal(0.0, self.gps_noise_m, self.shape) if self.gps_noise_m > 0 else np.zeros(self.shape)
        vel = self.rng.normal(0.0, self.vel_noise_mps, self.shape) if self.vel_noise_mps > 0 else np.zeros(self.shape)
        if mask is None:
            self.pos_err_m, self.vel_err_mps = pos, vel
        else:
            self.pos_err_m[mask] = pos[mask]
            self.vel_err_mps[mask] = vel[mask]

    def step(self, dt_s: float) -> None:
        """Advance the errors by `dt_s` (exact discretisation of the Gauss-Markov process)."""
        if self.gps_noise_m > 0:
            a = math.exp(-dt_s / self.tau_s) if self.tau_s > 0 else 0.0
            self.pos_err_m = a * self.pos_err_m + self.rng.normal(
                0.0, self.gps_noise_m * math.sqrt(1.0 - a * a), self.shape
            )
        if self.vel_noise_mps > 0:
            self.vel_err_mps = self.rng.normal(0.0, self.vel_noise_mps, self.shape)

    def position(self, true_pos_ned_m: NDArray[np.float64]) -> NDArray[np.float64]:
        return true_pos_ned_m + self.pos_err_m + self.bias_m

    def velocity(self, true_vel_ned_mps: NDArray[np.float64]) -> NDArray[np.float64]:
        return true_vel_ned_mps + self.vel_err_mps
