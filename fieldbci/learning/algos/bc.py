"""Behaviour cloning: supervised regression of the expert's actions from the followers' observations.

"bc" trains the feed-forward `MlpActor` on (observation, action) pairs; "bc_rnn" trains the
recurrent `BeliefActor` on whole demonstration sequences (optionally random windows with a
burn-in of the belief) with truncated backpropagation through time, the previous action being the expert's previous action (noised in training so
the belief cannot just copy it: the "copycat" shortcut of recurrent BC). BC never learns
from interaction; its env steps are spent only on the per-iteration evaluation rollout,
which is what `total_env_steps` budgets.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import torch
from pydantic import Field, model_validator
from torch import nn

from fieldbci.learning.algos import Callback, register_trainer
from fieldbci.learning.config import LearnerConfig, parse_config
from fieldbci.learning.demos import Demos
from fieldbci.learning.env import FormationEnv
from fieldbci.learning.nets import BeliefActor, MlpActor
from fieldbci.learning.policy import evaluate_actor

log = logging.getLogger(__name__)


class BCConfig(LearnerConfig):
    """Behaviour-cloning hyper-parameters (override any field through `config`)."""

    lr: float = 1e-3
    """Adam learning rate."""
    batch_size: int = 512
    """Samples per update (bc) or sequences per update (bc_rnn)."""
    updates_per_iter: int = 200
    """Gradient updates between two evaluation rollouts."""
    hidden: tuple[int, ...] = Field((128, 128), strict=False)
    """Hidden layer sizes of the MLP actor (bc)."""
    belief_dim: int = 128
    """GRU belief size (bc_rnn)."""
    rnn_hidden: int = 128
    """Encoder and head width (bc_rnn)."""
    obs_skip: bool = False
    """bc_rnn: the head also reads the encoded current observation (`BeliefActor.obs_skip`)."""
    tbptt_steps: int = 50
    """Truncation length of backpropagation through time (bc_rnn)."""
    rnn_batch_sequences: int = 32
    """Sequences per update (bc_rnn)."""
    rnn_window_steps: int = 0
    """Length of random demonstration windows to train on (bc_rnn); 0: whole sequences. On
    spiral_5, 100-step windows fit the demos as well but drift in closed loop over a 400-step
    episode (slot error 13 m vs 1.8 m with whole sequences): keep whole sequences."""
    rnn_burn_in_steps: int = 20
    """Steps unrolled without loss before a window that does not start an episode, so the
    belief is warm where the loss starts (R2D2's burn-in; bc_rnn)."""
    prev_action_noise_mps: float = 0.5
    """Std of noise on the previous action fed to the belief in training (bc_rnn)."""
    eval_steps: int = 0
    """Steps of the evaluation rollout per iteration (0: one horizon)."""
    max_iters: int = 1_000_000
    """Hard cap on iterations."""

    @model_validator(mode="after")
    def _check_bc(self) -> BCConfig:
        if self.lr <= 0.0 or self.batch_size < 1 or self.updates_per_iter < 1 or self.tbptt_steps < 1:
            raise ValueError("lr must be > 0; batch_size, updates_per_iter and tbptt_steps >= 1")
        if self.rnn_batch_sequences < 1 or self.rnn_window_steps < 0 or self.rnn_burn_in_steps < 0:
            raise ValueError("rnn_batch_sequences must be >= 1, rnn_window_steps and rnn_burn_in_steps >= 0")
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ValueError("hidden must list positive layer sizes")
        return self


class _BCBase:
    """Shared loop: updates on the demonstrations, then an evaluation rollout."""

    algo = "bc"
    config_cls = BCConfig
    recurrent = False
    actor: Any

    def __init__(self, *, env: FormationEnv, demos: Demos, config: dict[str, Any], seed: int) -> None:
        if demos.obs_dim != env.obs_dim:
            raise ValueError(f"demos obs_dim {demos.obs_dim} != env obs_dim {env.obs_dim}")
        self.env, self.demos, self.seed = env, demos, seed
        self.cfg: BCConfig = parse_config(BCConfig, config, name=f"{self.algo} config")
        torch.manual_seed(seed)
        self.gen = torch.Generator().manual_seed(seed)
        self.actor = self._make_actor()
        self.obs = torch.from_numpy(demos.obs)  # (M, T, D)
        self.act = torch.from_numpy(demos.act)  # (M, T, 3)
        self.actor.obs_norm.update(self.obs)
        self.opt = torch.optim.Adam(self.actor.parameters(), lr=self.cfg.lr)
        self.history: list[dict[str, float]] = []
        self.env_steps = 0

    def _make_actor(self) -> nn.Module:
        raise NotImplementedError

    def _update(self) -> float:
        raise NotImplementedError

    def config_dict(self) -> dict[str, Any]:
        return self.cfg.model_dump()

    def train(self, total_env_steps: int, callback: Callback | None = None) -> None:
        c, env = self.cfg, self.env
        horizon = c.eval_steps or env.config.horizon_steps
        it = 0
        while it < c.max_iters and (it == 0 or self.env_steps < total_env_steps):
            losses = [self._update() for _ in range(c.updates_per_iter)]
            remaining = max(total_env_steps - self.env_steps, env.n_envs)
            n_steps = max(1, min(horizon, remaining // env.n_envs))
            figs = evaluate_actor(self.actor, env, n_steps)
            self.env_steps += n_steps * env.n_envs
            it += 1
            figs.update(
                iteration=float(it), env_steps=float(self.env_steps), bc_loss=float(np.mean(losses)),
                bc_loss_first=float(losses[0]), bc_loss_last=float(losses[-1]),
            )
            self.history.append(figs)
            if callback is not None:
                callback(figs)


@register_trainer("bc")
class BCTrainer(_BCBase):
    """Feed-forward BC: MSE between the actor's mean and the expert's action, per sample."""

    def _make_actor(self) -> nn.Module:
        return MlpActor(self.env.obs_dim, 3, hidden=self.cfg.hidden)

    def _update(self) -> float:
        m, t = self.obs.shape[:2]
        k = self.cfg.batch_size
        i = torch.randint(0, m, (k,), generator=self.gen)
        j = torch.randint(0, t, (k,), generator=self.gen)
        loss = (self.actor(self.obs[i, j]) - self.act[i, j]).pow(2).sum(-1).mean()
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        return float(loss.detach())


@register_trainer("bc_rnn")
class BCRNNTrainer(_BCBase):
    algo = "bc_rnn"
    """Recurrent BC: the belief actor unrolled over whole demonstration sequences."""

    recurrent = True

    def _make_actor(self) -> nn.Module:
        return BeliefActor(self.env.obs_dim, 3, belief_dim=self.cfg.belief_dim, hidden=self.cfg.rnn_hidden,
                           obs_skip=self.cfg.obs_skip)

    def _update(self) -> float:
        c = self.cfg
        m, t_all = self.obs.shape[:2]
        b = min(c.rnn_batch_sequences, m)
        idx = torch.randint(0, m, (b,), generator=self.gen)
        win = t_all if c.rnn_window_steps <= 0 else min(c.rnn_window_steps, t_all)
        start = int(torch.randint(0, t_all - win + 1, (1,), generator=self.gen))
        burn = min(c.rnn_burn_in_steps, start)
        sl = slice(start - burn, start + win)
        act_full = self.act[idx].transpose(0, 1)  # (T, B, 3)
        prev_full = torch.cat([torch.zeros_like(act_full[:1]), act_full[:-1]], dim=0)
        obs = self.obs[idx].transpose(0, 1)[sl]  # (burn + win, B, D)
        act, prev = act_full[sl], prev_full[sl]
        if c.prev_action_noise_mps > 0:
            prev = prev + c.prev_action_noise_mps * torch.randn(prev.shape, generator=self.gen)
        h = self.actor.initial_state(b)
        if burn:
            with torch.no_grad():
                _, bel = self.actor.unroll(obs[:burn], prev[:burn], h)
            h = bel[-1]
        total = 0.0
        t = burn + win
        self.opt.zero_grad()
        for s in range(burn, t, c.tbptt_steps):
            e = min(t, s + c.tbptt_steps)
            means, beliefs = self.actor.unroll(obs[s:e], prev[s:e], h)
            loss = (means - act[s:e]).pow(2).sum(-1).mean() * (e - s) / win
            loss.backward()
            total += float(loss.detach())
            h = beliefs[-1].detach()
        self.opt.step()
        return total
