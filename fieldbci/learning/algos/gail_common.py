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

Shapes: the rollout is time-major ``(T, B, ...)`` with ``B = E * N`` and column ``e * N + n``
for environment ``e`` and follower ``n``. Per-follower tensors are ``(N, S, ...)``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple, TypeVar

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from fieldbci.errors import FieldbciError
from fieldbci.learning.trpo import TrpoConfig, TrpoStats, fit_value, trpo_step

logger = logging.getLogger(__name__)

C = TypeVar("C")

Callback = Callable[[dict[str, float]], Any]
"""Called after every iteration with that iteration's figures (see `IterationStats`)."""


def build_config(cls: type[C], overrides: Mapping[str, Any] | None) -> C:
    """Instantiate the frozen config dataclass ``cls`` with ``overrides``.

    Raises:
        FieldbciError: an unknown key (naming it and the known ones) or a wrong value.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    overrides = dict(overrides or {})
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - set(known))
    if unknown:
        raise FieldbciError(
            f"{cls.__name__}: unknown config key(s) {', '.join(unknown)}",
            details=[f"known keys: {', '.join(sorted(known))}"],
        )
    coerced: dict[str, Any] = {}
    for key, value in overrides.items():
        default = getattr(cls, key, None)
        # JSON gives ints for float fields and so on; coerce to the default's type.
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise FieldbciError(f"{cls.__name__}.{key}: expected true/false, got {value!r}")
        elif isinstance(default, int) and not isinstance(value, int | float):
            raise FieldbciError(f"{cls.__name__}.{key}: expected an integer, got {value!r}")
        elif isinstance(default, float) and not isinstance(value, int | float):
            raise FieldbciError(f"{cls.__name__}.{key}: expected a number, got {value!r}")
        if isinstance(default, bool):
            coerced[key] = value
        elif isinstance(default, int):
            if float(value) != int(value):
                raise FieldbciError(f"{cls.__name__}.{key}: expected an integer, got {value!r}")
            coerced[key] = int(value)
        elif isinstance(default, float):
            coerced[key] = float(value)
        else:
            coerced[key] = value
    try:
        return cls(**coerced)
    except (ValueError, TypeError) as exc:
        raise FieldbciError(f"{cls.__name__}: {exc}") from exc


REWARD_FORMS = ("neg_log_d", "logit")


@dataclass(frozen=True)
class GailConfig:
    """Fields shared by the adversarial trainers (BCI, MAGAIL)."""

    rollout_steps: int = 0
    """Control steps per environment per iteration; 0 = the env's horizon (one episode)."""
    bptt_chunk: int = 25
    """Truncated-BPTT chunk (steps) when recomputing a recurrent actor; divides rollout_steps."""
    init_log_std: float = -1.0
    """Initial log-std of the Gaussian policy (log m/s); ~0.37 m/s."""
    disc_hidden: int = 64
    """Hidden units of each follower's discriminator (two tanh layers)."""
    disc_lr: float = 1e-3
    """Adam learning rate of the discriminators. 3e-4 with 5 steps (the earlier default) left
    the discriminators at chance even against an untrained policy 10 m off its slots
    (accuracy 0.44-0.54 over 6 iterations on tiny.yaml); 1e-3 with 10 steps reaches 0.84."""
    disc_steps: int = 10
    """Discriminator Adam steps per iteration (MAGAIL's code uses 1 on far bigger batches)."""
    disc_batch: int = 2048
    """Samples per follower and side in each discriminator step."""
    soft_labels: bool = True
    """Soft labels: agent ~ U(0.8, 1), expert ~ U(0, 0.2) (against overfitting)."""
    gp_weight: float = 0.0
    """Weight of the gradient penalty ``(||grad logit|| - 1)^2`` on expert/agent interpolates;
    0 disables it (the default). This one-centred (WGAN-GP) form asks the logit to change by
    about 1 per unit of normalised input, so expert and agent samples a fraction of a unit
    apart cannot get logits far apart: at weight 10 it held D near 0.5 on both sides."""
    value_hidden: int = 64
    """Hidden units of the (shared) value network."""
    bc_warmstart_steps: int = 500
    """Behaviour-cloning Adam steps on the demonstrations before adversarial training; 0 = off."""
    bc_lr: float = 1e-3
    """Learning rate of the BC warm start."""
    bc_batch: int = 32
    """Demonstration windows (recurrent) per BC step; x 64 samples for a feed-forward actor."""
    bc_window: int = 100
    """Window length (steps) of a recurrent BC sample."""
    max_kl: float = 0.01
    """TRPO trust region (mean KL per sample, nats)."""
    cg_iters: int = 10
    """Conjugate-gradient iterations of the TRPO step."""
    cg_damping: float = 0.1
    """Damping of the Fisher matrix."""
    fvp_fraction: float = 0.25
    """Fraction of the rollout's columns used for Fisher-vector products."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    vf_lr: float = 1e-3
    """Adam learning rate of the value network."""
    vf_epochs: int = 5
    """Value regression epochs per iteration."""
    entropy_coef: float = 0.0
    """Entropy bonus in the TRPO surrogate."""
    reward_clip: float = 10.0
    """Rewards are clipped to [-reward_clip, reward_clip] (``-log D``: to [0, reward_clip])."""
    reward_form: str = "neg_log_d"
    """``neg_log_d``: r = -log D (eq. 15, >= 0, saturates at 0 once D is sure a sample is the
    agent's); ``logit``: r = log(1 - D) - log D = -logit (does not saturate on either side)."""
    reward_sign: float = 1.0
    """+1: the policy ascends the discriminator's reward; -1 flips it (the control experiment
    of the adversarial-path test: the policy is then pushed AWAY from the expert)."""
    bc_reg_steps: int = 0
    """BC Adam steps on the demonstrations after every policy step (a GAIL+BC hybrid that
    anchors the policy to the expert while the discriminator is uninformative); 0 = off,
    the pure adversarial objective of the paper."""
    bc_reg_lr: float = 1e-4
    """Learning rate of those BC steps."""
    policy_warmup_iters: int = 1
    """First iterations train only the discriminators and the value function (no TRPO step),
    so that a warm-started policy is not pushed around by an untrained critic."""

    def __post_init__(self) -> None:
        if self.rollout_steps < 0 or self.bptt_chunk < 1:
            raise ValueError("rollout_steps must be >= 0 and bptt_chunk >= 1")
        if not 0.0 < self.max_kl < 1.0:
            raise ValueError(f"max_kl must be in (0, 1), got {self.max_kl}")
        if not 0.0 < self.fvp_fraction <= 1.0:
            raise ValueError(f"fvp_fraction must be in (0, 1], got {self.fvp_fraction}")
        if self.reward_form not in REWARD_FORMS:
            raise ValueError(f"reward_form must be one of {', '.join(REWARD_FORMS)}, got {self.reward_form!r}")
        if self.reward_sign not in (1.0, -1.0):
            raise ValueError(f"reward_sign must be 1 or -1, got {self.reward_sign}")

    def trpo(self) -> TrpoConfig:
        """The TRPO step's own config."""
        return TrpoConfig(
            max_kl=self.max_kl,
            cg_iters=self.cg_iters,
            cg_damping=self.cg_damping,
            fvp_fraction=self.fvp_fraction,
            gamma=self.gamma,
            gae_lambda=self.gae_lambda,
            vf_lr=self.vf_lr,
            vf_epochs=self.vf_epochs,
            entropy_coef=self.entropy_coef,
        )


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
        self.config = build_config(self.config_cls, config)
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
        self.value_opt = torch.optim.Adam(self.value.parameters(), lr=self.config.vf_lr)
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
        return dataclasses.asdict(self.config)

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
        tcfg = self.config.trpo()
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


def act_clip(action: torch.Tensor, env: Any) -> torch.Tensor:
    """The action as the env applied it (speed-limited), the recurrent actor's next input."""
    speed = action.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    return action * torch.clamp(env.config.max_speed_mps / speed, max=1.0)

