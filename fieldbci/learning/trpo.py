"""Trust Region Policy Optimization pieces: GAE, conjugate gradient, Fisher products, the step.

The policy is a diagonal Gaussian over velocity commands (m/s): a mean produced by an actor and
a state-independent ``log_std``. The TRPO step here does not know whether the actor is
feed-forward or recurrent: it receives a ``dist_fn`` closure that recomputes the mean and
log-std of every stored sample from the current parameters. For a recurrent actor the closure
re-runs the same unroll over the stored sequences, in truncated-BPTT chunks started from the
hidden states recorded during the rollout, so the log-probabilities, the KL and the
Fisher-vector products are those of exactly the policy that acted.

Shapes: rollouts are time-major, ``(T, B)`` for scalars and ``(T, B, A)`` for actions, where
``B`` counts every (environment, follower) pair. ``T`` is the rollout length in control steps.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import torch
from pydantic import model_validator
from torch import nn

from fieldbci.learning.config import LearnerConfig

logger = logging.getLogger(__name__)

DistFn = Callable[[], tuple[torch.Tensor, torch.Tensor]]
"""Recomputes ``(mean (..., A), log_std (A,) or (..., A))`` of every stored sample."""


class TrpoConfig(LearnerConfig):
    """Hyper-parameters of the TRPO policy step and its value function."""

    max_kl: float = 0.01
    """Trust region: bound on the mean KL(old || new) per sample (nats)."""
    cg_iters: int = 10
    """Conjugate-gradient iterations for the natural gradient direction."""
    cg_damping: float = 0.1
    """Tikhonov damping added to the Fisher matrix (keeps CG well conditioned)."""
    cg_residual_tol: float = 1e-10
    """Stop CG once the squared residual falls below this."""
    backtrack_iters: int = 10
    """Line-search trials; each halves (``backtrack_coeff``) the step."""
    backtrack_coeff: float = 0.5
    """Step shrink factor per line-search trial."""
    accept_ratio: float = 0.1
    """Accept a step only if actual / expected surrogate improvement exceeds this."""
    fvp_fraction: float = 0.25
    """Fraction of the batch columns used for Fisher-vector products (cheaper, unbiased)."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE bias/variance trade-off."""
    vf_lr: float = 1e-3
    """Adam learning rate of the value function."""
    vf_epochs: int = 5
    """Passes over the batch for value regression per iteration."""
    vf_minibatch: int = 4096
    """Value regression minibatch size (samples)."""
    entropy_coef: float = 0.0
    """Entropy bonus added to the surrogate (0 = plain TRPO)."""
    normalize_advantages: bool = True
    """Standardise advantages over the batch before the step."""

    @model_validator(mode="after")
    def _check_trpo(self) -> TrpoConfig:
        if not 0.0 < self.max_kl < 1.0:
            raise ValueError(f"max_kl must be in (0, 1), got {self.max_kl}")
        if not 0.0 < self.fvp_fraction <= 1.0:
            raise ValueError(f"fvp_fraction must be in (0, 1], got {self.fvp_fraction}")
        if not (0.0 <= self.gamma <= 1.0 and 0.0 <= self.gae_lambda <= 1.0):
            raise ValueError("gamma and gae_lambda must be in [0, 1]")
        if self.cg_iters < 1 or self.vf_epochs < 0 or self.vf_minibatch < 1:
            raise ValueError("cg_iters and vf_minibatch must be >= 1, vf_epochs >= 0")
        return self


class TrpoStats(NamedTuple):
    """What one TRPO step did."""

    surrogate_before: float
    surrogate_after: float
    expected_improvement: float
    kl: float
    step_fraction: float
    """Fraction of the full natural step taken (0 if the line search rejected every trial)."""
    accepted: bool


