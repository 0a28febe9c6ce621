"""The air-to-air link of the paper, eqs. (6)-(9), vectorised over links.

SINR   Gamma = P d^-alpha |h|^2 / (I + N)               (6)  |h|^2 ~ Exp(1) with Rayleigh fading
rate   R = B log2(1 + Gamma)  [bit/s]                   (7)  (the paper's R is per Hz; B scales it)
delay  t = bits / R  [s]                                 (8)
energy e = P bits / R  [J]                               (9)
A packet is lost (outage) when Gamma is below the threshold; a lost packet still cost its
transmit energy (the sender cannot know), but has no delivery delay.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fieldbci.mission.schema import Radio


def db_to_linear(db: ArrayLike) -> NDArray[np.float64]:
    return np.power(10.0, np.asarray(db, dtype=np.float64) / 10.0)


def sinr(
    distance_m: ArrayLike, radio: Radio, fading_gain: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Eq. (6): linear SINR at the receiver. `fading_gain` is |h|^2 (1 without fading).

    Distances below 0.1 m are clamped: the far-field path-loss law is meaningless closer.
    """
    d = np.maximum(np.asarray(distance_m, dtype=np.float64), 0.1)
    g = np.ones_like(d) if fading_gain is None else np.asarray(fading_gain, dtype=np.float64)
    return radio.tx_power_w * d ** (-radio.path_loss_exponent) * g / (radio.interference_w + radio.noise_w)


def rate_bps(sinr_linear: ArrayLike, radio: Radio) -> NDArray[np.float64]:
    """Eq. (7): Shannon rate B log2(1 + SINR) in bit/s."""
    return radio.bandwidth_hz * np.log2(1.0 + np.asarray(sinr_linear, dtype=np.float64))


def tx_delay_s(bits: ArrayLike, rate: ArrayLike) -> NDArray[np.float64]:
    """Eq. (8): transmission latency bits / R (s)."""
    return np.asarray(bits, dtype=np.float64) / np.maximum(np.asarray(rate, dtype=np.float64), 1e-300)


def tx_energy_j(bits: ArrayLike, rate: ArrayLike, tx_power_w: float) -> NDArray[np.float64]:
    """Eq. (9): transmit energy bits P / R (J)."""
    return tx_power_w * tx_delay_s(bits, rate)


def outage_probability(distance_m: ArrayLike, radio: Radio) -> NDArray[np.float64]:
    """P(Gamma < theta) under Rayleigh fading: 1 - exp(-theta (N + I) d^alpha / P).

    Without fading the outage is deterministic: 1 where the mean SINR is below threshold.
    """
    d = np.maximum(np.asarray(distance_m, dtype=np.float64), 0.1)
    theta = float(db_to_linear(radio.sinr_threshold_db))
    if not radio.rayleigh_fading:
        return (sinr(d, radio) < theta).astype(np.float64)
    x = theta * (radio.noise_w + radio.interference_w) * d**radio.path_loss_exponent / radio.tx_power_w
    return 1.0 - np.exp(-x)


@dataclass(frozen=True)
class Transmission:
    """Outcome of one broadcast on each of M links; arrays of shape (M,)."""

    sinr_linear: NDArray[np.float64]
    sinr_db: NDArray[np.float64]
    delivered: NDArray[np.bool_]
    rate_bps: NDArray[np.float64]
    delay_s: NDArray[np.float64]  # bits / R where delivered, inf where lost
    energy_j: NDArray[np.float64]  # transmit energy spent, lost or not
    bits: int


def transmit(distance_m: ArrayLike, radio: Radio, rng: np.random.Generator, bits: int | None = None) -> Transmission:
    """Draw the fate of one message over links of the given distances (seeded by `rng`)."""
    d = np.atleast_1d(np.asarray(distance_m, dtype=np.float64))
    n_bits = radio.message_bits if bits is None else int(bits)
    gain = rng.exponential(1.0, size=d.shape) if radio.rayleigh_fading else np.ones_like(d)
    g = sinr(d, radio, gain)
    theta = float(db_to_linear(radio.sinr_threshold_db))
    ok = g >= theta
    r = rate_bps(g, radio)
    delay = np.where(ok, tx_delay_s(n_bits, r), np.inf)
    # The sender transmits for bits / R_planned; with a lost packet the rate it aimed for is
    # the threshold rate (the link adaptation cannot know the fade): the energy is P bits / R_theta.
    r_energy = np.where(ok, r, rate_bps(theta, radio))
    energy = tx_energy_j(n_bits, r_energy, radio.tx_power_w)
    with np.errstate(divide="ignore"):
        g_db = 10.0 * np.log10(g)
    return Transmission(g, g_db, ok, r, delay, energy, n_bits)
