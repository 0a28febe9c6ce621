"""The adversarial imitation loop shared by BCI and MAGAIL, written once.

Each iteration (Algorithm 1 of the paper, lines 3-9):

1. roll the shared actor out in the vectorised `FormationEnv` for `rollout_steps` control
   steps (every (environment, follower) pair is one column of the batch);
2. update every follower's discriminator D_omega_i on the follower's own agent samples
   against expert samples of the same follower (decentralised: one discriminator per
   follower, no parameters shared between followers);
3. rewards from the updated discriminators, GAE, the TRPO policy step, value regression;
4. algorithm-specific extra updates (BCI's belief terms) through `_after_policy_step`.

Discriminator convention and reward (the paper's eqs. 1, 14-16)
---------------------------------------------------------------
``D(x, a) = sigmoid(logit(x, a))`` is the probability that ``(x, a)`` came from the AGENT
(the imitating follower), as in the paper's eq. (1)/(14): the discriminator maximises
``E_agent[log D] + E_expert[log(1 - D)]``, i.e. minimises binary cross-entropy with label 1
for agent samples and 0 for expert samples. The policy minimises the same objective, i.e. the
cost ``log D(x, a)`` of its own samples (eq. 15 writes the policy gradient of this cost with
``r = log D*``, to be *descended*). TRPO ascends, so its reward is the negated cost::

    r(x, a) = -log D(x, a) = -log sigmoid(logit) = softplus(-logit)  >= 0,

large where the discriminator believes the sample is expert's. Episodes have a fixed horizon
with no early termination, so a strictly positive reward gives no "survive longer" bias
(the known GAIL pitfall applies only when episodes can end early).

Against discriminator overfitting: soft labels (agent ~ U(0.8, 1), expert ~ U(0, 0.2)) and
a gradient penalty ``gp_weight * (||grad_{x,a} logit||_2 - 1)^2`` on random interpolates of
expert and agent samples; both switchable.

Modules: `gail_config` (the config), `gail_nets` (discriminators, value net), `rollout`
(storage, reshapes); this one holds the loop.

Shapes: the rollout is time-major ``(T, B, ...)`` with ``B = E * N`` and column ``e * N + n``
for environment ``e`` and follower ``n``. Per-follower tensors are ``(N, S, ...)``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from fieldbci.errors import FieldbciError
from fieldbci.learning.algos.gail_config import REWARD_FORMS, GailConfig
from fieldbci.learning.algos.gail_nets import Discriminators, DiscStats, PerFollowerMlp, ValueNet
from fieldbci.learning.algos.rollout import (
    IterationStats,
    Rollout,
    act_clip,
    columns_to_followers,
    followers_to_columns,
)
from fieldbci.learning.config import parse_config
from fieldbci.learning.trpo import TrpoStats, fit_value, trpo_step

__all__ = [
    "REWARD_FORMS", "AdversarialTrainer", "DiscStats", "Discriminators", "GailConfig", "IterationStats",
    "PerFollowerMlp", "Rollout", "ValueNet", "act_clip", "columns_to_followers", "followers_to_columns",
]

logger = logging.getLogger(__name__)

Callback = Callable[[dict[str, float]], Any]
"""Called after every iteration with that iteration's figures (see `IterationStats`)."""


