"""The shared navigation error model: stationary std and correlation time as configured."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fieldbci.dynamics.sensors import NavErrorModel


def test_gauss_markov_std_and_correlation_time() -> None:
    m = NavErrorModel((4000,), gps_noise_m=0.3, vel_noise_mps=0.1, tau_s=2.0, rng=np.random.default_rng(3))
    e0 = m.pos_err_m.copy()
    for _ in range(40):  # 40 x 50 ms = 2 s = one time constant
        m.step(0.05)
    e1 = m.pos_err_m
    assert e1.std() == pytest.approx(0.3, rel=0.03)
    corr = float(np.mean(e0 * e1) / (e0.std() * e1.std()))
    assert corr == pytest.approx(math.exp(-1.0), abs=0.03)
    assert m.vel_err_mps.std() == pytest.approx(0.1, rel=0.03)
    # A fresh draw where masked, untouched elsewhere.
    before = m.pos_err_m.copy()
    mask = np.zeros(4000, dtype=bool)
    mask[:10] = True
    m.reset(mask)
    assert np.array_equal(m.pos_err_m[10:], before[10:]) and not np.array_equal(m.pos_err_m[:10], before[:10])


def test_zero_noise_is_exact() -> None:
    m = NavErrorModel((2,), gps_noise_m=0.0, vel_noise_mps=0.0, tau_s=2.0, rng=np.random.default_rng(0))
    m.step(0.05)
    p = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    assert np.array_equal(m.position(p), p) and np.array_equal(m.velocity(p), p)
