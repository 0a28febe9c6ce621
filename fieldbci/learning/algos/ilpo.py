"""ILPO baseline (Edwards et al. 2019): imitation from expert observations only.

Stage 1, no environment at all: from consecutive expert observations ``(s, s')`` learn a
latent policy ``p(z | s)`` over ``n_latent`` latent actions and a generator ``g(s, z)`` of the
(scaled) observation change ``s' - s``. The generator is trained on the best latent,
``min_z |(s' - s) - g(s, z)|^2``, the latent policy on the expected prediction
``|(s' - s) - sum_z p(z | s) g(s, z)|^2`` with the generator held fixed. The expert's
actions are never read.

Stage 2, a short interaction budget: the follower flies discretised velocity primitives,
the master's commanded velocity as last broadcast (part of the follower's observation)
plus one of ``{0, +-delta north, +-delta east, +-delta down}`` (absolute velocity
primitives cannot follow a spiral at cruise speed, and increments on the follower's own
velocity integrate into run-away speeds), epsilon-greedy around the current policy. Each transition
``(s, k, s')`` is labelled with the latent the generator finds closest,
``z* = argmin_z |(s' - s) - g(s, z)|``, and an action-remapping network learns
``p(k | s, z)`` by cross-entropy. Acting: ``z = argmax p(z | s)``, ``k = argmax p(k | s, z)``,
action = broadcast master command + primitive k.

The actor (`IlpoActor`, kind ``"ilpo"``) is shared by every follower like the others.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import model_validator
from torch import nn

from fieldbci.errors import FieldbciError
from fieldbci.learning.algos import register_trainer
from fieldbci.learning.config import LearnerConfig, parse_config
from fieldbci.learning.nets import ObsNormalizer, register_actor
from fieldbci.learning.obs import OBS_LAYOUT, obs_layout

logger = logging.getLogger(__name__)

MASTER_CMD = OBS_LAYOUT.index("master_cmd_n_mps")
# The part of the observation the follower's own action moves: its slot error and velocity.
# The rest (the master's broadcast, its age, the slot) changes whatever the follower does,
# and would otherwise be what the latents learn to explain.
CONTROLLED = tuple(
    OBS_LAYOUT.index(name)
    for name in ("slot_err_n_m", "slot_err_e_m", "slot_err_d_m",
                 "own_vel_n_mps", "own_vel_e_mps", "own_vel_d_mps")
)


REMAP_KINDS = ("continuous", "primitives")


def primitive_deltas(delta_mps: float) -> torch.Tensor:
    """``(7, 3)`` velocity increments NED (m/s): zero, then +-delta along north, east, down."""
    eye = torch.eye(3) * delta_mps
    return torch.cat([torch.zeros(1, 3), eye, -eye])


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.Tanh())
    return nn.Sequential(*layers)


@register_actor("ilpo")
class IlpoActor(nn.Module):
    """ILPO's policy: latent policy p(z|s), generator g(s, z), action remapping p(k|s, z).

    ``forward(obs (..., D)) -> action (..., 3)`` (m/s NED): deterministic, greedy latent and
    greedy primitive. ``log_std`` exists for the common actor interface (exploration in
    ILPO is epsilon-greedy over primitives instead).
    """

    recurrent = False
    delta_scale: torch.Tensor
    primitives: torch.Tensor
    controlled: torch.Tensor

    def __init__(
        self, obs_dim: int, act_dim: int = 3, n_latent: int = 7, hidden: int = 128,
        delta_mps: float = 1.0, init_log_std: float = -1.0, remap: str = "primitives",
    ) -> None:
        super().__init__()
        if remap not in REMAP_KINDS:
            raise ValueError(f"remap must be one of {', '.join(REMAP_KINDS)}, got {remap!r}")
        self.remap_kind = remap
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.n_latent, self.hidden = int(n_latent), int(hidden)
        self.delta_mps, self.init_log_std = float(delta_mps), float(init_log_std)
        self.obs_norm = ObsNormalizer(self.obs_dim)
        # Scale of each feature's one-step change in the demonstrations (buffer: saved).
        self.register_buffer("delta_scale", torch.ones(len(CONTROLLED)))
        self.register_buffer("controlled", torch.tensor(CONTROLLED, dtype=torch.long))
        self.register_buffer("primitives", primitive_deltas(self.delta_mps))
        n_prim = int(self.primitives.shape[0])
        self.latent_policy = _mlp([self.obs_dim, hidden, hidden, self.n_latent])
        self.delta_dim = len(CONTROLLED)
        self.generator = _mlp([self.obs_dim, hidden, hidden, self.n_latent * self.delta_dim])
        if remap == "continuous":
            # (s, z) -> velocity offset from the broadcast command (m/s), regressed on what
            # was flown; a spec without `remap` (older checkpoints) keeps the primitives.
            self.remap = _mlp([self.obs_dim + self.n_latent, hidden, hidden, self.act_dim])
        else:
            self.remap = _mlp([self.obs_dim + self.n_latent, hidden, n_prim])
        self.log_std = nn.Parameter(torch.full((self.act_dim,), self.init_log_std))

    def latent_logits(self, obs: torch.Tensor) -> torch.Tensor:
        return self.latent_policy(self.obs_norm(obs))

    def generate(self, obs: torch.Tensor) -> torch.Tensor:
        """``(..., D) -> (..., n_latent, 6)``: predicted scaled change of the controlled
        features (slot error, own velocity) per latent."""
        out = self.generator(self.obs_norm(obs))
        return out.reshape(*obs.shape[:-1], self.n_latent, self.delta_dim)

    def scaled_delta(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        c = self.controlled
        return (next_obs[..., c] - obs[..., c]) / self.delta_scale

    def remap_logits(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """``obs (..., D)``, latent index ``z (...)`` -> primitive logits ``(..., n_prim)``."""
        onehot = F.one_hot(z, self.n_latent).to(obs.dtype)
        return self.remap(torch.cat([self.obs_norm(obs), onehot], dim=-1))

    def primitive_action(self, obs: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        return obs[..., MASTER_CMD : MASTER_CMD + 3] + self.primitives[k]

    def offset_action(self, obs: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
        return obs[..., MASTER_CMD : MASTER_CMD + 3] + offset

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        z = self.latent_logits(obs).argmax(-1)
        if self.remap_kind == "continuous":
            return self.offset_action(obs, self.remap_logits(obs, z))
        k = self.remap_logits(obs, z).argmax(-1)
        return self.primitive_action(obs, k)

    def spec(self) -> dict[str, Any]:
        return {
            "kind": "ilpo", "obs_dim": self.obs_dim, "act_dim": self.act_dim,
            "n_latent": self.n_latent, "hidden": self.hidden, "delta_mps": self.delta_mps,
            "init_log_std": self.init_log_std, "remap": self.remap_kind,
        }


class IlpoConfig(LearnerConfig):
    """ILPO's configuration."""

    n_latent: int = 7
    """Number of latent actions z (as many as primitives: each can own one)."""
    hidden: int = 128
    """Hidden units of the latent policy, generator and remapping networks."""
    delta_mps: float = 1.0
    """Size of the velocity primitives around the broadcast command (m/s); about the
    scorer's action tolerance, the size of the expert's usual slot corrections."""
    action_repeat: int = 5
    """Control steps between s and s' (and how long stage 2 holds a primitive): one 0.05 s
    step moves the observation less than the sensors' noise does."""
    latent_steps: int = 1500
    """Adam steps of stage 1 (latent policy and generator, expert observations only)."""
    latent_lr: float = 1e-3
    """Learning rate of stage 1."""
    latent_batch: int = 1024
    """Expert transitions per stage-1 step."""
    rollout_steps: int = 50
    """Control steps per environment per interaction round of stage 2."""
    remap_steps: int = 50
    """Adam steps of the remapping network after each interaction round."""
    remap_lr: float = 1e-3
    """Learning rate of the remapping network."""
    remap_batch: int = 1024
    """Transitions per remapping step."""
    epsilon: float = 0.3
    """Probability of a uniformly random primitive while interacting (after the first round,
    which is fully random); `primitives` remapping only."""
    remap: Literal["continuous", "primitives"] = "continuous"
    """Action remapping: `continuous` regresses a velocity offset from the broadcast command on
    (s, z*) from what was flown (MSE); `primitives` classifies one of 7 axis-aligned
    `delta_mps` steps (the first version: too coarse to catch up after a speed ramp)."""
    explore_std_mps: float = 0.5
    """Continuous remapping: std of the Gaussian exploration offset added to the greedy one,
    held for `action_repeat` steps (the first round explores around 0)."""

    @model_validator(mode="after")
    def _check_ilpo(self) -> IlpoConfig:
        if self.action_repeat < 1:
            raise ValueError(f"action_repeat must be >= 1, got {self.action_repeat}")
        if self.n_latent < 2:
            raise ValueError(f"n_latent must be >= 2, got {self.n_latent}")
        if not 0.0 <= self.epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {self.epsilon}")
        if self.explore_std_mps < 0.0:
            raise ValueError(f"explore_std_mps must be >= 0, got {self.explore_std_mps}")
        return self