class AdversarialTrainer:
    """Base of BCI and MAGAIL: the loop above; subclasses supply features and extra terms.

    Keyword-only constructor ``(*, env, demos, config, seed)``; ``train(total_env_steps,
    callback)`` runs whole iterations until ``total_env_steps`` single-environment
    transitions (``E`` per vectorised step) were taken; ``actor`` is the trained actor.
    """

    config_cls: ClassVar[type[GailConfig]] = GailConfig
    algo: ClassVar[str] = "gail"

    def __init__(self, *, env: Any, demos: Any, config: Mapping[str, Any] | None, seed: int) -> None:
        self.env = env
        self.demos = demos
        self.config = parse_config(self.config_cls, config, name=f"{self.algo} config")
        self.seed = seed
        torch.manual_seed(seed)
        self.gen = torch.Generator().manual_seed(seed)
        self.np_rng = np.random.default_rng(seed)
        self.n_followers = int(env.n_followers)
        self.n_envs = int(env.n_envs)
        self.horizon = int(env.config.horizon_steps)
        self.rollout_steps = self.config.rollout_steps or self.horizon
        if self.rollout_steps % self.config.bptt_chunk:
            raise FieldbciError(
                f"{self.algo}: bptt_chunk {self.config.bptt_chunk} must divide rollout_steps "
                f"{self.rollout_steps}"
            )
        demo_obs = np.asarray(demos.obs, dtype=np.float32)
        demo_act = np.asarray(demos.act, dtype=np.float32)
        if demo_obs.ndim != 3 or demo_obs.shape[-1] != env.obs_dim:
            raise FieldbciError(
                f"demonstrations have observations of shape {demo_obs.shape}, "
                f"expected (M, T, {env.obs_dim})"
            )
        self.demo_obs = torch.from_numpy(demo_obs)
        self.demo_act = torch.from_numpy(demo_act)
        self.demo_follower = np.asarray(demos.follower_index, dtype=np.int64)
        if self.demo_follower.shape != (demo_obs.shape[0],):
            raise FieldbciError("demonstrations: follower_index does not match obs")
        missing = sorted(set(range(self.n_followers)) - set(self.demo_follower.tolist()))
        if missing:
            raise FieldbciError(f"no demonstrations for follower(s) {missing}")
        self.actor = self._make_actor()
        with torch.no_grad():
            self.actor.log_std.fill_(self.config.init_log_std)
        # One set of statistics for expert and agent (a known GAIL pitfall otherwise),
        # fitted once on the demonstrations and then frozen so that the trust region
        # is not silently violated by moving statistics.
        self.actor.obs_norm.update(self.demo_obs.reshape(-1, demo_obs.shape[-1]))
        # Per follower: the indices of its demonstration sequences.
        self.demo_rows = [
            torch.from_numpy(np.flatnonzero(self.demo_follower == i)) for i in range(self.n_followers)
        ]
        self.value = ValueNet(self._value_dim(), self.config.value_hidden)
        self.value_opt = torch.optim.Adam(self.value.parameters(), lr=self.config.trpo.vf_lr)
        self.disc = Discriminators(
            self.n_followers, self._disc_feat_dim(), 3, self.config.disc_hidden
        )
        self.disc_opt = torch.optim.Adam(self.disc.parameters(), lr=self.config.disc_lr)
        self.env_steps = 0
        self.iteration = 0
        self.history: list[dict[str, float]] = []
        self._obs: np.ndarray | None = None
        self._h: torch.Tensor | None = None
        self._warm_started = False

    def config_dict(self) -> dict[str, Any]:
        """The effective configuration (for the checkpoint header)."""
        return self.config.model_dump()

    # ---------------------------------------------------------------- subclass hooks
    def _make_actor(self) -> Any:
        raise NotImplementedError

    def _disc_feat_dim(self) -> int:
        raise NotImplementedError

    def _value_dim(self) -> int:
        raise NotImplementedError

    def _agent_disc_inputs(self, ro: Rollout) -> tuple[torch.Tensor, torch.Tensor]:
        """Agent ``(features (N, S, F), actions (N, S, 3))`` for the discriminators."""
        raise NotImplementedError

    def _expert_disc_inputs(self, n_per_follower: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Expert ``(features (N, S, F), actions (N, S, 3))`` sampled from the demos."""
        raise NotImplementedError

    def _policy_step_fn(self, obs: torch.Tensor, prev: torch.Tensor, h: torch.Tensor | None
                        ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """One acting step ``(B, D), (B, 3), h -> (mean (B, 3), h')``."""
        raise NotImplementedError

    def _value_inputs(self, obs: torch.Tensor, belief: torch.Tensor | None) -> torch.Tensor:
        raise NotImplementedError

    def _dist_fn(self, ro: Rollout, cols: torch.Tensor | None
                 ) -> Callable[[], tuple[torch.Tensor, torch.Tensor]]:
        """Closure recomputing ``(means, log_std)`` of the rollout (``cols``: subset)."""
        raise NotImplementedError

    def _bc_loss(self) -> torch.Tensor:
        """One minibatch of the behaviour-cloning loss on the demonstrations."""
        raise NotImplementedError

    def _bc_params(self) -> list[nn.Parameter]:
        """What behaviour cloning trains: every actor parameter but the log-std."""
        return [p for name, p in self.actor.named_parameters() if name != "log_std"]

    def _bc_warm_start(self) -> float:
        opt = torch.optim.Adam(self._bc_params(), lr=self.config.bc_lr)
        return self._bc_run(opt, self.config.bc_warmstart_steps)

    def _bc_run(self, opt: torch.optim.Optimizer, steps: int) -> float:
        loss_value = float("nan")
        for _ in range(steps):
            loss = self._bc_loss()
            opt.zero_grad()
            loss.backward()
            opt.step()
            loss_value = float(loss.detach())
        return loss_value

    def policy_params(self) -> list[nn.Parameter]:
        """Parameters the TRPO step moves (default: the whole actor)."""
        return list(self.actor.parameters())

    def _before_disc(self, ro: Rollout) -> None:  # noqa: B027 - optional hook
        """Optional hook run before the discriminator update."""

    def _after_policy_step(self, ro: Rollout) -> dict[str, float]:
        """Optional hook after the TRPO step; returns extra figures."""
        return {}

    # ---------------------------------------------------------------- the loop
    def _initial_hidden(self, batch: int) -> torch.Tensor | None:
        return None

    @torch.no_grad()
    def collect(self) -> Rollout:
        """Roll the current policy out for `rollout_steps` vectorised steps."""
        env, t_len = self.env, self.rollout_steps
        e, n = self.n_envs, self.n_followers
        b = e * n
        if self._obs is None:
            self._obs = env.reset()
            self._h = self._initial_hidden(b)
        obs_l, prev_l, hin_l, bel_l, start_l, act_l, mean_l = [], [], [], [], [], [], []
        vin_l, nvin_l, end_l, exp_l, hit_l, err_l = [], [], [], [], [], []
        log_std = self.actor.log_std.detach().clone()
        std = log_std.exp()
        mean_hits = 0.0
        for t in range(t_len):
            obs = torch.from_numpy(np.ascontiguousarray(self._obs)).reshape(b, -1)
            prev = torch.from_numpy(np.ascontiguousarray(env.last_action)).reshape(b, 3)
            start = torch.from_numpy(env.step_count == 0).repeat_interleave(n)
            h_in = self._h
            mean, h_out = self._policy_step_fn(obs, prev, h_in)
            act = mean + std * torch.randn(mean.shape, generator=self.gen)
            expert = torch.from_numpy(env.expert_action).reshape(b, 3)
            res = env.step(act.reshape(e, n, 3).numpy())
            # What the mean would have scored: the scorer's rule against the same command
            # window, so figures are not hidden by exploration noise.
            mean_hits += float(self._mean_hit(mean.reshape(e, n, 3)).mean())
            done = torch.from_numpy(res.done)
            done_cols = done.repeat_interleave(n)
            vin = self._value_inputs(obs, h_out)
            final = torch.from_numpy(res.final_obs).reshape(b, -1)
            if self._recurrent:
                assert h_out is not None
                # Belief after the final observation: one more step from the current belief.
                _, h_next = self._policy_step_fn(final, act_clip(act, env), h_out)
                nvin = self._value_inputs(final, h_next)
            else:
                nvin = self._value_inputs(final, None)
            obs_l.append(obs)
            prev_l.append(prev)
            if self._recurrent:
                assert h_in is not None and h_out is not None
                hin_l.append(h_in)
                bel_l.append(h_out)
                self._h = torch.where(done_cols[:, None], torch.zeros_like(h_out), h_out)
            start_l.append(start)
            act_l.append(act)
            mean_l.append(mean)
            vin_l.append(vin)
            nvin_l.append(nvin)
            end_l.append(done_cols | (t == t_len - 1))
            exp_l.append(expert)
            hit_l.append(torch.from_numpy(res.imitation_hit).reshape(b))
            err_l.append(torch.from_numpy(res.slot_error_m).reshape(b))
            self._obs = res.obs
        self.env_steps += t_len * e
        self._last_mean_hit = mean_hits / t_len
        return Rollout(
            obs=torch.stack(obs_l),
            prev_action=torch.stack(prev_l),
            h_in=torch.stack(hin_l) if self._recurrent else None,
            belief=torch.stack(bel_l) if self._recurrent else None,
            starts=torch.stack(start_l),
            actions=torch.stack(act_l),
            means=torch.stack(mean_l),
            log_std=log_std,
            value_in=torch.stack(vin_l),
            next_value_in=torch.stack(nvin_l),
            ends=torch.stack(end_l).float(),
            expert_action=torch.stack(exp_l),
            hit=torch.stack(hit_l).float(),
            slot_error_m=torch.stack(err_l),
        )

    @property
    def _recurrent(self) -> bool:
        return bool(getattr(self.actor, "recurrent", False))

    def _mean_hit(self, mean: torch.Tensor) -> np.ndarray:
        hit_fn = getattr(self.env, "_imitation_hit", None)
        if hit_fn is None:
            return np.zeros(mean.shape[:2])
        a = mean.double().numpy()
        speed = np.linalg.norm(a, axis=-1, keepdims=True)
        a = a * np.minimum(1.0, self.env.config.max_speed_mps / np.maximum(speed, 1e-9))
        return np.asarray(hit_fn(a))

    def update_discriminator(self, ro: Rollout) -> DiscStats:
        """`disc_steps` Adam steps of every follower's discriminator (line 5)."""
        cfg = self.config
        stats = DiscStats(float("nan"), 0.0, float("nan"), float("nan"), float("nan"))
        feats_a, act_a = self._agent_disc_inputs(ro)
        for _ in range(cfg.disc_steps):
            s = min(cfg.disc_batch, feats_a.shape[1])
            idx = torch.randint(0, feats_a.shape[1], (s,), generator=self.gen)
            agent = (feats_a[:, idx].detach(), act_a[:, idx].detach())
            expert = self._expert_disc_inputs(s)
            expert = (expert[0].detach(), expert[1].detach())
            bce, gp, stats = self.disc.objective(
                agent, expert, soft_labels=cfg.soft_labels, gp_weight=cfg.gp_weight,
                generator=self.gen,
            )
            self.disc_opt.zero_grad()
            (bce + gp).backward()
            self.disc_opt.step()
        return stats

    def rewards(self, ro: Rollout) -> torch.Tensor:
        """``(T, B)`` policy rewards ``-log D_i`` from each follower's own discriminator."""
        feats, act = self._agent_disc_inputs(ro)
        cfg = self.config
        r = self.disc.reward(feats.detach(), act.detach(), cfg.reward_clip, cfg.reward_form)
        return cfg.reward_sign * followers_to_columns(r, ro.obs.shape[0])

    def policy_step(
        self, ro: Rollout, rewards: torch.Tensor, *, update_policy: bool = True
    ) -> tuple[TrpoStats, float]:
        """GAE, the TRPO step over the actor's parameters, value regression (line 9)."""
        tcfg = self.config.trpo
        with torch.no_grad():
            values = self.value(ro.value_in)
            next_values = self.value(ro.next_value_in)
        from fieldbci.learning.trpo import gae_advantages

        adv, ret = gae_advantages(rewards, values, next_values, ro.ends, tcfg.gamma,
                                  tcfg.gae_lambda)
        b = ro.obs.shape[1]
        n_sub = max(1, int(round(b * tcfg.fvp_fraction)))
        cols = torch.randperm(b, generator=self.gen)[:n_sub]
        stats = TrpoStats(0.0, 0.0, 0.0, 0.0, 0.0, False)
        if update_policy:
            stats = trpo_step(
                self.policy_params(),
                self._dist_fn(ro, None),
                ro.actions,
                adv,
                ro.means,
                ro.log_std,
                tcfg,
                fvp_dist_fn=self._dist_fn(ro, cols),
                fvp_old=(ro.means[:, cols], ro.log_std),
            )
        v_loss = fit_value(
            self.value, self.value_opt, ro.value_in.reshape(-1, ro.value_in.shape[-1]),
            ret.reshape(-1), tcfg, self.gen,
        )
        return stats, v_loss

    def train_iteration(self) -> dict[str, float]:
        """One whole iteration; returns its figures."""
        t0 = time.perf_counter()
        ro = self.collect()
        self._before_disc(ro)
        d = self.update_discriminator(ro)
        r = self.rewards(ro)
        warm = self.iteration < self.config.policy_warmup_iters
        stats, v_loss = self.policy_step(ro, r, update_policy=not warm)
        extra = self._after_policy_step(ro)
        if self.config.bc_reg_steps > 0:
            if not hasattr(self, "_bc_reg_opt"):
                self._bc_reg_opt = torch.optim.Adam(self._bc_params(), lr=self.config.bc_reg_lr)
            extra["bc_reg_loss"] = self._bc_run(self._bc_reg_opt, self.config.bc_reg_steps)
        self.iteration += 1
        it = IterationStats(
            iteration=self.iteration,
            env_steps=self.env_steps,
            hit_rate=float(ro.hit.mean()),
            mean_hit_rate=float(self._last_mean_hit),
            slot_error_m=float(ro.slot_error_m.mean()),
            disc_loss=d.loss,
            disc_accuracy=d.accuracy,
            reward=float(r.mean()),
            kl=stats.kl,
            trpo_accepted=float(stats.accepted),
            value_loss=v_loss,
            seconds=time.perf_counter() - t0,
        )
        figures = {k: float(v) for k, v in it._asdict().items()}
        figures.update({
            "normalized_reward": it.mean_hit_rate, "disc_acc": d.accuracy,
            "d_agent": d.d_agent, "d_expert": d.d_expert, "disc_gp": d.gp,
        })
        figures.update(extra)
        self.history.append(figures)
        logger.info(
            "%s it %d steps %d hit %.3f (mean %.3f) err %.2f m disc %.3f acc %.2f kl %.4f",
            self.algo, it.iteration, it.env_steps, it.hit_rate, it.mean_hit_rate,
            it.slot_error_m, it.disc_loss, it.disc_accuracy, it.kl,
        )
        return figures

    def skip_warm_start(self) -> None:
        """The actor was loaded from a warm-started checkpoint (`fieldbci train --init`)."""
        self._warm_started = True

    def warm_start(self) -> float:
        """The BC warm start (once); returns the final BC loss, or nan if switched off."""
        if self._warm_started or self.config.bc_warmstart_steps <= 0:
            self._warm_started = True
            return float("nan")
        self._warm_started = True
        return self._bc_warm_start()

    def train(self, total_env_steps: int, callback: Callback | None = None) -> list[dict[str, float]]:
        """Warm start (if on), then iterations until `total_env_steps` transitions were taken.

        At least one iteration runs. Returns every iteration's figures.
        """
        bc_loss = self.warm_start()
        if math.isfinite(bc_loss):
            logger.info("%s: BC warm start loss %.4f", self.algo, bc_loss)
        while True:
            figures = self.train_iteration()
            if callback is not None:
                callback(figures)
            if self.env_steps >= total_env_steps:
                break
        return self.history
