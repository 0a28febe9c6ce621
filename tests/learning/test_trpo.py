"""TRPO pieces against exact numbers: GAE, conjugate gradient, the KL bound of each step."""

from __future__ import annotations

import torch
from torch import nn

from fieldbci.learning.trpo import (
    TrpoConfig,
    conjugate_gradient,
    gae_advantages,
    gaussian_kl,
    gaussian_log_prob,
    trpo_step,
)


def test_gae_matches_hand_computation() -> None:
    # One column, 3 steps, episode truncated after step 1 (bootstrapped with V=5), then one
    # step of a new episode cut at the rollout end (bootstrapped with V=2).
    gamma, lam = 0.9, 0.5
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[0.5], [1.0], [1.5]])
    next_values = torch.tensor([[1.0], [5.0], [2.0]])
    ends = torch.tensor([[0.0], [1.0], [1.0]])
    adv, ret = gae_advantages(rewards, values, next_values, ends, gamma, lam)
    d2 = 3.0 + 0.9 * 2.0 - 1.5  # 3.3
    d1 = 2.0 + 0.9 * 5.0 - 1.0  # 5.5
    d0 = 1.0 + 0.9 * 1.0 - 0.5  # 1.4
    a1 = d1  # cut after step 1: nothing flows back from step 2
    a0 = d0 + gamma * lam * a1  # 1.4 + 0.45 * 5.5 = 3.875
    expected = torch.tensor([[a0], [a1], [d2]])
    assert torch.allclose(adv, expected, atol=1e-6)
    assert torch.allclose(adv, torch.tensor([[3.875], [5.5], [3.3]]), atol=1e-6)
    assert torch.allclose(ret, expected + values, atol=1e-6)


def test_gae_lambda_one_is_discounted_return_minus_value() -> None:
    rewards = torch.tensor([[1.0], [1.0], [1.0], [1.0]])
    values = torch.zeros(4, 1)
    next_values = torch.zeros(4, 1)
    ends = torch.tensor([[0.0], [0.0], [0.0], [1.0]])
    adv, _ = gae_advantages(rewards, values, next_values, ends, 0.5, 1.0)
    assert torch.allclose(adv[:, 0], torch.tensor([1.875, 1.75, 1.5, 1.0]))


def test_conjugate_gradient_solves_spd_system() -> None:
    a = torch.tensor([[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 2.0]], dtype=torch.float64)
    x_true = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    b = a @ x_true
    x = conjugate_gradient(lambda v: a @ v, b, iters=3, residual_tol=0.0)
    # Exact in n iterations for an n x n SPD system (in exact arithmetic).
    assert torch.allclose(x, x_true, atol=1e-10)
    assert torch.allclose(x, torch.linalg.solve(a, b), atol=1e-10)


def test_gaussian_kl_matches_closed_form_and_is_zero_on_itself() -> None:
    m0 = torch.tensor([[0.0, 1.0]])
    m1 = torch.tensor([[1.0, 1.0]])
    ls0 = torch.log(torch.tensor([1.0, 2.0]))
    ls1 = torch.log(torch.tensor([2.0, 2.0]))
    # dim0: log(2/1) + (1 + 1)/(2*4) - 0.5 ; dim1: 0 + 4/8 - 0.5 = 0
    expected = torch.log(torch.tensor(2.0)) + 0.25 - 0.5
    assert torch.allclose(gaussian_kl(m0, ls0, m1, ls1), expected.reshape(1))
    assert float(gaussian_kl(m0, ls0, m0, ls0)) == 0.0
    lp = gaussian_log_prob(torch.zeros(1, 1), torch.zeros(1), torch.zeros(1, 1))
    assert torch.allclose(lp, torch.tensor([-0.9189385]), atol=1e-6)


class _Gru(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.gru = nn.GRU(4, 16)
        self.head = nn.Linear(16, 2)
        self.log_std = nn.Parameter(torch.zeros(2))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out, _ = self.gru(obs)
        return self.head(out)


def _kl_bound_holds(actor: nn.Module, obs: torch.Tensor) -> None:
    torch.manual_seed(1)
    config = TrpoConfig(max_kl=0.01)
    target = torch.tensor([1.0, -1.0])

    def dist() -> tuple[torch.Tensor, torch.Tensor]:
        return actor(obs), actor.log_std

    params = list(actor.parameters())
    for _ in range(5):
        with torch.no_grad():
            mean, log_std = dist()
            actions = mean + torch.randn_like(mean) * log_std.exp()
        # Reward actions close to the target: a real learning signal.
        adv = -(actions - target).pow(2).sum(-1)
        stats = trpo_step(params, dist, actions, adv, mean, log_std.detach(), config)
        with torch.no_grad():
            new_mean, new_ls = dist()
            kl = float(gaussian_kl(mean, log_std, new_mean, new_ls).mean())
        assert stats.accepted
        assert kl <= config.max_kl + 1e-6
        assert abs(kl - stats.kl) < 1e-5
        assert kl > 1e-4  # the step actually moved the policy
        assert stats.surrogate_after > stats.surrogate_before


def test_kl_bound_holds_after_each_step_feedforward() -> None:
    torch.manual_seed(0)
    actor = nn.Sequential(nn.Linear(4, 32), nn.Tanh(), nn.Linear(32, 2))
    actor.log_std = nn.Parameter(torch.zeros(2))  # type: ignore[assignment]
    _kl_bound_holds(actor, torch.randn(256, 4))


def test_kl_bound_holds_after_each_step_recurrent() -> None:
    torch.manual_seed(0)
    _kl_bound_holds(_Gru(), torch.randn(20, 16, 4))


def test_rejected_step_leaves_parameters_untouched() -> None:
    torch.manual_seed(0)
    lin = nn.Linear(3, 2)
    log_std = nn.Parameter(torch.zeros(2))
    obs = torch.randn(64, 3)
    params = [*lin.parameters(), log_std]
    before = [p.detach().clone() for p in params]

    def dist() -> tuple[torch.Tensor, torch.Tensor]:
        return lin(obs), log_std

    with torch.no_grad():
        mean = lin(obs)
    actions = mean + torch.randn_like(mean)
    # A zero-advantage batch gives no direction: the step must not move anything.
    stats = trpo_step(
        params, dist, actions, torch.zeros(64), mean, log_std.detach(),
        TrpoConfig(normalize_advantages=False),
    )
    assert not stats.accepted
    for p, q in zip(params, before, strict=True):
        assert torch.equal(p.detach(), q)
