"""ILPO: latent policy from expert observations only, then action remapping; beats untrained."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fieldbci.errors import FieldbciError
from fieldbci.learning.algos import TRAINERS
from fieldbci.learning.algos.ilpo import IlpoActor, IlpoTrainer
from fieldbci.learning.demos import generate_demos
from fieldbci.learning.env import EnvConfig, FormationEnv
from fieldbci.learning.nets import build_actor
from fieldbci.learning.policy import evaluate_actor
from fieldbci.mission import load_mission

HORIZON = 200


def test_ilpo_trains_end_to_end_and_improves() -> None:
    mission = load_mission("missions/tiny.yaml")
    demos = generate_demos(
        mission, 16, env_config=EnvConfig(n_envs=16, horizon_steps=HORIZON, seed=1), seed=1
    )
    # Stage 1 must not read the expert's actions: poison them.
    demos.act[:] = float("nan")
    assert TRAINERS["ilpo"] is IlpoTrainer
    env = FormationEnv(mission, EnvConfig(n_envs=8, horizon_steps=HORIZON, seed=2))
    tr = IlpoTrainer(env=env, demos=demos, config={"latent_steps": 500}, seed=0)

    def evaluate() -> dict[str, float]:
        ev = FormationEnv(mission, EnvConfig(n_envs=16, horizon_steps=HORIZON, seed=99))
        return evaluate_actor(tr.actor, ev, HORIZON)

    assert tr.actor.remap_kind == "continuous"
    untrained = evaluate()
    hist = tr.train(16000)
    trained = evaluate()
    stage1 = hist[0]
    assert stage1["latent_min_loss"] < 0.5 * stage1["latent_min_loss_first"], stage1
    assert stage1["latent_exp_loss"] < stage1["latent_exp_loss_first"], stage1
    assert hist[-1]["env_steps"] >= 16000
    # The untrained continuous remap outputs about 0 m/s offset, i.e. the broadcast command
    # itself (normalized reward 1.0 by the master-command rule, slot error 2.42 m): only the
    # slot error can show learning. Measured 2.42 -> 1.73 m at 16000 steps (seed 0); the
    # world's correlated navigation error puts a floor under every slot error.
    assert trained["slot_error_m"] < untrained["slot_error_m"] - 0.4, (untrained, trained)
    assert trained["normalized_reward"] > 0.85, trained


def test_continuous_remap_round_trips_and_old_specs_keep_primitives() -> None:
    torch.manual_seed(0)
    actor = IlpoActor(25, n_latent=5, hidden=16, remap="continuous")
    clone = build_actor(actor.spec())
    clone.load_state_dict(actor.state_dict())
    obs = torch.randn(7, 25)
    assert torch.equal(actor(obs), clone(obs))
    z = actor.latent_logits(obs).argmax(-1)
    assert torch.allclose(actor(obs), obs[:, 6:9] + actor.remap_logits(obs, z))
    old = IlpoActor(25, n_latent=5, hidden=16).spec()
    old.pop("remap")  # a checkpoint written before the continuous remap
    assert build_actor(old).remap_kind == "primitives"


@pytest.mark.parametrize("obs", ["plan_cmd", "raw"])
def test_ilpo_takes_every_layout_with_the_master_command_and_refuses_raw(obs: str) -> None:
    """Its primitives are offsets from the master command: plan_cmd (the command predicted along
    the flight plan, same features) trains; raw (no command) is a clear error naming the layouts."""
    mission = load_mission("missions/tiny.yaml")
    cfg = EnvConfig(n_envs=4, horizon_steps=40, seed=1, obs=obs)
    demos = generate_demos(mission, 4, env_config=cfg, seed=1)
    env = FormationEnv(mission, cfg)
    if obs == "raw":
        with pytest.raises(FieldbciError, match="master command .*engineered, plan, plan_cmd.*not 'raw'"):
            IlpoTrainer(env=env, demos=demos, config={"latent_steps": 5}, seed=0)
        return
    tr = IlpoTrainer(env=env, demos=demos, config={"latent_steps": 20}, seed=0)
    hist = tr.train(160)
    assert hist[-1]["env_steps"] >= 160 and np.isfinite(hist[0]["latent_min_loss"])


def test_ilpo_actor_round_trips_through_its_spec() -> None:
    torch.manual_seed(0)
    actor = IlpoActor(25, n_latent=5, hidden=16, delta_mps=1.5)
    with torch.no_grad():
        actor.delta_scale.fill_(0.3)
    clone = build_actor(actor.spec())
    assert isinstance(clone, IlpoActor)
    clone.load_state_dict(actor.state_dict())
    obs = torch.randn(7, 25)
    out = actor(obs)
    assert torch.equal(out, clone(obs))
    # Every action is the broadcast master command plus one primitive.
    rel = out - obs[:, 6:9]
    dist = torch.cdist(rel, actor.primitives)
    assert float(dist.min(dim=1).values.max()) < 1e-5
