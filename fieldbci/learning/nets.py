"""Actors shared by every algorithm.

One actor is shared by all followers (parameter sharing): followers differ only by the
slot offset in their observation. Discriminators and other per-follower heads live with
the algorithms (decentralised, as the paper has them).

Both actors output the mean (..., 3) of a diagonal Gaussian over velocity setpoints NED
(m/s) with a state-independent `log_std` parameter (3,), and carry a running observation
normaliser as registered buffers (saved in the checkpoint, clipped to +-10); the same
statistics must normalise expert and agent observations, so algorithms read them from the
actor (`actor.obs_norm`). The normaliser is applied inside `forward`/`step`/`unroll`: raw
observations go in.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812 - torch's own alias

NORM_CLIP = 10.0
# Previous actions (m/s) enter the belief scaled to about unit size.
ACTION_SCALE_MPS = 10.0

ACTOR_KINDS: dict[str, type[nn.Module]] = {}
T = TypeVar("T", bound=type[nn.Module])


def register_actor(kind: str) -> Callable[[T], T]:
    """Class decorator: make an actor class buildable from a spec with `"kind": kind`."""

    def deco(cls: T) -> T:
        if kind in ACTOR_KINDS and ACTOR_KINDS[kind] is not cls:
            raise ValueError(f"actor kind {kind!r} registered twice")
        ACTOR_KINDS[kind] = cls
        cls.kind = kind  # type: ignore[attr-defined]
        return cls

    return deco


def build_actor(spec: dict[str, Any]) -> nn.Module:
    """Build an actor from its `spec()` dict (as stored in a checkpoint)."""
    kind = spec.get("kind")
    if kind not in ACTOR_KINDS:
        _import_plugin_actors()
    if kind not in ACTOR_KINDS:
        raise KeyError(f"unknown actor kind {kind!r} (known: {sorted(ACTOR_KINDS)})")
    kwargs = {k: v for k, v in spec.items() if k != "kind"}
    return ACTOR_KINDS[kind](**kwargs)


def _import_plugin_actors() -> None:
    """Actors registered by algorithm modules (ILPO's) exist once those modules are imported."""
    import fieldbci.learning.algos  # noqa: F401  (registers what the algorithms define)


class ObsNormalizer(nn.Module):
    """Running mean/variance of observations (buffers), merged batch by batch (Chan et al.)."""

    mean: torch.Tensor
    var: torch.Tensor
    count: torch.Tensor

    def __init__(self, obs_dim: int, clip: float = NORM_CLIP) -> None:
        super().__init__()
        self.clip = clip
        self.register_buffer("mean", torch.zeros(obs_dim))
        self.register_buffer("var", torch.ones(obs_dim))
        self.register_buffer("count", torch.tensor(1e-4))

    @torch.no_grad()
    def update(self, obs: torch.Tensor) -> None:
        """Merge a batch (..., obs_dim) into the statistics."""
        x = obs.reshape(-1, obs.shape[-1]).to(self.mean.dtype)
        n = float(x.shape[0])
        if n == 0:
            return
        b_mean = x.mean(0)
        b_var = x.var(0, unbiased=False)
        tot = self.count + n
        delta = b_mean - self.mean
        self.mean += delta * n / tot
        m2 = self.var * self.count + b_var * n + delta.pow(2) * self.count * n / tot
        self.var.copy_(m2 / tot)
        self.count.copy_(tot)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        # A constant feature (e.g. the slot offset of a single follower) has var ~0: the
        # floor keeps it at 0 instead of blowing it up.
        z = (obs - self.mean) / torch.sqrt(self.var + 1e-4)
        return z.clamp(-self.clip, self.clip)


def _mlp(sizes: Sequence[int], act: type[nn.Module] = nn.Tanh) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(act())
    return nn.Sequential(*layers)


def _run_sequential(seq: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """`seq(x)` with Linear and Tanh layers called as the functions their forward calls."""
    for layer in seq:
        if isinstance(layer, nn.Linear):
            x = F.linear(x, layer.weight, layer.bias)
        elif isinstance(layer, nn.Tanh):
            x = torch.tanh(x)
        else:
            x = layer(x)
    return x


def _small_last_layer(seq: nn.Sequential) -> None:
    last = seq[-1]
    assert isinstance(last, nn.Linear)
    nn.init.uniform_(last.weight, -3e-3, 3e-3)
    nn.init.zeros_(last.bias)


@register_actor("mlp")
class MlpActor(nn.Module):
    """Feed-forward Gaussian actor: mean = MLP(normalise(obs))."""

    recurrent = False

    def __init__(
        self, obs_dim: int, act_dim: int = 3, hidden: Sequence[int] = (128, 128), init_log_std: float = -0.5
    ) -> None:
        super().__init__()
        self.obs_dim, self.act_dim, self.hidden = int(obs_dim), int(act_dim), tuple(int(h) for h in hidden)
        self.init_log_std = float(init_log_std)
        self.obs_norm = ObsNormalizer(self.obs_dim)
        self.body = _mlp([self.obs_dim, *self.hidden, self.act_dim])
        _small_last_layer(self.body)
        self.log_std = nn.Parameter(torch.full((self.act_dim,), self.init_log_std))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """obs (..., obs_dim) raw -> mean (..., act_dim) m/s."""
        return self.body(self.obs_norm(obs))

    def spec(self) -> dict[str, Any]:
        return {
            "kind": "mlp", "obs_dim": self.obs_dim, "act_dim": self.act_dim,
            "hidden": list(self.hidden), "init_log_std": self.init_log_std,
        }


@register_actor("belief")
class BeliefActor(nn.Module):
    """Recurrent Gaussian actor: belief b_t = GRU([enc(o_t), a_{t-1}], b_{t-1}), mean = MLP(b_t),
    or, with `obs_skip`, mean = MLP([b_t, enc(o_t)]).

    The skip lets the head read the current observation directly, so the belief only has to
    carry what the observation lacks. Without it every action passes through the GRU's gates,
    and behaviour cloning on 20 Hz demonstrations leans on the previous action (the copycat
    shortcut): on the spiral_5 family a warm-started actor without the skip held its slots to
    2.3 m in the POMDP, where a feed-forward BC actor on the same demonstrations held 0.8 m.

    `encode`, `gru` and `head` are public so algorithms can train the belief (BCI's
    discriminator and regularisers read `beliefs` from `unroll`).
    """

    recurrent = True

    def __init__(
        self, obs_dim: int, act_dim: int = 3, belief_dim: int = 128, hidden: int = 128,
        init_log_std: float = -0.5, obs_skip: bool = False, prev_action_input: bool = True,
    ) -> None:
        super().__init__()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.belief_dim, self.hidden = int(belief_dim), int(hidden)
        self.obs_skip = bool(obs_skip)
        # Off: the GRU's action input is held at zero, so the belief is built from the
        # observations alone and cannot learn the copycat shortcut at all (the input stays
        # in the network so that the layout of every checkpoint is the same).
        self.prev_action_input = bool(prev_action_input)
        self.init_log_std = float(init_log_std)
        self.obs_norm = ObsNormalizer(self.obs_dim)
        self.encoder = nn.Sequential(nn.Linear(self.obs_dim, self.hidden), nn.Tanh())
        self.gru = nn.GRU(self.hidden + self.act_dim, self.belief_dim)
        head_in = self.belief_dim + (self.hidden if self.obs_skip else 0)
        self.head = _mlp([head_in, self.hidden, self.act_dim])
        _small_last_layer(self.head)
        self.log_std = nn.Parameter(torch.full((self.act_dim,), self.init_log_std))

    def initial_state(self, batch: int) -> torch.Tensor:
        """Zero belief (batch, belief_dim) for the start of an episode."""
        return torch.zeros(batch, self.belief_dim, device=self.log_std.device)

    def _inputs(self, enc: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
        if not self.prev_action_input:
            return torch.cat([enc, torch.zeros_like(prev_action)], dim=-1)
        return torch.cat([enc, prev_action / ACTION_SCALE_MPS], dim=-1)

    def _mean(self, beliefs: torch.Tensor, enc: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([beliefs, enc], dim=-1) if self.obs_skip else beliefs)

    def step(
        self, obs: torch.Tensor, prev_action: torch.Tensor, h: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One step: obs (B, obs_dim), prev_action (B, 3), h (B, belief_dim) -> (mean (B, 3), h')."""
        enc = self.encoder(self.obs_norm(obs))
        out, _ = self.gru(self._inputs(enc, prev_action)[None], h[None])
        b = out[0]
        return self._mean(b, enc), b

    def step_inference(
        self, obs: torch.Tensor, prev_action: torch.Tensor, h: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """`step` for the runtime (call it under torch.inference_mode): the same kernels on the same tensors in the
        same order, so bit for bit the same result, without nn.Module's call machinery and
        nn.GRU's per-call checks (at one follower per call, as a SITL follower acts, those
        cost as much as the arithmetic)."""
        norm = self.obs_norm
        z = ((obs - norm.mean) / torch.sqrt(norm.var + 1e-4)).clamp(-norm.clip, norm.clip)
        enc = _run_sequential(self.encoder, z)
        gru = self.gru
        weights: list[torch.Tensor] = gru._flat_weights  # type: ignore[assignment]  # all set (bias=True)
        out, _ = torch.gru(self._inputs(enc, prev_action)[None], h[None], weights, gru.bias,
                           gru.num_layers, float(gru.dropout), gru.training, gru.bidirectional, gru.batch_first)
        b = out[0]
        return _run_sequential(self.head, torch.cat([b, enc], dim=-1) if self.obs_skip else b), b

    def unroll(
        self, obs: torch.Tensor, prev_action: torch.Tensor, h0: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Over a sequence: obs (T, B, obs_dim), prev_action (T, B, 3), h0 (B, belief_dim)
        -> (means (T, B, 3), beliefs (T, B, belief_dim)); beliefs[t] is b_t after o_t."""
        enc = self.encoder(self.obs_norm(obs))
        beliefs, _ = self.gru(self._inputs(enc, prev_action), h0[None])
        return self._mean(beliefs, enc), beliefs

    def forward(
        self, obs: torch.Tensor, prev_action: torch.Tensor, h: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        return self.step(obs, prev_action, h)

    def spec(self) -> dict[str, Any]:
        return {
            "kind": "belief", "obs_dim": self.obs_dim, "act_dim": self.act_dim,
            "belief_dim": self.belief_dim, "hidden": self.hidden, "init_log_std": self.init_log_std,
            "obs_skip": self.obs_skip, "prev_action_input": self.prev_action_input,
        }
