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


@dataclass(frozen=True)
class ExpertRollout:
    """E episodes of T steps for N followers: what was observed and what the expert did."""

    obs: NDArray[np.float32]  # (E, T, N, obs_dim) observation before each action
    act: NDArray[np.float32]  # (E, T, N, 3) the expert's (clean) action, the label
    hit: NDArray[np.bool_]  # (E, T, N) imitation hit of the executed action
    slot_error_m: NDArray[np.float32]  # (E, T, N) after each step


def rollout_expert(
    env: FormationEnv, n_steps: int | None = None, *, noise_std_mps: float = 0.0,
    rng: np.random.Generator | None = None,
) -> ExpertRollout:
    """Reset `env` and fly the expert for `n_steps` (default: one horizon).

    With `noise_std_mps` > 0 the executed action is the expert's plus Gaussian noise while the
    recorded label stays the clean expert action (DART-style: the demonstrations then cover
    the small recoveries a learner will need).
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
    for t in range(t_steps):
        obs[:, t] = o
        act[:, t] = expert
        executed = expert
        if noise_std_mps > 0.0:
            executed = expert + gen.normal(0.0, noise_std_mps, size=expert.shape).astype(np.float32)
        r = env.step(executed)
        hit[:, t] = r.imitation_hit
        err[:, t] = r.slot_error_m
        o, expert = r.obs, r.expert_action
    return ExpertRollout(obs, act, hit, err)
