"""The shim's vehicles believe themselves through the world's one navigation error model."""

from __future__ import annotations

import numpy as np
import pytest

from fieldbci.mission.schema import Sensors
from fieldbci.shim.sensors import NavEstimate


@pytest.mark.parametrize("tau_s", [0.5, 2.0])
def test_estimate_error_drifts_with_the_missions_time_constant(tau_s: float) -> None:
    est = NavEstimate(400, Sensors(gps_noise_m=0.3, vel_noise_mps=0.1, pos_error_tau_s=tau_s),
                      np.random.default_rng(0))
    assert est.tau_s == tau_s
    dt_s, lag_s = 0.025, 1.0
    start = est.pos_err_m.copy()
    for _ in range(int(round(lag_s / dt_s))):
        est.step(dt_s)
    # Stationary std gps_noise_m; correlation exp(-lag / tau) after `lag_s`.
    assert np.std(est.pos_err_m) == pytest.approx(0.3, rel=0.05)
    corr = float(np.corrcoef(start.ravel(), est.pos_err_m.ravel())[0, 1])
    assert corr == pytest.approx(np.exp(-lag_s / tau_s), abs=0.05)
    assert np.std(est.vel_err_mps) == pytest.approx(0.1, rel=0.05)


def test_raw_gps_fix_is_fresh_noise_about_the_truth() -> None:
    est = NavEstimate(1, Sensors(gps_noise_m=0.3, vel_noise_mps=0.0), np.random.default_rng(1))
    truth = np.array([10.0, -5.0, -20.0])
    fixes = np.array([est.gps_fix(truth) for _ in range(4000)])
    np.testing.assert_allclose(fixes.mean(axis=0), truth, atol=0.02)
    np.testing.assert_allclose(fixes.std(axis=0), 0.3, rtol=0.05)
    # Consecutive fixes are independent (unlike the estimate's drifting error).
    assert abs(np.corrcoef(fixes[:-1, 0], fixes[1:, 0])[0, 1]) < 0.05
    quiet = NavEstimate(1, Sensors(gps_noise_m=0.0, vel_noise_mps=0.0), np.random.default_rng(1))
    np.testing.assert_array_equal(quiet.gps_fix(truth), truth)
