"""The privileged expert acting in the formation env.

The expert is `fieldbci.mission.formation.expert_follower_velocity` fed with the master's
TRUE state and command and the follower's true position: it never looks through the radio.
The env computes it for every state (`FormationEnv.expert_action`); this module drives the
env with it and records what the followers *observed* while it flew (the demonstrations).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fieldbci.learning.env import FormationEnv

DART_NOISE_TAU_S = 1.0
"""Correlation time of the demonstrations' execution noise (s). White noise at the control
rate averages out within a few steps: it barely moves a follower, so the observed slot error
of the demonstrations is then mostly navigation error (Gauss-Markov, ~0.6 m relative floor),
uncorrelated with the expert's correction, and an imitator learns to ignore its slot error
(regression slope ~0.2 instead of the expert's 1.2 /s; on JSBSim the followers then drift
off and, beyond the radio's few metres of range, lose the master for good). Noise held for
about a second displaces the follower by metres, which the expert visibly corrects."""


@dataclass(frozen=True)
class ExpertRollout:
    """E episodes of T steps for N followers: what was observed and what the expert did."""

    obs: NDArray[np.float32]  # (E, T, N, obs_dim) observation before each action
    act: NDArray[np.float32]  # (E, T, N, 3) the expert's (clean) action, the label
    hit: NDArray[np.bool_]  # (E, T, N) imitation hit of the executed action
    slot_error_m: NDArray[np.float32]  # (E, T, N) after each step


def rollout_expert(
    env: FormationEnv, n_steps: int | None = None, *, noise_std_mps: float = 0.0,
    noise_tau_s: float = DART_NOISE_TAU_S, rng: np.random.Generator | None = None,
) -> ExpertRollout:
    """Reset `env` and fly the expert for `n_steps` (default: one horizon).

    With `noise_std_mps` > 0 the executed action is the expert's plus Gaussian noise while the
    recorded label stays the clean expert action (DART-style: the demonstrations then cover
    the recoveries a learner will need). The noise is a first-order Gauss-Markov process of
    stationary std `noise_std_mps` and correlation time `noise_tau_s` (see `DART_NOISE_TAU_S`;
    `noise_tau_s` <= the control step gives white noise), fresh at each episode start.
    """
    t_steps = env.config.horizon_steps if n_steps is None else int(n_steps)
    gen = rng if rng is not None else np.random.default_rng(env.config.seed + 7919)
    e, n = env.n_envs, env.n_followers
    obs = np.zeros((e, t_steps, n, env.obs_dim), dtype=np.float32)
    act = np.zeros((e, t_steps, n, 3), dtype=np.float32)
    hit = np.zeros((e, t_steps, n), dtype=bool)
    err = np.zeros((e, t_steps, n), dtype=np.float32)
    o = env.reset()
    expert = env.expert_action
    phi = float(np.exp(-env.dt_s / noise_tau_s)) if noise_tau_s > env.dt_s else 0.0
    noise = gen.normal(0.0, noise_std_mps, size=expert.shape) if noise_std_mps > 0.0 else np.zeros(expert.shape)
    for t in range(t_steps):
        obs[:, t] = o
        act[:, t] = expert
        executed = expert
        if noise_std_mps > 0.0:
            if t > 0:
                # Exact discretisation: the stationary std stays `noise_std_mps`.
                fresh = gen.normal(0.0, noise_std_mps, size=expert.shape)
                noise = phi * noise + np.sqrt(1.0 - phi * phi) * fresh
            executed = expert + noise.astype(np.float32)
        r = env.step(executed)
        hit[:, t] = r.imitation_hit
        err[:, t] = r.slot_error_m
        o, expert = r.obs, r.expert_action
        if r.done.any() and noise_std_mps > 0.0:
            noise[r.done] = gen.normal(0.0, noise_std_mps, size=noise[r.done].shape)
    return ExpertRollout(obs, act, hit, err)
