from __future__ import annotations

import pytest

from fieldbci.errors import FieldbciError
from fieldbci.learning.algos import TRAINERS
from fieldbci.learning.demos import Demos, generate_demos
from fieldbci.learning.env import EnvConfig, FormationEnv
from fieldbci.learning.policy import evaluate_actor
from fieldbci.mission import Mission

H = 120


@pytest.fixture(scope="module")
def demos(tiny: Mission) -> Demos:
    return generate_demos(tiny, 12, env_config=EnvConfig(horizon_steps=H), seed=0)


@pytest.mark.parametrize(("algo", "cfg", "factor"), [
    ("bc", {"updates_per_iter": 150}, 0.3),
    # The small GRU gets 300 updates in all: it must still cut the error by more than half.
    ("bc_rnn", {"updates_per_iter": 100, "rnn_batch_sequences": 16, "belief_dim": 32, "rnn_hidden": 32, "lr": 3e-3}, 0.45),
])
def test_bc_learns(algo: str, cfg: dict[str, object], factor: float, tiny: Mission, demos: Demos) -> None:
    env = FormationEnv(tiny, EnvConfig(n_envs=8, horizon_steps=H, seed=11))
    trainer = TRAINERS[algo](env=env, demos=demos, config=cfg, seed=0)
    assert trainer.actor.recurrent == (algo == "bc_rnn")
    untrained = evaluate_actor(trainer.actor, env, H)
    figs: list[dict[str, float]] = []
    trainer.train(3 * 8 * H, figs.append)
    assert len(figs) == 3 and figs[-1]["env_steps"] == 3 * 8 * H
    assert figs[-1]["bc_loss_last"] < 0.3 * figs[0]["bc_loss_first"]
    trained = evaluate_actor(trainer.actor, env, H)
    # Untrained actors hover in place; the trained one follows its slot.
    assert trained["slot_error_m"] < factor * untrained["slot_error_m"]
    assert trained["normalized_reward"] > untrained["normalized_reward"] + 0.05


def test_unknown_config_key(tiny: Mission, demos: Demos) -> None:
    env = FormationEnv(tiny, EnvConfig(n_envs=2, horizon_steps=H))
    with pytest.raises(FieldbciError, match="learning_rate: unknown key"):
        TRAINERS["bc"](env=env, demos=demos, config={"learning_rate": 1.0}, seed=0)
