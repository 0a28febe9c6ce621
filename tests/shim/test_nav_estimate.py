"""The shim's vehicles believe themselves through the world's one navigation error model."""

from __future__ import annotations

from pathlib import Path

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


def test_a_seed_gives_the_vehicles_the_headless_runners_errors_and_gusts() -> None:
    """Same seed, same world in both runners: the SITL vehicles' estimate errors follow the
    headless runner's process (`run_seeds(seed).sensor`, stepped once per 50 ms control
    period at its start) and their gusts are the headless swarm's (`run_seeds(seed).world`).
    Before, the two drew independent noise and one mission's slot error differed by up to 22 %
    between them for that alone."""
    from fieldbci.api import generate_missions
    from fieldbci.core.rates import CONTROL_DT_NS
    from fieldbci.core.seeds import run_seeds
    from fieldbci.dynamics.sensors import NavErrorModel
    from fieldbci.dynamics.swarm import JSBSimSwarm
    from fieldbci.shim import SitlServer

    mission = next(iter(generate_missions(Path(__file__).resolve().parents[2] / "missions/families/spiral_5.yaml", 1, 3)))
    sens = mission.sensors
    assert sens.gps_noise_m > 0 and mission.environment.gust_std_mps > 0
    server = SitlServer(mission, speed=1.0, base_port=0, seed=7)
    server.start()
    try:
        ref = NavErrorModel((mission.n_vehicles,), gps_noise_m=sens.gps_noise_m, vel_noise_mps=sens.vel_noise_mps,
                            tau_s=sens.pos_error_tau_s, rng=np.random.default_rng(run_seeds(7).sensor))
        world = JSBSimSwarm(mission, seed=run_seeds(7).world)
        np.testing.assert_array_equal(server.swarm.gusts.gust_ned_mps, world.gusts.gust_ned_mps)
        for _ in range(8):  # 8 chunks of 25 ms: control periods start at 0, 50, 100 and 150 ms
            if int(server.swarm.t_ns) % CONTROL_DT_NS == 0:
                ref.step(CONTROL_DT_NS * 1e-9)
            server._step_chunk(0.0)
            np.testing.assert_array_equal(server.nav_estimate.pos_err_m, ref.pos_err_m)
        world.step(8 * server.chunk_steps)
        np.testing.assert_array_equal(server.swarm.gusts.gust_ned_mps, world.gusts.gust_ned_mps)
        # A GPS_RAW_INT fix draws from its own stream: asking for fixes leaves the errors alone.
        before = server.nav_estimate.pos_err_m.copy()
        server.nav_estimate.gps_fix(np.zeros(3))
        ref.step(CONTROL_DT_NS * 1e-9)
        server.nav_estimate.step(CONTROL_DT_NS * 1e-9)
        assert not np.array_equal(before, ref.pos_err_m)
        np.testing.assert_array_equal(server.nav_estimate.pos_err_m, ref.pos_err_m)
    finally:
        server.stop()
        for ep in server.endpoints:
            ep.close()
