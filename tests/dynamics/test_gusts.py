"""The gust process: seeded, the asked-for spread, and the asked-for correlation time."""

from __future__ import annotations

import numpy as np

from fieldbci.dynamics.gusts import GaussMarkovGusts


def test_gusts_have_the_stationary_std_and_correlation_time() -> None:
    g = GaussMarkovGusts(200, 1.5, tau_s=2.0, seed=4)
    dt = 0.05
    series = np.array([g.step(dt).copy() for _ in range(2000)])  # 100 s, 200 vehicles
    std = series.std(axis=(0, 1))
    np.testing.assert_allclose(std, [1.5, 1.5, 0.75], rtol=0.06)
    # Autocorrelation at one correlation time is exp(-1).
    lag = int(2.0 / dt)
    x = series[:, :, 0]
    r = float(np.mean(x[:-lag] * x[lag:]) / np.mean(x * x))
    assert abs(r - np.exp(-1.0)) < 0.05


def test_gusts_are_seeded_and_zero_when_calm() -> None:
    a, b, c = (GaussMarkovGusts(3, 1.0, seed=s) for s in (1, 1, 2))
    for _ in range(10):
        ga, gb, gc = a.step(0.0025), b.step(0.0025), c.step(0.0025)
    np.testing.assert_array_equal(ga, gb)
    assert not np.allclose(ga, gc)
    calm = GaussMarkovGusts(3, 0.0, seed=1)
    assert np.all(calm.step(0.0025) == 0.0)


def test_block_draws_are_the_step_by_step_process_bit_for_bit() -> None:
    """The process draws its normals in blocks (for speed at 400 Hz): the gusts must be exactly
    those of the plain recursion g <- a g + sqrt(1 - a^2) sigma scale n with one draw per step,
    across a block boundary and a change of step size (every pinned flight depends on it)."""
    n, std, tau, seed = 5, 0.7, 2.0, 9
    g = GaussMarkovGusts(n, std, tau_s=tau, seed=seed)
    rng = np.random.default_rng(seed)
    scale = np.array([1.0, 1.0, 0.5])
    ref = rng.standard_normal((n, 3)) * std * scale
    for i in range(1300):
        dt = 0.0025 if i < 700 else 0.01
        a = np.exp(-dt / tau)
        ref = a * ref + np.sqrt(1.0 - a * a) * std * scale * rng.standard_normal((n, 3))
        np.testing.assert_array_equal(g.step(dt), ref)
