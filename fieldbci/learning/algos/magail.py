"""MAGAIL baseline (Song et al. 2018) on the formation POMDP.

Decentralised: follower i has its own discriminator D_omega_i(o, a) on its (normalised)
observation and action; the actor is one feed-forward Gaussian policy shared by every
follower (they differ by the slot offset they observe), optimised with the same TRPO step as
BCI, with a behaviour-cloning warm start as in MAGAIL's code. No belief: a stale or missing
broadcast is all the policy knows. The critic is shared and sees the follower's own
observation (MAGAIL's centralised critic would see all followers; with parameter sharing and
a fixed formation this adds little and is left out).

Discriminator convention and reward: see `gail_common` (D = P(agent), r = -log D).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import torch

from fieldbci.learning.algos import register_trainer
from fieldbci.learning.algos.gail_common import (
    AdversarialTrainer,
    GailConfig,
    Rollout,
    columns_to_followers,
)
from fieldbci.learning.nets import MlpActor


class MagailConfig(GailConfig):
    """MAGAIL's fields on top of `GailConfig`."""

    actor_hidden: int = 128
    """Units of each of the actor's two hidden layers."""


@register_trainer("magail")
class MagailTrainer(AdversarialTrainer):
    """MAGAIL: per-follower D_omega_i(o, a), shared feed-forward actor, TRPO, BC warm start."""

    config_cls: ClassVar[type[GailConfig]] = MagailConfig
    algo: ClassVar[str] = "magail"
    config: MagailConfig

    def _make_actor(self) -> MlpActor:
        cfg = self.config
        return MlpActor(
            self.env.obs_dim, 3, hidden=(cfg.actor_hidden, cfg.actor_hidden),
            init_log_std=cfg.init_log_std,
        )

    def _disc_feat_dim(self) -> int:
        return int(self.env.obs_dim)

    def _value_dim(self) -> int:
        return int(self.env.obs_dim)

    def _agent_disc_inputs(self, ro: Rollout) -> tuple[torch.Tensor, torch.Tensor]:
        n = self.n_followers
        with torch.no_grad():
            feats = self.actor.obs_norm(ro.obs)
        return columns_to_followers(feats, n), columns_to_followers(ro.actions, n)

    def _expert_disc_inputs(self, n_per_follower: int) -> tuple[torch.Tensor, torch.Tensor]:
        t_len = self.demo_obs.shape[1]
        feats, acts = [], []
        for rows in self.demo_rows:
            r = rows[torch.randint(0, rows.numel(), (n_per_follower,), generator=self.gen)]
            t = torch.randint(0, t_len, (n_per_follower,), generator=self.gen)
            feats.append(self.demo_obs[r, t])
            acts.append(self.demo_act[r, t])
        with torch.no_grad():
            f = self.actor.obs_norm(torch.stack(feats))
        return f, torch.stack(acts)

    def _policy_step_fn(
        self, obs: torch.Tensor, prev: torch.Tensor, h: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        return self.actor(obs), None

    def _value_inputs(self, obs: torch.Tensor, belief: torch.Tensor | None) -> torch.Tensor:
        return self.actor.obs_norm(obs)

    def _dist_fn(
        self, ro: Rollout, cols: torch.Tensor | None
    ) -> Callable[[], tuple[torch.Tensor, torch.Tensor]]:
        obs = ro.obs if cols is None else ro.obs[:, cols]

        def dist() -> tuple[torch.Tensor, torch.Tensor]:
            return self.actor(obs), self.actor.log_std

        return dist

    def _bc_loss(self) -> torch.Tensor:
        """MSE of the mean on a minibatch of expert (o, a) pairs."""
        batch = self.config.bc_batch * 64
        m, t = self.demo_obs.shape[:2]
        rows = torch.randint(0, m, (batch,), generator=self.gen)
        steps = torch.randint(0, t, (batch,), generator=self.gen)
        obs, act = self.demo_obs[rows, steps], self.demo_act[rows, steps]
        return (self.actor(obs) - act).pow(2).sum(-1).mean()
