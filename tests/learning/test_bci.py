"""BCI: memory beats a feed-forward policy (on the raw observation, three seeds), regularisers
train, discriminator learns."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fieldbci.errors import FieldbciError
from fieldbci.learning.algos import TRAINERS
from fieldbci.learning.algos.bci import BciTrainer, chunked_unroll
from fieldbci.learning.demos import Demos, generate_demos
from fieldbci.learning.env import EnvConfig, FormationEnv
from fieldbci.learning.policy import evaluate_actor
from fieldbci.mission import load_mission
from fieldbci.mission.loader import Mission

HORIZON = 200


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission("missions/tiny.yaml")


@pytest.fixture(scope="module")
def demos(mission: Mission) -> Demos:
    cfg = EnvConfig(n_envs=16, horizon_steps=HORIZON, seed=1)
    return generate_demos(mission, 16, env_config=cfg, seed=1)


def _env(mission: Mission, seed: int, n_envs: int = 8, loss: float = 0.0) -> FormationEnv:
    return FormationEnv(
        mission, EnvConfig(n_envs=n_envs, horizon_steps=HORIZON, seed=seed, extra_loss_prob=loss)
    )


def test_registered_and_unknown_config_key_is_a_clear_error(mission: Mission, demos: Demos) -> None:
    assert TRAINERS["bci"] is BciTrainer
    with pytest.raises(FieldbciError, match="bad config(.|\n)*zeta_fwd: unknown key"):
        BciTrainer(env=_env(mission, 2), demos=demos, config={"zeta_fwd": 1.0}, seed=0)
    with pytest.raises(FieldbciError, match="bptt_chunk"):
        BciTrainer(env=_env(mission, 2), demos=demos, config={"bptt_chunk": 7}, seed=0)


def test_chunked_unroll_reproduces_the_acting_policy(mission: Mission, demos: Demos) -> None:
    torch.manual_seed(0)
    tr = BciTrainer(env=_env(mission, 3, n_envs=4), demos=demos, config={"bc_warmstart_steps": 0}, seed=0)
    ro = tr.collect()
    assert ro.h_in is not None and ro.belief is not None
    with torch.no_grad():
        means, beliefs = chunked_unroll(tr.actor, ro.obs, ro.prev_action, ro.h_in, ro.starts, 25)
    assert torch.allclose(means, ro.means, atol=1e-5)
    assert torch.allclose(beliefs, ro.belief, atol=1e-5)
    # The beliefs carry history: zeroing it at chunk starts changes them.
    with torch.no_grad():
        _, cold = chunked_unroll(
            tr.actor, ro.obs, ro.prev_action, torch.zeros_like(ro.h_in), ro.starts, 25
        )
    assert float((cold - ro.belief).abs().max()) > 1e-3


def test_each_regulariser_lowers_its_loss(mission: Mission, demos: Demos) -> None:
    tr = BciTrainer(
        env=_env(mission, 4, n_envs=4), demos=demos,
        config={"bc_warmstart_steps": 0, "aux_steps": 10, "aux_max_kl": 0.0,
                "aux_env_fraction": 1.0, "expert_seqs": 4},
        seed=0,
    )
    ro = tr.collect()  # one fixed batch: the losses move only because psi and the heads do

    def measure() -> dict[str, float]:
        tr.gen.manual_seed(123)  # the same expert sequences every time
        with torch.no_grad():
            return {k: float(v) for k, v in tr.belief_losses(ro).items()}

    first = measure()
    for _ in range(4):
        tr._after_policy_step(ro)
    last = measure()
    # Forward/backward prediction errors fall; E log Q(a_E | a_G) (hence the MI bound) rises.
    assert last["forward"] < 0.8 * first["forward"], (first, last)
    assert last["backward"] < 0.8 * first["backward"], (first, last)
    assert last["mi_logq"] > first["mi_logq"] + 0.5, (first, last)


def test_discriminator_learns_and_trpo_keeps_its_bound(mission: Mission, demos: Demos) -> None:
    tr = BciTrainer(
        env=_env(mission, 6), demos=demos,
        config={"bc_warmstart_steps": 0, "disc_steps": 10, "disc_lr": 1e-3, "aux_steps": 1},
        seed=0,
    )
    hist = [tr.train_iteration() for _ in range(5)]
    first, last = hist[0], hist[-1]
    # An untrained agent is easy to tell from the expert: the discriminators learn it.
    assert last["disc_loss"] < first["disc_loss"] - 0.02, (first, last)
    assert last["disc_acc"] > 0.6, last
    assert all(h["kl"] <= tr.config.trpo.max_kl + 1e-6 for h in hist)
    assert sum(h["trpo_accepted"] for h in hist[1:]) >= 3


def test_switched_off_terms_are_not_trained(mission: Mission, demos: Demos) -> None:
    tr = BciTrainer(
        env=_env(mission, 5, n_envs=4), demos=demos,
        config={"bc_warmstart_steps": 0, "zeta_forward": 0.0, "zeta_backward": 0.0,
                "zeta_mi": 0.0, "adv_belief_weight": 0.0},
        seed=0,
    )
    before = [p.detach().clone() for p in tr.fwd_head.parameters()]
    q_before = [p.detach().clone() for p in tr.q_net.parameters()]
    figures = tr.train_iteration()
    assert "loss_forward" not in figures and "mi_logq" not in figures
    for p, q in zip(tr.fwd_head.parameters(), before, strict=True):
        assert torch.equal(p.detach(), q)
    for p, q in zip(tr.q_net.parameters(), q_before, strict=True):
        assert torch.equal(p.detach(), q)
    assert np.isfinite(figures["disc_loss"])


def test_memory_matters_on_the_raw_observation_three_seeds(mission: Mission) -> None:
    """Raw layout (no dead-reckoning, no master command, no phase), 80 % extra broadcast loss:
    BCI's recurrent belief against the feed-forward MAGAIL actor, same demonstrations, same
    500-step BC warm start, one adversarial iteration each, seeds 0-2, every seed asserted."""
    loss = 0.8
    won = []
    for seed in (0, 1, 2):
        cfg = EnvConfig(n_envs=16, horizon_steps=HORIZON, seed=seed, extra_loss_prob=loss, obs="raw")
        demos = generate_demos(mission, 32, env_config=cfg, seed=seed, noise_std_mps=0.5)
        scores = {}
        for algo in ("bci", "magail"):
            env = FormationEnv(mission, EnvConfig(n_envs=8, horizon_steps=HORIZON, seed=seed + 2,
                                                  extra_loss_prob=loss, obs="raw"))
            tr = TRAINERS[algo](env=env, demos=demos, config={"bc_warmstart_steps": 500, "bc_window": 100},
                                seed=seed)
            tr.train(1)
            ev_env = FormationEnv(mission, EnvConfig(n_envs=32, horizon_steps=HORIZON, seed=1000 + seed,
                                                     extra_loss_prob=loss, obs="raw"))
            scores[algo] = evaluate_actor(tr.actor, ev_env, HORIZON)
        won.append(scores["bci"]["normalized_reward"] - scores["magail"]["normalized_reward"])
    # Measured before the merge with the rigid-slot reward and the channel's own radio stream:
    # BCI 0.667 / 0.752 / 0.710 vs MAGAIL 0.435 / 0.585 / 0.558 (master-command rule); after it,
    # margins 0.19 / 0.063 / 0.092 (rigid-slot rule). Slot errors at this budget are 4-5.5 m for
    # both and do not order. BCI must win in every seed, and clearly on average.
    assert all(d > 0.03 for d in won), won
    assert sum(won) / len(won) > 0.08, won