def gae_advantages(
    rewards: torch.Tensor,
    values: torch.Tensor,
    next_values: torch.Tensor,
    ends: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over a time-major rollout.

    Args:
        rewards: ``(T, B)`` reward of step t.
        values: ``(T, B)`` V(s_t).
        next_values: ``(T, B)`` V(s_{t+1}) of the state the step led to. Episodes here end by
            the fixed horizon (truncation, not termination), so at an episode's last step this
            is the value of the true final state, not 0: the return is bootstrapped there.
            Pass 0 only for a real terminal state.
        ends: ``(T, B)`` 1 where the trajectory is cut after step t (episode end or the last
            step of the rollout): advantages do not flow back across it.

    Returns:
        ``(advantages, returns)``, both ``(T, B)``; ``returns = advantages + values`` is the
        regression target of the value function.
    """
    if rewards.shape != values.shape or values.shape != next_values.shape:
        raise ValueError(
            f"gae shapes differ: rewards {tuple(rewards.shape)}, values {tuple(values.shape)}, "
            f"next_values {tuple(next_values.shape)}"
        )
    if ends.shape != rewards.shape:
        raise ValueError(f"gae ends shape {tuple(ends.shape)} != {tuple(rewards.shape)}")
    n_steps = rewards.shape[0]
    cont = 1.0 - ends.to(rewards.dtype)
    deltas = rewards + gamma * next_values - values
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in range(n_steps - 1, -1, -1):
        running = deltas[t] + gamma * lam * cont[t] * running
        advantages[t] = running
    return advantages, advantages + values


def conjugate_gradient(
    matvec: Callable[[torch.Tensor], torch.Tensor],
    b: torch.Tensor,
    iters: int,
    residual_tol: float = 1e-10,
) -> torch.Tensor:
    """Solve ``A x = b`` for symmetric positive definite ``A`` given only ``x -> A x``."""
    x = torch.zeros_like(b)
    r = b.clone()
    p = b.clone()
    rr = torch.dot(r, r)
    for _ in range(iters):
        if float(rr) < residual_tol:
            break
        ap = matvec(p)
        alpha = rr / torch.dot(p, ap)
        x = x + alpha * p
        r = r - alpha * ap
        rr_new = torch.dot(r, r)
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x


def flat_params(params: Sequence[nn.Parameter]) -> torch.Tensor:
    """All parameters as one flat vector (a copy)."""
    return torch.cat([p.detach().reshape(-1) for p in params])


def set_flat_params(params: Sequence[nn.Parameter], flat: torch.Tensor) -> None:
    """Write a flat vector back into the parameters, in order."""
    offset = 0
    with torch.no_grad():
        for p in params:
            n = p.numel()
            p.copy_(flat[offset : offset + n].view_as(p))
            offset += n
    if offset != flat.numel():
        raise ValueError(f"flat vector has {flat.numel()} entries, parameters {offset}")


def flat_grad(
    output: torch.Tensor,
    params: Sequence[nn.Parameter],
    *,
    create_graph: bool = False,
    retain_graph: bool | None = None,
) -> torch.Tensor:
    """Gradient of a scalar w.r.t. the parameters as a flat vector (zeros where unused)."""
    grads = torch.autograd.grad(
        output,
        list(params),
        create_graph=create_graph,
        retain_graph=retain_graph,
        allow_unused=True,
    )
    return torch.cat(
        [
            (g if g is not None else torch.zeros_like(p)).reshape(-1)
            for g, p in zip(grads, params, strict=True)
        ]
    )


def gaussian_log_prob(
    mean: torch.Tensor, log_std: torch.Tensor, action: torch.Tensor
) -> torch.Tensor:
    """Log-density of a diagonal Gaussian, summed over the last (action) axis."""
    log_std = log_std.expand_as(mean)
    z = (action - mean) * torch.exp(-log_std)
    return (-0.5 * z.pow(2) - log_std - 0.5 * math.log(2.0 * math.pi)).sum(-1)


def gaussian_entropy(log_std: torch.Tensor, shape: torch.Size) -> torch.Tensor:
    """Entropy of a diagonal Gaussian, summed over the action axis, broadcast to ``shape[:-1]``."""
    per_dim = log_std.expand(shape) + 0.5 * math.log(2.0 * math.pi * math.e)
    return per_dim.sum(-1)


def gaussian_kl(
    mean_old: torch.Tensor,
    log_std_old: torch.Tensor,
    mean_new: torch.Tensor,
    log_std_new: torch.Tensor,
) -> torch.Tensor:
    """KL(old || new) of diagonal Gaussians, summed over the action axis."""
    log_std_old = log_std_old.expand_as(mean_old)
    log_std_new = log_std_new.expand_as(mean_new)
    var_old = torch.exp(2.0 * log_std_old)
    var_new = torch.exp(2.0 * log_std_new)
    kl = (
        log_std_new
        - log_std_old
        + (var_old + (mean_old - mean_new).pow(2)) / (2.0 * var_new)
        - 0.5
    )
    return kl.sum(-1)


def _masked_mean(x: torch.Tensor, weights: torch.Tensor | None) -> torch.Tensor:
    if weights is None:
        return x.mean()
    return (x * weights).sum() / weights.sum().clamp_min(1e-8)


def trpo_step(
    params: Sequence[nn.Parameter],
    dist_fn: DistFn,
    actions: torch.Tensor,
    advantages: torch.Tensor,
    old_mean: torch.Tensor,
    old_log_std: torch.Tensor,
    config: TrpoConfig,
    *,
    weights: torch.Tensor | None = None,
    fvp_dist_fn: DistFn | None = None,
    fvp_old: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> TrpoStats:
    """One TRPO update of ``params`` in place.

    Maximises the importance-sampled surrogate ``E[pi/pi_old * A]`` (plus an optional entropy
    bonus) subject to ``E[KL(pi_old || pi)] <= max_kl``: the natural-gradient direction comes
    from conjugate gradient on Fisher-vector products (Hessian-vector products of the KL at
    the old policy), scaled to the trust-region boundary, then a backtracking line search
    accepts the first trial that both improves the surrogate and satisfies the KL bound.

    Args:
        params: the parameters being optimised (the actor's, belief included if recurrent).
        dist_fn: recomputes ``(mean, log_std)`` for every stored sample from current params.
        actions, old_mean: ``(..., A)`` taken actions and the mean that produced them.
        old_log_std: ``(A,)`` the log-std that produced them.
        advantages: ``(...)`` advantage of each sample.
        weights: optional ``(...)`` sample weights (0 for padding).
        fvp_dist_fn, fvp_old: optional closure and old ``(mean, log_std)`` over a subset of the
            samples, used for the Fisher products only (they dominate the cost).

    Returns:
        ``TrpoStats``; on rejection the parameters are left exactly as they were.
    """
    if actions.shape != old_mean.shape:
        raise ValueError(f"actions {tuple(actions.shape)} vs old_mean {tuple(old_mean.shape)}")
    if advantages.shape != actions.shape[:-1]:
        raise ValueError(
            f"advantages {tuple(advantages.shape)} must be actions' leading shape "
            f"{tuple(actions.shape[:-1])}"
        )
    params = list(params)
    old_mean = old_mean.detach()
    old_log_std = old_log_std.detach()
    adv = advantages.detach()
    if config.normalize_advantages:
        mu = _masked_mean(adv, weights)
        sd = _masked_mean((adv - mu).pow(2), weights).sqrt()
        adv = (adv - mu) / (sd + 1e-8)
    old_logp = gaussian_log_prob(old_mean, old_log_std, actions).detach()

    def surrogate(mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
        ratio = torch.exp(gaussian_log_prob(mean, log_std, actions) - old_logp)
        value = _masked_mean(ratio * adv, weights)
        if config.entropy_coef:
            value = value + config.entropy_coef * _masked_mean(
                gaussian_entropy(log_std, mean.shape), weights
            )
        return value

    def mean_kl(mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
        return _masked_mean(gaussian_kl(old_mean, old_log_std, mean, log_std), weights)

    mean, log_std = dist_fn()
    surr = surrogate(mean, log_std)
    grad = flat_grad(surr, params)
    surr_before = float(surr.detach())

    f_fn = fvp_dist_fn if fvp_dist_fn is not None else dist_fn
    if fvp_old is not None:
        f_old_mean, f_old_log_std = fvp_old[0].detach(), fvp_old[1].detach()
        f_weights = None
    else:
        f_old_mean, f_old_log_std, f_weights = old_mean, old_log_std, weights
    f_mean, f_log_std = f_fn()
    kl_for_fvp = _masked_mean(
        gaussian_kl(f_old_mean, f_old_log_std, f_mean, f_log_std), f_weights
    )
    kl_grad = flat_grad(kl_for_fvp, params, create_graph=True)

    def fvp(v: torch.Tensor) -> torch.Tensor:
        hv = flat_grad(torch.dot(kl_grad, v), params, retain_graph=True)
        return hv + config.cg_damping * v

    if not torch.isfinite(grad).all() or float(grad.norm()) == 0.0:
        logger.warning("TRPO: zero or non-finite policy gradient; step skipped")
        return TrpoStats(surr_before, surr_before, 0.0, 0.0, 0.0, False)
    direction = conjugate_gradient(fvp, grad, config.cg_iters, config.cg_residual_tol)
    shs = 0.5 * torch.dot(direction, fvp(direction))
    if not torch.isfinite(shs) or float(shs) <= 0.0:
        logger.warning("TRPO: non-positive curvature %.3g; step skipped", float(shs))
        return TrpoStats(surr_before, surr_before, 0.0, 0.0, 0.0, False)
    # Largest step along the natural direction with quadratic KL model == max_kl.
    step_scale = torch.sqrt(shs / config.max_kl)
    full_step = direction / step_scale
    expected_full = float(torch.dot(grad, full_step))

    old_flat = flat_params(params)
    fraction = 1.0
    with torch.no_grad():
        for _ in range(config.backtrack_iters):
            set_flat_params(params, old_flat + fraction * full_step)
            new_mean, new_log_std = dist_fn()
            surr_new = float(surrogate(new_mean, new_log_std))
            kl_new = float(mean_kl(new_mean, new_log_std))
            improvement = surr_new - surr_before
            expected = expected_full * fraction
            ok_kl = math.isfinite(kl_new) and kl_new <= config.max_kl
            ok_improve = improvement > 0.0 and improvement / max(expected, 1e-12) > (
                config.accept_ratio
            )
            if ok_kl and ok_improve:
                return TrpoStats(surr_before, surr_new, expected, kl_new, fraction, True)
            fraction *= config.backtrack_coeff
    set_flat_params(params, old_flat)
    logger.info("TRPO: line search rejected every trial; parameters unchanged")
    return TrpoStats(surr_before, surr_before, expected_full, 0.0, 0.0, False)


def fit_value(
    value_fn: nn.Module,
    optimizer: torch.optim.Optimizer,
    inputs: torch.Tensor,
    returns: torch.Tensor,
    config: TrpoConfig,
    generator: torch.Generator | None = None,
) -> float:
    """Regress ``value_fn(inputs) -> returns`` (MSE) with minibatch Adam; returns last loss.

    ``inputs`` is ``(S, F)``, ``returns`` ``(S,)`` (flatten the rollout first).
    """
    if inputs.shape[0] != returns.shape[0]:
        raise ValueError(f"value inputs {inputs.shape[0]} rows, returns {returns.shape[0]}")
    n = inputs.shape[0]
    inputs = inputs.detach()
    returns = returns.detach()
    last = float("nan")
    for _ in range(config.vf_epochs):
        order = torch.randperm(n, generator=generator)
        for start in range(0, n, config.vf_minibatch):
            idx = order[start : start + config.vf_minibatch]
            pred = value_fn(inputs[idx]).reshape(-1)
            loss = (pred - returns[idx]).pow(2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            last = float(loss.detach())
    return last
