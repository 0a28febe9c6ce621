"""MAGAIL trains end to end on the formation POMDP and beats an untrained actor."""

from __future__ import annotations

import pytest
import torch

from fieldbci.errors import FieldbciError
from fieldbci.learning.algos import TRAINERS
from fieldbci.learning.algos.gail_common import (
    Discriminators,
    columns_to_followers,
    followers_to_columns,
)
from fieldbci.learning.algos.magail import MagailTrainer
from fieldbci.learning.demos import generate_demos
from fieldbci.learning.env import EnvConfig, FormationEnv
from fieldbci.learning.policy import evaluate_actor
from fieldbci.mission import load_mission

HORIZON = 200


def test_magail_trains_end_to_end_and_improves() -> None:
    mission = load_mission("missions/tiny.yaml")
    demos = generate_demos(
        mission, 16, env_config=EnvConfig(n_envs=16, horizon_steps=HORIZON, seed=1), seed=1
    )
    eval_env = FormationEnv(mission, EnvConfig(n_envs=16, horizon_steps=HORIZON, seed=99))
    env = FormationEnv(mission, EnvConfig(n_envs=8, horizon_steps=HORIZON, seed=2))
    assert TRAINERS["magail"] is MagailTrainer
    tr = MagailTrainer(env=env, demos=demos, config={"bc_warmstart_steps": 200, "bc_batch": 8}, seed=0)
    untrained = evaluate_actor(tr.actor, eval_env, HORIZON)
    seen: list[dict[str, float]] = []
    tr.train(3 * HORIZON * 8, seen.append)
    trained = evaluate_actor(tr.actor, eval_env, HORIZON)
    assert len(seen) == 3 and seen[-1]["env_steps"] == 3 * HORIZON * 8
    assert {"normalized_reward", "disc_acc", "disc_loss", "kl"} <= set(seen[-1])
    assert all(f["kl"] <= tr.config.trpo.max_kl + 1e-6 for f in seen)
    assert trained["normalized_reward"] > untrained["normalized_reward"] + 0.1, (untrained, trained)
    assert trained["slot_error_m"] < 0.5 * untrained["slot_error_m"], (untrained, trained)
    with pytest.raises(FieldbciError, match="trpo.max_kl: max_kl must be in"):
        MagailTrainer(env=env, demos=demos, config={"trpo": {"max_kl": 2.0}}, seed=0)


def test_per_follower_discriminators_are_independent() -> None:
    torch.manual_seed(0)
    disc = Discriminators(n_followers=3, feat_dim=4, act_dim=3, hidden=8)
    feats, acts = torch.randn(3, 10, 4), torch.randn(3, 10, 3)
    base = disc.logits(feats, acts)
    feats2 = feats.clone()
    feats2[1] += 5.0  # change only follower 1's samples
    out = disc.logits(feats2, acts)
    assert torch.equal(out[0], base[0]) and torch.equal(out[2], base[2])
    assert not torch.allclose(out[1], base[1])
    # Reward = -log D = softplus(-logit): higher where D says "expert".
    r = disc.reward(feats, acts, clip=10.0)
    assert torch.allclose(r, torch.nn.functional.softplus(-base).clamp(0, 10))
    x = torch.arange(2 * 6 * 2, dtype=torch.float32).reshape(2, 6, 2)  # (T=2, E*N=6, .)
    assert torch.equal(followers_to_columns(columns_to_followers(x, 3), 2), x)
