"""The demonstrations must teach the expert's slot correction, not hide it under navigation noise.

The navigation error (Gauss-Markov, `gps_noise_m` per vehicle, correlated over seconds) puts a
floor of ~0.6 m under the observed relative slot error. If the demonstrations keep the follower
within a few decimetres of its slot (white DART noise at 20 Hz averages out, the start jitter
is corrected within a second or two), the observed slot error is mostly that noise, uncorrelated with the expert's correction: an
imitator then learns a slot gain near zero (slope ~0.2 for the expert's 1.2 /s), holds
formation in the env by copying the master's command, and on JSBSim drifts off until the
master is out of radio range (follower `back` of spiral_5 lost at 300 m). The slope of the
expert's correction (label minus the broadcast master command) on the observed slot error is
what an imitator can learn at best; it must be most of the expert's gain.
"""

from __future__ import annotations

import numpy as np

from fieldbci.learning.demos import Demos, generate_demos
from fieldbci.learning.env import EnvConfig, FormationEnv
from fieldbci.learning.expert import rollout_expert
from fieldbci.mission import Mission
from fieldbci.mission.formation import KP_SLOT_PER_S


def _correction_slope(demos: Demos) -> float:
    """Least-squares slope (1/s) of the expert's horizontal correction on the observed slot error."""
    obs = demos.obs.reshape(-1, demos.obs_dim)
    act = demos.act.reshape(-1, 3)
    has = obs[:, 13] > 0.5  # has_broadcast
    x = obs[has, 0:2].astype(np.float64)  # observed slot error N, E
    y = act[has, 0:2].astype(np.float64) - obs[has, 6:8]  # expert label minus the master's command
    return float((x * y).sum() / (x * x).sum())


def test_demos_show_the_slot_correction_above_navigation_noise(tiny: Mission) -> None:
    cfg = EnvConfig(n_envs=1, horizon_steps=200)
    # What `fieldbci train --demo-noise 1.0` records (default start jitter, correlated DART noise).
    demos = generate_demos(tiny, 16, env_config=cfg, seed=3, noise_std_mps=1.0)
    slope = _correction_slope(demos)
    assert slope > 0.6 * KP_SLOT_PER_S, f"correction slope {slope:.2f} /s of the expert's {KP_SLOT_PER_S}"
    # The pipeline before the fix (white noise, as `--demo-noise 0.5` was): the correction drowns.
    old = EnvConfig(n_envs=1, horizon_steps=200)
    old_demos = generate_demos(tiny, 16, env_config=old, seed=3, noise_std_mps=0.5, noise_tau_s=0.0)
    assert _correction_slope(old_demos) < 0.4 * KP_SLOT_PER_S


def test_dart_noise_is_correlated_with_its_stationary_std(tiny: Mission) -> None:
    """The executed perturbation keeps its std and stays correlated over `noise_tau_s`: the
    follower is displaced by metres, not centimetres."""
    cfg = EnvConfig(n_envs=8, horizon_steps=200, start_offslot_std_m=0.0, seed=2)
    ro = rollout_expert(FormationEnv(tiny, cfg), noise_std_mps=1.0, noise_tau_s=1.0)
    white = rollout_expert(FormationEnv(tiny, cfg), noise_std_mps=1.0, noise_tau_s=0.0)
    late = slice(100, None)  # after the start transient
    # Correlated noise of the same std moves the follower much further from its slot.
    assert float(ro.slot_error_m[:, late].mean()) > 3.0 * float(white.slot_error_m[:, late].mean())
    assert float(ro.slot_error_m[:, late].mean()) > 0.5
