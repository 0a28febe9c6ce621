"""Radio (eqs. 6-9) and computation (eqs. 4-5) models against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fieldbci.mission.schema import Radio
from fieldbci.radio.compute import compute_cycles, compute_energy_j, compute_time_s
from fieldbci.radio.link import (
    outage_probability,
    rate_bps,
    sinr,
    transmit,
    tx_delay_s,
    tx_energy_j,
)

RADIO = Radio()  # DESIGN.md defaults


def test_sinr_eq6_by_hand() -> None:
    # 0.1 W * 3^-2.5 / (1e-3 + 1e-13) = 0.1 / 15.588457 / 1.0000000001e-3
    expected = 0.1 * 3.0**-2.5 / (1e-3 + 1e-13)
    assert expected == pytest.approx(6.41500299, rel=1e-8)
    assert sinr(3.0, RADIO) == pytest.approx(expected, rel=1e-12)
    assert sinr(3.0, RADIO, fading_gain=0.5) == pytest.approx(expected / 2, rel=1e-12)


def test_rate_delay_energy_eqs7_to_9_by_hand() -> None:
    g = 3.0  # linear SINR
    r = rate_bps(g, RADIO)
    assert r == pytest.approx(1.0e6 * 2.0)  # B log2(1 + 3) = 2 Mbit/s
    assert tx_delay_s(2048, r) == pytest.approx(2048 / 2.0e6)  # 1.024 ms
    assert tx_energy_j(2048, r, 0.1) == pytest.approx(0.1 * 2048 / 2.0e6)  # 102.4 uJ


def test_outage_matches_design_quarter_at_3m_and_rises_with_distance() -> None:
    p3 = float(outage_probability(3.0, RADIO))
    theta = 10 ** 0.3
    assert p3 == pytest.approx(1 - math.exp(-theta * (1e-3 + 1e-13) * 3.0**2.5 / 0.1), rel=1e-12)
    assert 0.2 < p3 < 0.3
    d = np.array([1.0, 3.0, 5.0, 10.0, 20.0])
    p = outage_probability(d, RADIO)
    assert np.all(np.diff(p) > 0)
    # The Monte Carlo of transmit() agrees with the closed form.
    rng = np.random.default_rng(1)
    t = transmit(np.full(200_000, 3.0), RADIO, rng)
    assert 1 - t.delivered.mean() == pytest.approx(p3, abs=0.005)
    assert np.all(np.isinf(t.delay_s[~t.delivered]))
    assert np.all(t.sinr_db[t.delivered] >= 3.0)


def test_no_fading_is_deterministic() -> None:
    r = Radio(rayleigh_fading=False)
    # Mean SINR = theta at d* = (P / (theta (N + I)))^(1 / alpha).
    d_star = (0.1 / (10**0.3 * (1e-3 + 1e-13))) ** (1 / 2.5)
    assert outage_probability(d_star * 0.99, r) == 0.0
    assert outage_probability(d_star * 1.01, r) == 1.0
    t1 = transmit(np.full(10, 3.0), r, np.random.default_rng(0))
    t2 = transmit(np.full(10, 3.0), r, np.random.default_rng(99))
    assert np.array_equal(t1.sinr_linear, t2.sinr_linear)


def test_transmit_is_seeded() -> None:
    a = transmit(np.linspace(1, 10, 50), RADIO, np.random.default_rng(7))
    b = transmit(np.linspace(1, 10, 50), RADIO, np.random.default_rng(7))
    assert np.array_equal(a.delivered, b.delivered) and np.array_equal(a.energy_j, b.energy_j)


def test_compute_eqs4_5_by_hand() -> None:
    cycles = compute_cycles(4096, 1000.0)
    assert cycles == pytest.approx(4.096e6)
    assert compute_time_s(cycles, 2.0e9) == pytest.approx(2.048e-3)
    # xi * cycles * f^2 = 1e-28 * 4.096e6 * 4e18 = 1.6384e-3 J on a TX2.
    e_tx2 = compute_energy_j(cycles, 2.0e9, 1e-28)
    e_nano = compute_energy_j(cycles, 1.4e9, 1e-28)
    assert e_tx2 == pytest.approx(1.6384e-3)
    assert e_nano == pytest.approx(1e-28 * 4.096e6 * 1.96e18)
    # Energy grows as f^2.
    assert e_tx2 / e_nano == pytest.approx((2.0 / 1.4) ** 2)
