"""Belief-Correlated Imitation (BCI), Algorithm 1 of the paper, on the formation POMDP.

Per follower i (decentralised where the paper has an index i):

* belief ``b_t = B_psi(b_{t-1}, o_t, a_{t-1})``: the GRU of `BeliefActor` over the encoded
  observation and the previous action; Gaussian policy ``pi_theta(a | b_t)`` on it. One
  actor (belief included) is shared by every follower: they differ by the slot offset they
  observe, so parameter sharing costs nothing and gives N times the data;
* discriminator ``D_omega_i(b, a)``, one per follower (`gail_common.Discriminators`), on the
  belief and the action. ``D`` is the probability of "agent" (eq. 1/14); the discriminator
  ascends ``E_agent[log D] + E_expert[log(1 - D)]`` (line 5) and the policy's TRPO reward is
  ``r = -log D(b, a)`` (the cost ``log D*`` of eq. 15, negated so that TRPO ascends it);
  overfitting is held back by soft labels and a gradient penalty;
* belief trained jointly through the imitation objective (eqs. 16-17, line 6): the policy
  term flows into psi because the TRPO step optimises the whole actor, belief included, and
  recomputes log-probabilities, KL and Fisher products through the same unroll over the
  stored sequences (truncated BPTT chunks started from the stored hidden states); the
  discriminator terms flow into psi by a separate Adam step on ``adv_belief_weight *
  (E_agent[log D(B_psi(h), a)] + E_expert[log(1 - D(B_psi(h_E), a_E))])`` (psi descends
  the objective omega ascends), with expert beliefs made by running the expert's (o, a)
  sequences through the same B_psi;
* belief regularisers (eqs. 18-21, lines 7-8): forward (predict the next ``k`` normalised
  observations from ``b_t``), backward (reconstruct the previous ``k``), both MSE on the
  agent's rollouts; action-oriented: the variational lower bound ``L_I = E[log Q_phi_i(a_E |
  a_G)] + H(a_E) <= I(a_E; a_G)`` on expert belief trajectories, with ``a_G`` the policy mean
  at the expert's belief and ``Q_phi_i`` a per-follower Gaussian trained by Adam (line 7).
  psi minimises ``z1 L+ + z2 L- - z3 L_I`` (eq. 21: the MI bound is maximised, the MSEs
  minimised; ``H(a_E)`` does not depend on psi and is reported only). The prediction heads
  are shared by the followers like the belief they read;
* TRPO policy step (eq. 22, line 9): `fieldbci.learning.trpo.trpo_step`.

Departures from the paper, each switchable: the belief update (lines 6-8) is an Adam step
outside TRPO, so it is held to its own trust region (``aux_max_kl``: the step is halved
until the policy's mean KL on the rollout stays within it, else undone), because
unconstrained Adam steps on the regularisers undid a warm-started policy in a few
iterations; a BC warm start (``bc_warmstart_steps``) and optional BC anchor steps during
adversarial training (``bc_reg_steps``, off by default) come from `gail_common`.

Every term is switchable for ablations: a weight of 0 (``zeta_forward``, ``zeta_backward``,
``zeta_mi``, ``adv_belief_weight``, ``gp_weight``), ``policy_grad_into_belief``,
``soft_labels`` and ``bc_warmstart_steps`` (0 = no behaviour-cloning warm start).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import ClassVar

import torch
import torch.nn.functional as F
from pydantic import model_validator
from torch import nn

from fieldbci.learning.algos import register_trainer
from fieldbci.learning.algos.gail_common import (
    AdversarialTrainer,
    GailConfig,
    PerFollowerMlp,
    Rollout,
    columns_to_followers,
)
from fieldbci.learning.nets import BeliefActor
from fieldbci.learning.trpo import gaussian_log_prob


class BciConfig(GailConfig):
    """BCI's fields on top of `GailConfig` (TRPO, discriminator, BC warm start)."""

    belief_dim: int = 64
    """Units of the GRU belief b_t (BMIL uses 256; 64 keeps two CPU cores busy enough)."""
    hidden: int = 64
    """Units of the observation encoder and of the policy head."""
    obs_skip: bool = False
    """The policy head also reads the encoded current observation beside the belief
    (`BeliefActor`'s `obs_skip`; the shipped family policies use it)."""
    prev_action_input: bool = True
    """The belief reads the previous action (`BeliefActor`'s `prev_action_input`); off, it is
    built from the observations alone (no copycat shortcut to learn)."""
    k_steps: int = 5
    """Horizon k of the forward and backward observation predictors (eqs. 18-19)."""
    zeta_forward: float = 0.2
    """z1: weight of the forward prediction loss L+ (0 switches it off)."""
    zeta_backward: float = 0.2
    """z2: weight of the backward prediction loss L- (0 switches it off)."""
    zeta_mi: float = 0.2
    """z3: weight of the action-oriented MI bound L_I (0 switches it off)."""
    adv_belief_weight: float = 0.2
    """Weight of the discriminator terms of eq. 17 in the belief's update (0 = off)."""
    policy_grad_into_belief: bool = True
    """The TRPO step also moves the belief (eq. 17's policy term); False: head and log-std only."""
    aux_lr: float = 1e-3
    """Adam learning rate of the belief (psi) and the prediction heads in the belief update."""
    aux_steps: int = 2
    """Belief-update Adam steps per iteration."""
    aux_max_kl: float = 0.005
    """Trust region of the belief update: mean KL of the policy before/after it (0 = none)."""
    aux_env_fraction: float = 0.25
    """Fraction of the rollout's environments (all their followers) used by the belief update."""
    q_lr: float = 1e-3
    """Adam learning rate of Q_phi (line 7)."""
    q_hidden: int = 32
    """Hidden units of each follower's Q_phi."""
    expert_seqs: int = 8
    """Expert sequences per follower unrolled through the belief, per use."""
    head_hidden: int = 64
    """Hidden units of the forward/backward prediction heads."""
    bc_prev_action_noise_mps: float = 1.0
    """Std of noise on the previous-action input during behaviour cloning (m/s; 0 = none)."""

    @model_validator(mode="after")
    def _check_bci(self) -> BciConfig:
        if self.k_steps < 1:
            raise ValueError(f"k_steps must be >= 1, got {self.k_steps}")
        for name in ("zeta_forward", "zeta_backward", "zeta_mi", "adv_belief_weight"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0")
        if not 0.0 < self.aux_env_fraction <= 1.0:
            raise ValueError("aux_env_fraction must be in (0, 1]")
        return self


def chunked_unroll(
    actor: BeliefActor,
    obs: torch.Tensor,
    prev_action: torch.Tensor,
    h_in: torch.Tensor,
    starts: torch.Tensor,
    chunk: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Recompute ``(means (T, B, 3), beliefs (T, B, H))`` of stored sequences.

    The rollout ``(T, B)`` is cut into chunks of ``chunk`` steps; each chunk starts from the
    hidden state stored at its first step (truncated BPTT: gradients do not cross chunks),
    so at the rollout's parameters this reproduces exactly the policy that acted. Chunks
    are unrolled side by side as one batch; an episode start inside a chunk resets the belief.
    """
    t_len, b = obs.shape[:2]
    if t_len % chunk:
        raise ValueError(f"chunk {chunk} does not divide the rollout length {t_len}")
    n_chunks = t_len // chunk

    def to_chunks(x: torch.Tensor) -> torch.Tensor:
        y = x.reshape(n_chunks, chunk, b, *x.shape[2:]).movedim(0, 1)
        return y.reshape(chunk, n_chunks * b, *x.shape[2:])

    def from_chunks(x: torch.Tensor) -> torch.Tensor:
        y = x.reshape(chunk, n_chunks, b, *x.shape[2:]).movedim(1, 0)
        return y.reshape(t_len, b, *x.shape[2:])

    o, p = to_chunks(obs), to_chunks(prev_action)
    h0 = h_in[0::chunk].reshape(n_chunks * b, -1)
    inner_starts = to_chunks(starts)[1:]
    if not bool(inner_starts.any()):
        means, beliefs = actor.unroll(o, p, h0)
        return from_chunks(means), from_chunks(beliefs)
    # Episodes end inside a chunk: step through, resetting where a new one begins.
    h = h0
    mean_l, bel_l = [], []
    st = to_chunks(starts)
    for j in range(chunk):
        if j > 0:
            h = torch.where(st[j][:, None], torch.zeros_like(h), h)
        m, h = actor.step(o[j], p[j], h)
        mean_l.append(m)
        bel_l.append(h)
    return from_chunks(torch.stack(mean_l)), from_chunks(torch.stack(bel_l))


def expert_unroll(
    actor: BeliefActor, obs: torch.Tensor, act: torch.Tensor, chunk: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Expert beliefs: run demonstrations ``obs (M, T, D)``, ``act (M, T, 3)`` through the
    belief from a zero state, the previous action being the expert's own (0 at the start);
    truncated BPTT every ``chunk`` steps. Returns time-major ``(means, beliefs)``."""
    o = obs.transpose(0, 1)
    a = act.transpose(0, 1)
    prev = torch.cat([torch.zeros_like(a[:1]), a[:-1]], dim=0)
    h = actor.initial_state(o.shape[1])
    mean_l, bel_l = [], []
    for s in range(0, o.shape[0], chunk):
        m, bel = actor.unroll(o[s : s + chunk], prev[s : s + chunk], h.detach())
        mean_l.append(m)
        bel_l.append(bel)
        h = bel[-1]
    return torch.cat(mean_l), torch.cat(bel_l)


class _PredictionHead(nn.Module):
    """b_t -> k normalised observations (forward or backward regulariser)."""

    def __init__(self, belief_dim: int, hidden: int, k: int, obs_dim: int) -> None:
        super().__init__()
        self.k, self.obs_dim = k, obs_dim
        self.net = nn.Sequential(nn.Linear(belief_dim, hidden), nn.Tanh(), nn.Linear(hidden, k * obs_dim))

    def forward(self, b: torch.Tensor) -> torch.Tensor:
        return self.net(b).reshape(*b.shape[:-1], self.k, self.obs_dim)


def prediction_loss(
    pred: torch.Tensor, target: torch.Tensor, starts: torch.Tensor, direction: int
) -> torch.Tensor:
    """MSE of k-step predictions ``pred (T, B, k, D)`` of ``target (T, B, D)``.

    ``direction`` +1: ``pred[t, :, j]`` predicts ``target[t + j + 1]``; -1: ``target[t - j - 1]``.
    Only targets inside the rollout and inside the same episode count.
    """
    t_len = target.shape[0]
    episode = torch.cumsum(starts.long(), dim=0)
    total = pred.new_zeros(())
    count = 0
    for j in range(pred.shape[2]):
        d = j + 1
        if d >= t_len:
            break
        if direction > 0:
            p, y = pred[: t_len - d, :, j], target[d:]
            same = episode[: t_len - d] == episode[d:]
        else:
            p, y = pred[d:, :, j], target[: t_len - d]
            same = episode[d:] == episode[: t_len - d]
        err = (p - y).pow(2).mean(-1)
        total = total + (err * same).sum()
        count += int(same.sum())
    return total / max(count, 1)


@register_trainer("bci")
class BciTrainer(AdversarialTrainer):
    """BCI: GRU belief, per-follower D_omega_i(b, a), belief regularisers, TRPO (Algorithm 1)."""

    config_cls: ClassVar[type[GailConfig]] = BciConfig
    algo: ClassVar[str] = "bci"
    config: BciConfig
    actor: BeliefActor

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        cfg, d = self.config, int(self.env.obs_dim)
        self.fwd_head = _PredictionHead(cfg.belief_dim, cfg.head_hidden, cfg.k_steps, d)
        self.bwd_head = _PredictionHead(cfg.belief_dim, cfg.head_hidden, cfg.k_steps, d)
        self.q_net = PerFollowerMlp(self.n_followers, 3, cfg.q_hidden, 3)
        self.q_log_std = nn.Parameter(torch.zeros(self.n_followers, 1, 3))
        self.q_opt = torch.optim.Adam([*self.q_net.parameters(), self.q_log_std], lr=cfg.q_lr)
        self.belief_params = [*self.actor.encoder.parameters(), *self.actor.gru.parameters()]
        self.aux_opt = torch.optim.Adam(
            [*self.belief_params, *self.fwd_head.parameters(), *self.bwd_head.parameters()],
            lr=cfg.aux_lr,
        )
        # H(a_E): entropy of a Gaussian fitted to each follower's expert actions (nats);
        # constant in psi, reported so that L_I reads as the bound of eq. 20.
        ent = []
        for rows in self.demo_rows:
            a = self.demo_act[rows].reshape(-1, 3).double()
            cov = torch.cov(a.T) + 1e-6 * torch.eye(3, dtype=torch.float64)
            ent.append(0.5 * float(torch.logdet(2.0 * math.pi * math.e * cov)))
        self.expert_action_entropy = float(sum(ent) / len(ent))

    # ------------------------------------------------------------ hooks of the loop
    def _make_actor(self) -> BeliefActor:
        cfg = self.config
        return BeliefActor(
            self.env.obs_dim, 3, belief_dim=cfg.belief_dim, hidden=cfg.hidden,
            init_log_std=cfg.init_log_std, obs_skip=cfg.obs_skip,
            prev_action_input=cfg.prev_action_input,
        )

    def _initial_hidden(self, batch: int) -> torch.Tensor:
        return self.actor.initial_state(batch)

    def _disc_feat_dim(self) -> int:
        return self.config.belief_dim

    def _value_dim(self) -> int:
        return int(self.env.obs_dim) + self.config.belief_dim

    def _policy_step_fn(
        self, obs: torch.Tensor, prev: torch.Tensor, h: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        assert h is not None
        return self.actor.step(obs, prev, h)

    def _value_inputs(self, obs: torch.Tensor, belief: torch.Tensor | None) -> torch.Tensor:
        assert belief is not None
        return torch.cat([self.actor.obs_norm(obs), belief.detach()], dim=-1)

    def _agent_disc_inputs(self, ro: Rollout) -> tuple[torch.Tensor, torch.Tensor]:
        assert ro.belief is not None
        n = self.n_followers
        return columns_to_followers(ro.belief, n), columns_to_followers(ro.actions, n)

    def _sample_expert_rows(self) -> torch.Tensor:
        """``(N, expert_seqs)`` demonstration rows, follower by follower."""
        k = self.config.expert_seqs
        return torch.stack([
            rows[torch.randint(0, rows.numel(), (k,), generator=self.gen)]
            for rows in self.demo_rows
        ])

    def _expert_beliefs(self, rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Expert ``(means, beliefs, actions)`` per follower: ``(N, T*k, .)``."""
        n, k = rows.shape
        flat = rows.reshape(-1)
        means, beliefs = expert_unroll(
            self.actor, self.demo_obs[flat], self.demo_act[flat], self.config.bptt_chunk
        )
        act = self.demo_act[flat].transpose(0, 1)  # (T, n*k, 3)

        def per_follower(x: torch.Tensor) -> torch.Tensor:
            t = x.shape[0]
            return x.reshape(t, n, k, x.shape[-1]).movedim(1, 0).reshape(n, t * k, x.shape[-1])

        return per_follower(means), per_follower(beliefs), per_follower(act)

    def _expert_disc_inputs(self, n_per_follower: int) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            _, beliefs, act = self._expert_beliefs(self._sample_expert_rows())
        idx = torch.randint(0, beliefs.shape[1], (n_per_follower,), generator=self.gen)
        return beliefs[:, idx], act[:, idx]

    def _dist_fn(
        self, ro: Rollout, cols: torch.Tensor | None
    ) -> Callable[[], tuple[torch.Tensor, torch.Tensor]]:
        assert ro.h_in is not None
        sel = slice(None) if cols is None else cols
        obs, prev, h_in, starts = ro.obs[:, sel], ro.prev_action[:, sel], ro.h_in[:, sel], ro.starts[:, sel]
        chunk = self.config.bptt_chunk

        def dist() -> tuple[torch.Tensor, torch.Tensor]:
            means, _ = chunked_unroll(self.actor, obs, prev, h_in, starts, chunk)
            return means, self.actor.log_std

        return dist

    def policy_params(self) -> list[nn.Parameter]:
        """Parameters the TRPO step moves: the whole actor, or head and log-std only."""
        if self.config.policy_grad_into_belief:
            return list(self.actor.parameters())
        return [*self.actor.head.parameters(), self.actor.log_std]

    # ------------------------------------------------------------ belief update
    def belief_losses(self, ro: Rollout) -> dict[str, torch.Tensor]:
        """The belief's loss terms on (a part of) this rollout and fresh expert sequences.

        Returns a dict of scalar tensors with graphs into psi: ``forward`` (L+), ``backward``
        (L-), ``mi_logq`` (E log Q_phi(a_E | a_G)), ``adv`` (eq. 16's objective for psi),
        plus ``q_loss`` (Q_phi's own loss with a_G detached, for line 7).
        """
        cfg = self.config
        assert ro.h_in is not None
        n, e = self.n_followers, self.n_envs
        n_env = max(1, int(round(e * cfg.aux_env_fraction)))
        envs = torch.randperm(e, generator=self.gen)[:n_env]
        cols = (envs[:, None] * n + torch.arange(n)[None, :]).reshape(-1)
        out: dict[str, torch.Tensor] = {}
        need_agent = cfg.zeta_forward > 0 or cfg.zeta_backward > 0 or cfg.adv_belief_weight > 0
        if need_agent:
            _, beliefs = chunked_unroll(
                self.actor, ro.obs[:, cols], ro.prev_action[:, cols], ro.h_in[:, cols],
                ro.starts[:, cols], cfg.bptt_chunk,
            )
            target = self._prediction_target(ro.obs[:, cols])
            starts = ro.starts[:, cols]
            out["forward"] = prediction_loss(self.fwd_head(beliefs), target, starts, +1)
            out["backward"] = prediction_loss(self.bwd_head(beliefs), target, starts, -1)
            if cfg.adv_belief_weight > 0:
                fa = columns_to_followers(beliefs, n)
                aa = columns_to_followers(ro.actions[:, cols], n)
        need_expert = cfg.zeta_mi > 0 or cfg.adv_belief_weight > 0
        if need_expert:
            means_e, beliefs_e, act_e = self._expert_beliefs(self._sample_expert_rows())
            q_mean = self.q_net(means_e)
            log_q = gaussian_log_prob(q_mean, self.q_log_std, act_e)
            out["mi_logq"] = log_q.mean()
            q_mean_d = self.q_net(means_e.detach())
            out["q_loss"] = -gaussian_log_prob(q_mean_d, self.q_log_std, act_e).mean()
            if cfg.adv_belief_weight > 0:
                la = self.disc.logits(fa, aa)
                le = self.disc.logits(beliefs_e, act_e)
                # E_agent[log D] + E_expert[log(1 - D)], with log D = -softplus(-logit).
                out["adv"] = -F.softplus(-la).mean() - F.softplus(le).mean()
        return out

    def _prediction_target(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations standardised for the prediction losses. The actor's normaliser floors
        the variance at 1e-4, so a feature constant in the demonstrations (e.g.
        `has_broadcast`) would dominate the MSE wherever the agent's differs; a unit floor
        keeps every feature's error on the scale of the feature itself."""
        norm = self.actor.obs_norm
        return ((obs - norm.mean) / torch.sqrt(norm.var + 1.0)).detach()

    def _policy_means(self, ro: Rollout, cols: torch.Tensor) -> torch.Tensor:
        assert ro.h_in is not None
        means, _ = chunked_unroll(
            self.actor, ro.obs[:, cols], ro.prev_action[:, cols], ro.h_in[:, cols],
            ro.starts[:, cols], self.config.bptt_chunk,
        )
        return means

    def _after_policy_step(self, ro: Rollout) -> dict[str, float]:
        cfg = self.config
        figures: dict[str, float] = {}
        if cfg.aux_steps <= 0:
            return figures
        # The belief update moves psi outside TRPO; hold it to the same trust region: after
        # each Adam step, the policy's mean KL on a part of the rollout must stay within
        # `aux_max_kl` of the policy before the belief update, else the step is halved
        # (and finally undone). Without this, a few Adam steps on the regularisers undo what
        # imitation learned.
        from fieldbci.learning.trpo import flat_params, gaussian_kl, set_flat_params

        b = ro.obs.shape[1]
        ref_cols = torch.randperm(b, generator=self.gen)[: max(1, int(round(b * cfg.trpo.fvp_fraction)))]
        with torch.no_grad():
            ref_means = self._policy_means(ro, ref_cols)
        log_std = self.actor.log_std.detach()
        shrinks = 0
        for _ in range(cfg.aux_steps):
            before = flat_params(self.belief_params)
            terms = self.belief_losses(ro)
            loss = torch.zeros(())
            if "forward" in terms and cfg.zeta_forward > 0:
                loss = loss + cfg.zeta_forward * terms["forward"]
            if "backward" in terms and cfg.zeta_backward > 0:
                loss = loss + cfg.zeta_backward * terms["backward"]
            if "mi_logq" in terms and cfg.zeta_mi > 0:
                loss = loss - cfg.zeta_mi * terms["mi_logq"]
            if "adv" in terms:
                loss = loss + cfg.adv_belief_weight * terms["adv"]
            # Both backward passes before either step: Q_phi's step would otherwise change
            # weights the belief's graph still needs.
            q_params = [*self.q_net.parameters(), self.q_log_std]
            if "q_loss" in terms:
                # Line 7: Q_phi ascends E log Q(a_E | a_G) with Adam (a_G held fixed).
                self.q_opt.zero_grad()
                terms["q_loss"].backward(inputs=q_params)
            if loss.requires_grad:
                # Line 8 (and eq. 17's discriminator terms): only psi and the heads move.
                self.aux_opt.zero_grad()
                params = [*self.belief_params, *self.fwd_head.parameters(), *self.bwd_head.parameters()]
                loss.backward(inputs=params)
                self.aux_opt.step()
            if "q_loss" in terms:
                self.q_opt.step()
            if cfg.aux_max_kl > 0 and loss.requires_grad:
                after = flat_params(self.belief_params)
                frac = 1.0
                for _ in range(6):
                    set_flat_params(self.belief_params, before + frac * (after - before))
                    with torch.no_grad():
                        kl = float(gaussian_kl(ref_means, log_std, self._policy_means(ro, ref_cols), log_std).mean())
                    if kl <= cfg.aux_max_kl:
                        break
                    frac *= 0.5
                    shrinks += 1
                else:
                    set_flat_params(self.belief_params, before)
        figures["aux_shrinks"] = float(shrinks)
        for key in ("forward", "backward", "adv"):
            if key in terms:
                figures[f"loss_{key}"] = float(terms[key].detach())
        if "mi_logq" in terms:
            figures["mi_logq"] = float(terms["mi_logq"].detach())
            figures["mi_bound"] = figures["mi_logq"] + self.expert_action_entropy
        return figures

    def _bc_loss(self) -> torch.Tensor:
        """MSE of the policy mean through the belief on a batch of expert windows."""
        cfg = self.config
        m, t_len = self.demo_obs.shape[:2]
        w = min(cfg.bc_window, t_len)
        rows = torch.randint(0, m, (cfg.bc_batch,), generator=self.gen)
        start = torch.randint(0, t_len - w + 1, (cfg.bc_batch,), generator=self.gen)
        t_idx = start[:, None] + torch.arange(w)[None, :]
        obs = self.demo_obs[rows[:, None], t_idx]
        act = self.demo_act[rows[:, None], t_idx]
        # The previous action of a window's first step is the expert's (0 at an episode start).
        prev_first = torch.where(
            (start > 0)[:, None], self.demo_act[rows, (start - 1).clamp_min(0)],
            torch.zeros(cfg.bc_batch, 3),
        )
        prev = torch.cat([prev_first[:, None], act[:, :-1]], dim=1)
        if cfg.bc_prev_action_noise_mps > 0:
            # Against the copycat shortcut: consecutive expert actions at 20 Hz are nearly
            # equal, so a belief fed the clean previous action learns to copy it, and then
            # copies its own errors when it flies; noise makes the observation matter.
            prev = prev + cfg.bc_prev_action_noise_mps * torch.randn(prev.shape, generator=self.gen)
        means, _ = self.actor.unroll(
            obs.transpose(0, 1), prev.transpose(0, 1), self.actor.initial_state(cfg.bc_batch)
        )
        return (means - act.transpose(0, 1)).pow(2).sum(-1).mean()
