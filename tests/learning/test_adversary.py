"""The adversarial path is checked by something: the discriminator learns, and its reward alone
teaches a policy (while the same reward with its sign flipped drives the policy away).

The task: `tiny.yaml` slowed to 3 m/s, 200-step episodes, MAGAIL with no BC warm start and no
BC term, so the policy can only learn from the discriminator's reward. Figures are the policy
mean's slot error and its distance to the privileged expert's action on held-out envs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from fieldbci.learning.algos.magail import MagailTrainer
from fieldbci.learning.demos import Demos, generate_demos
from fieldbci.learning.env import EnvConfig, FormationEnv
from fieldbci.mission import Mission, load_mission

HORIZON = 200
ITERS = 25
FLIPPED_ITERS = 20
FROM_SCRATCH = {
    "bc_warmstart_steps": 0, "bc_reg_steps": 0, "init_log_std": 0.0, "trpo": {"max_kl": 0.05},
    "soft_labels": False, "reward_form": "logit",
}


@pytest.fixture(scope="module")
def slow_tiny(tmp_path_factory: pytest.TempPathFactory) -> Mission:
    src = (Path(__file__).resolve().parents[2] / "missions" / "tiny.yaml").read_text()
    assert "cruise_speed_mps: 9.0" in src
    p = tmp_path_factory.mktemp("m") / "slow_tiny.yaml"
    p.write_text(src.replace("cruise_speed_mps: 9.0", "cruise_speed_mps: 3.0"))
    return load_mission(p)


@pytest.fixture(scope="module")
def slow_demos(slow_tiny: Mission) -> Demos:
    return generate_demos(slow_tiny, 16, env_config=EnvConfig(n_envs=16, horizon_steps=HORIZON, seed=1), seed=1)


def _figures(actor: Any, mission: Mission) -> dict[str, float]:
    """Policy mean on 16 held-out envs: mean slot error (m), mean |a - a_expert| (m/s)."""
    env = FormationEnv(mission, EnvConfig(n_envs=16, horizon_steps=HORIZON, seed=99))
    obs = env.reset()
    slot, act_err = 0.0, 0.0
    with torch.no_grad():
        for _ in range(HORIZON):
            a = actor(torch.from_numpy(obs).reshape(-1, obs.shape[-1])).reshape(obs.shape[:2] + (3,)).numpy()
            act_err += float(np.linalg.norm(a - env.expert_action, axis=-1).mean())
            r = env.step(a)
            slot += float(r.slot_error_m.mean())
            obs = r.obs
    return {"slot_error_m": slot / HORIZON, "action_error_mps": act_err / HORIZON}


def _train(mission: Mission, demos: Demos, sign: float, iters: int = ITERS
           ) -> tuple[dict[str, float], dict[str, float], list[dict[str, float]]]:
    env = FormationEnv(mission, EnvConfig(n_envs=8, horizon_steps=HORIZON, seed=2))
    tr = MagailTrainer(env=env, demos=demos, config={**FROM_SCRATCH, "reward_sign": sign}, seed=0)
    before = _figures(tr.actor, mission)
    hist = tr.train(iters * HORIZON * 8)
    return before, _figures(tr.actor, mission), hist


def test_magail_learns_from_the_discriminator_reward_alone(slow_tiny: Mission, slow_demos: Demos) -> None:
    before, after, hist = _train(slow_tiny, slow_demos, +1.0)
    # Measured (seed 0), slot error and action error of the policy mean every 5 iterations:
    # 10.01 m / 5.02 m/s untrained, 8.12 / 4.70 at 15, 6.53 / 4.42 at 20, 6.55 / 4.49 at 25,
    # 6.49 / 4.56 at 50 (the test's length until session 19: the second half adds nothing);
    # with 4 envs instead of 8 it does not learn (9.95 m at 60). The sign-flipped run below is
    # the contrast.
    assert after["slot_error_m"] < 0.75 * before["slot_error_m"], (before, after)
    assert after["action_error_mps"] < 0.95 * before["action_error_mps"], (before, after)
    # The discriminator is informative throughout (it is not at chance).
    assert min(f["disc_acc"] for f in hist[5:]) > 0.75, [round(f["disc_acc"], 2) for f in hist]
    # Flipped sign: the same run pushed away from the expert gets worse, not better; a shorter
    # run (FLIPPED_ITERS) is enough to show it. Measured at 20 iterations: slot error
    # 10.01 -> 14.03 m, action error 5.02 -> 5.93 m/s.
    before_f, after_f, _ = _train(slow_tiny, slow_demos, -1.0, FLIPPED_ITERS)
    assert before_f == before  # same untrained start
    assert after_f["slot_error_m"] > before["slot_error_m"], (before, after_f)
    assert after_f["action_error_mps"] > before["action_error_mps"], (before, after_f)
    assert after_f["slot_error_m"] > 2.0 * after["slot_error_m"]


def test_discriminator_accuracy_leaves_chance_after_a_bc_warm_start(tiny: Mission) -> None:
    """With the BC warm start (the shipped recipe) the policy is close to the expert; the
    discriminator must still tell them apart (before the fix: 0.44-0.49 in every iteration)."""
    demos = generate_demos(tiny, 16, env_config=EnvConfig(n_envs=16, horizon_steps=HORIZON, seed=1), seed=1)
    env = FormationEnv(tiny, EnvConfig(n_envs=8, horizon_steps=HORIZON, seed=2))
    tr = MagailTrainer(env=env, demos=demos, config={"bc_warmstart_steps": 300, "bc_batch": 8}, seed=0)
    hist = tr.train(6 * HORIZON * 8)
    acc = [f["disc_acc"] for f in hist]
    # Measured: 0.60-0.64 from iteration 2 on; d_agent > d_expert (D = P(agent)).
    assert np.mean(acc[2:]) > 0.58, acc
    assert all(f["d_agent"] > f["d_expert"] for f in hist[2:]), hist
    assert all("reward" in f and "disc_acc" in f for f in hist)