@register_trainer("ilpo")
class IlpoTrainer:
    """ILPO: stage 1 from demonstrations' observations, stage 2 from ``total_env_steps``."""

    algo = "ilpo"
    config_cls = IlpoConfig

    def __init__(self, *, env: Any, demos: Any, config: Mapping[str, Any] | None, seed: int) -> None:
        self.env = env
        self.config = parse_config(IlpoConfig, config, name="ilpo config")
        cfg = self.config
        kind = getattr(env.config, "obs", "engineered")
        if obs_layout(kind) != OBS_LAYOUT:
            # Its primitives are offsets from the master command at the layout's command
            # features (broadcast, or predicted along the plan for plan_cmd); `raw` has none.
            raise FieldbciError(f"ilpo needs an observation layout with the master command "
                                f"(engineered, plan, plan_cmd), not {kind!r}")
        torch.manual_seed(seed)
        self.gen = torch.Generator().manual_seed(seed)
        self.np_rng = np.random.default_rng(seed)
        self.actor = IlpoActor(env.obs_dim, 3, n_latent=cfg.n_latent, hidden=cfg.hidden,
                               delta_mps=cfg.delta_mps, remap=cfg.remap)
        obs = torch.from_numpy(np.asarray(demos.obs, dtype=np.float32))
        # Expert transitions (s, s') within each sequence: observations only.
        k = cfg.action_repeat
        self.s = obs[:, :-k].reshape(-1, obs.shape[-1])
        self.s_next = obs[:, k:].reshape(-1, obs.shape[-1])
        self.actor.obs_norm.update(obs.reshape(-1, obs.shape[-1]))
        with torch.no_grad():
            std = (self.s_next - self.s)[:, self.actor.controlled].std(0)
            self.actor.delta_scale.copy_(std.clamp_min(1e-2))
        self.env_steps = 0
        self.history: list[dict[str, float]] = []
        self.buffer_s: list[torch.Tensor] = []
        self.buffer_k: list[torch.Tensor] = []
        self.buffer_z: list[torch.Tensor] = []
        self._stage1_done = False

    def config_dict(self) -> dict[str, Any]:
        """The effective configuration (for the checkpoint header)."""
        return self.config.model_dump()

    def train_latent(self) -> dict[str, float]:
        """Stage 1: generator on min_z error, latent policy on the expected prediction."""
        cfg, a = self.config, self.actor
        opt_g = torch.optim.Adam(a.generator.parameters(), lr=cfg.latent_lr)
        opt_p = torch.optim.Adam(a.latent_policy.parameters(), lr=cfg.latent_lr)
        n = self.s.shape[0]
        first: dict[str, float] = {}
        figures: dict[str, float] = {}
        for step in range(cfg.latent_steps):
            idx = torch.randint(0, n, (cfg.latent_batch,), generator=self.gen)
            s, s2 = self.s[idx], self.s_next[idx]
            target = a.scaled_delta(s, s2)
            pred = a.generate(s)  # (B, Z, D)
            err = (pred - target[:, None, :]).pow(2).mean(-1)  # (B, Z)
            loss_min = err.min(dim=1).values.mean()
            probs = torch.softmax(a.latent_logits(s), dim=-1)
            expected = (probs[..., None] * pred.detach()).sum(1)
            loss_exp = (expected - target).pow(2).mean()
            opt_g.zero_grad()
            opt_p.zero_grad()
            (loss_min + loss_exp).backward()
            opt_g.step()
            opt_p.step()
            figures = {"latent_min_loss": float(loss_min.detach()), "latent_exp_loss": float(loss_exp.detach())}
            if step == 0:
                first = {f"{k}_first": v for k, v in figures.items()}
        self._stage1_done = True
        return {**first, **figures}

    @torch.no_grad()
    def _act(self, obs: torch.Tensor, epsilon: float) -> torch.Tensor:
        """Primitive index per row: greedy from the current mapping, else uniform; with the
        continuous remapping, the greedy offset (m/s) plus Gaussian exploration."""
        a = self.actor
        if a.remap_kind == "continuous":
            z = a.latent_logits(obs).argmax(-1)
            greedy = a.remap_logits(obs, z) if epsilon < 1.0 else torch.zeros(obs.shape[0], 3)
            return greedy + self.config.explore_std_mps * torch.randn(greedy.shape, generator=self.gen)
        z = a.latent_logits(obs).argmax(-1)
        k = a.remap_logits(obs, z).argmax(-1)
        n_prim = a.primitives.shape[0]
        rand = torch.randint(0, n_prim, k.shape, generator=self.gen)
        explore = torch.rand(k.shape, generator=self.gen) < epsilon
        return torch.where(explore, rand, k)

    def interact(self, epsilon: float) -> dict[str, float]:
        """One round of stage 2: fly primitives, label transitions with z*, fit the remap."""
        cfg, env, a = self.config, self.env, self.actor
        e, n = env.n_envs, env.n_followers
        if not hasattr(self, "_obs"):
            self._obs = env.reset()
        hits = 0.0
        errs = 0.0
        round_s, round_k, round_s2 = [], [], []
        rep = cfg.action_repeat
        for _ in range(max(1, cfg.rollout_steps // rep)):
            obs = torch.from_numpy(np.ascontiguousarray(self._obs)).reshape(e * n, -1)
            k = self._act(obs, epsilon)
            ended = torch.zeros(e * n, dtype=torch.bool)
            for _ in range(rep):
                # Hold primitive k (relative to the command as broadcast now) for `rep` steps.
                cur = torch.from_numpy(np.ascontiguousarray(self._obs)).reshape(e * n, -1)
                action = a.offset_action(cur, k) if a.remap_kind == "continuous" else a.primitive_action(cur, k)
                res = env.step(action.reshape(e, n, 3).numpy())
                ended |= torch.from_numpy(res.done).repeat_interleave(n)
                hits += float(res.imitation_hit.mean())
                errs += float(res.slot_error_m.mean())
                self._obs = res.obs
                final = torch.from_numpy(res.final_obs).reshape(e * n, -1)
                if bool(res.done.any()):
                    break
            keep = ~ended | bool(ended.all())
            round_s.append(obs[keep])
            round_k.append(k[keep])
            round_s2.append(final[keep])
        n_steps = max(1, cfg.rollout_steps // rep) * rep
        self.env_steps += n_steps * e
        s_new, s2_new = torch.cat(round_s), torch.cat(round_s2)
        with torch.no_grad():
            # The generator is fixed in stage 2, so a transition's label never changes.
            err = (a.generate(s_new) - a.scaled_delta(s_new, s2_new)[:, None, :]).pow(2).mean(-1)
            self.buffer_z.append(err.argmin(dim=1))
        self.buffer_s.append(s_new)
        self.buffer_k.append(torch.cat(round_k))
        s = torch.cat(self.buffer_s)
        k_all = torch.cat(self.buffer_k)
        z_star = torch.cat(self.buffer_z)
        opt = torch.optim.Adam(a.remap.parameters(), lr=cfg.remap_lr)
        loss_value = float("nan")
        for _ in range(cfg.remap_steps):
            idx = torch.randint(0, s.shape[0], (min(cfg.remap_batch, s.shape[0]),), generator=self.gen)
            out = a.remap_logits(s[idx], z_star[idx])
            if a.remap_kind == "continuous":
                loss = (out - k_all[idx]).pow(2).sum(-1).mean()
            else:
                loss = F.cross_entropy(out, k_all[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            loss_value = float(loss.detach())
        return {
            "env_steps": float(self.env_steps),
            "normalized_reward": hits / n_steps,
            "slot_error_m": errs / n_steps,
            "remap_loss": loss_value,
            "epsilon": epsilon,
        }

    def train(
        self, total_env_steps: int, callback: Callable[[dict[str, float]], Any] | None = None
    ) -> list[dict[str, float]]:
        """Stage 1 (once), then interaction rounds until ``total_env_steps`` transitions."""
        t0 = time.perf_counter()
        if not self._stage1_done:
            figures = self.train_latent()
            logger.info("ilpo stage 1: %s", figures)
            self.history.append(figures)
        first_round = not self.buffer_s
        while True:
            eps = 1.0 if first_round else self.config.epsilon
            first_round = False
            figures = self.interact(eps)
            figures["seconds"] = time.perf_counter() - t0
            self.history.append(figures)
            if callback is not None:
                callback(figures)
            if self.env_steps >= total_env_steps:
                break
        return self.history
