"""Networks of the adversarial trainers: per-follower MLPs, the discriminators, the value net.

Discriminator convention (see `gail_common`): ``D = sigmoid(logit)`` is P(agent); the policy's
reward is ``-log D`` (or ``-logit``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn


class PerFollowerMlp(nn.Module):
    """N independent MLPs evaluated in one batched op: input ``(N, S, F)`` -> ``(N, S, out)``.

    Follower i's samples only ever meet follower i's weights (decentralised).
    """

    def __init__(self, n_followers: int, in_dim: int, hidden: int, out_dim: int) -> None:
        super().__init__()
        dims = [in_dim, hidden, hidden, out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for d_in, d_out in zip(dims[:-1], dims[1:], strict=True):
            w = torch.empty(n_followers, d_in, d_out)
            for i in range(n_followers):
                nn.init.orthogonal_(w[i], gain=math.sqrt(2.0) if d_out != out_dim else 1.0)
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(torch.zeros(n_followers, 1, d_out)))
        self.n_followers = n_followers
        self.in_dim = in_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 3 or x.shape[0] != self.n_followers or x.shape[2] != self.in_dim:
            raise ValueError(
                f"PerFollowerMlp expects (N={self.n_followers}, S, {self.in_dim}), "
                f"got {tuple(x.shape)}"
            )
        n_layers = len(self.weights)
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w)
            if k < n_layers - 1:
                x = torch.tanh(x)
        return x


class DiscStats(NamedTuple):
    loss: float
    """Cross-entropy (with soft labels if on) of the last step, before the penalty."""
    gp: float
    accuracy: float
    """Fraction classified right (agent D > 0.5, expert D < 0.5), mean over followers."""
    d_agent: float
    """Mean D on agent samples."""
    d_expert: float


class Discriminators(nn.Module):
    """D_omega_i(x, a) for every follower i; see the module docstring for the convention."""

    def __init__(self, n_followers: int, feat_dim: int, act_dim: int, hidden: int) -> None:
        super().__init__()
        self.net = PerFollowerMlp(n_followers, feat_dim + act_dim, hidden, 1)
        self.n_followers = n_followers

    def logits(self, feats: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``(N, S, F), (N, S, A) -> (N, S)``; sigmoid of it is P(agent)."""
        return self.net(torch.cat([feats, actions], dim=-1)).squeeze(-1)

    def reward(
        self, feats: torch.Tensor, actions: torch.Tensor, clip: float, form: str = "neg_log_d"
    ) -> torch.Tensor:
        """Policy reward ``(N, S)``: ``-log D = softplus(-logit)`` clipped to ``[0, clip]``
        (``form="neg_log_d"``) or ``-logit`` clipped to ``[-clip, clip]`` (``"logit"``)."""
        with torch.no_grad():
            logit = self.logits(feats, actions)
            if form == "logit":
                return (-logit).clamp(-clip, clip)
            return F.softplus(-logit).clamp(0.0, clip)

    def objective(
        self,
        agent: tuple[torch.Tensor, torch.Tensor],
        expert: tuple[torch.Tensor, torch.Tensor],
        *,
        soft_labels: bool,
        gp_weight: float,
        generator: torch.Generator,
    ) -> tuple[torch.Tensor, torch.Tensor, DiscStats]:
        """Discriminator loss to minimise ``(bce, gp, stats)``; BCE keeps the graph of the
        features, so a belief can receive the (negated) adversarial gradient."""
        la = self.logits(*agent)
        le = self.logits(*expert)
        if soft_labels:
            ya = 0.8 + 0.2 * torch.rand(la.shape, generator=generator)
            ye = 0.2 * torch.rand(le.shape, generator=generator)
        else:
            ya, ye = torch.ones_like(la), torch.zeros_like(le)
        bce = 0.5 * (
            F.binary_cross_entropy_with_logits(la, ya)
            + F.binary_cross_entropy_with_logits(le, ye)
        )
        gp = torch.zeros(())
        if gp_weight > 0.0:
            xa = torch.cat([agent[0], agent[1]], -1).detach()
            xe = torch.cat([expert[0], expert[1]], -1).detach()
            s = min(xa.shape[1], xe.shape[1])
            eps = torch.rand(xa.shape[0], s, 1, generator=generator)
            mix = (eps * xa[:, :s] + (1.0 - eps) * xe[:, :s]).requires_grad_(True)
            out = self.net(mix).sum()
            (g,) = torch.autograd.grad(out, mix, create_graph=True)
            gp = gp_weight * (g.norm(dim=-1) - 1.0).pow(2).mean()
        with torch.no_grad():
            acc = 0.5 * ((la > 0).float().mean() + (le < 0).float().mean())
            stats = DiscStats(
                float(bce),
                float(gp),
                float(acc),
                float(torch.sigmoid(la).mean()),
                float(torch.sigmoid(le).mean()),
            )
        return bce, gp, stats


class ValueNet(nn.Module):
    """V(features) for every column; one network shared by the followers like the actor."""

    def __init__(self, in_dim: int, hidden: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(in_dim, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(),
            nn.Linear(hidden, 1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)
