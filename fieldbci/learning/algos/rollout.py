"""Rollout storage of the adversarial trainers and the (column <-> follower) reshapes.

The rollout is time-major ``(T, B, ...)`` with ``B = E * N`` and column ``e * N + n`` for
environment ``e`` and follower ``n``; per-follower tensors are ``(N, S, ...)``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch


class Rollout(NamedTuple):
    """One iteration's samples, time-major ``(T, B, ...)``, ``B = E * N``."""

    obs: torch.Tensor  # (T, B, D) raw observations
    prev_action: torch.Tensor  # (T, B, 3) action applied before step t (0 at an episode start)
    h_in: torch.Tensor | None  # (T, B, H) recurrent state fed at step t (0 at an episode start)
    belief: torch.Tensor | None  # (T, B, H) belief after consuming obs t
    starts: torch.Tensor  # (T, B) bool, step t is an episode's first
    actions: torch.Tensor  # (T, B, 3) sampled actions
    means: torch.Tensor  # (T, B, 3) policy means that sampled them
    log_std: torch.Tensor  # (3,) log-std that sampled them
    value_in: torch.Tensor  # (T, B, F) value-network inputs at step t
    next_value_in: torch.Tensor  # (T, B, F) value-network inputs of the state after step t
    ends: torch.Tensor  # (T, B) the trajectory is cut after step t (episode end, rollout end)
    expert_action: torch.Tensor  # (T, B, 3) privileged expert at obs t (for figures only)
    hit: torch.Tensor  # (T, B) scorer's imitation hit of the action at t
    slot_error_m: torch.Tensor  # (T, B) distance to the slot after step t


def columns_to_followers(x: torch.Tensor, n_followers: int) -> torch.Tensor:
    """``(T, E*N, ...) -> (N, T*E, ...)``: every follower's samples in its own row."""
    t, b = x.shape[:2]
    e = b // n_followers
    y = x.reshape(t, e, n_followers, *x.shape[2:])
    y = y.movedim(2, 0)
    return y.reshape(n_followers, t * e, *x.shape[2:])


def followers_to_columns(x: torch.Tensor, t: int) -> torch.Tensor:
    """Inverse of `columns_to_followers`: ``(N, T*E, ...) -> (T, E*N, ...)``."""
    n, te = x.shape[:2]
    e = te // t
    y = x.reshape(n, t, e, *x.shape[2:]).movedim(0, 2)
    return y.reshape(t, e * n, *x.shape[2:])


class IterationStats(NamedTuple):
    """Figures of one iteration (also passed to the callback as a dict)."""

    iteration: int
    env_steps: int
    hit_rate: float
    """Fraction of the rollout's follower steps that scored +1 (training-time normalized
    reward, with exploration noise)."""
    mean_hit_rate: float
    """The same for the policy mean (what a deterministic policy would have scored)."""
    slot_error_m: float
    disc_loss: float
    disc_accuracy: float
    reward: float
    kl: float
    trpo_accepted: float
    value_loss: float
    seconds: float


def act_clip(action: torch.Tensor, env: Any) -> torch.Tensor:
    """The action as the env applied it (speed-limited), the recurrent actor's next input."""
    speed = action.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    return action * torch.clamp(env.config.max_speed_mps / speed, max=1.0)
