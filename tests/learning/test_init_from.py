"""`fieldbci train --init CKPT`: a training that starts from a checkpoint's actor (the ablations
of BCI's adversarial phase all start from one stored warm start)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import torch

from fieldbci.learning.checkpoint import load_checkpoint
from fieldbci.learning.demos import generate_demos
from fieldbci.learning.env import EnvConfig
from fieldbci.learning.policy import file_sha256
from fieldbci.learning.train import TrainOptions, train_and_save
from fieldbci.mission import load_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
HORIZON = 50
ENVS = 4
ONE_ITER = ENVS * HORIZON  # BCI's rollout: one horizon of every env


def test_init_starts_from_the_checkpoint_s_actor_and_skips_the_warm_start(tmp_path: Path) -> None:
    mission = load_mission(MISSIONS / "tiny.yaml")
    env = EnvConfig(n_envs=ENVS, horizon_steps=HORIZON, seed=0)
    demos = generate_demos(mission, 2, env_config=env, seed=1)
    small = {"bc_warmstart_steps": 30, "bc_window": 20, "bc_batch": 4, "belief_dim": 16, "hidden": 16}
    warm = tmp_path / "warm.pt"
    train_and_save(mission, TrainOptions(algo="bci", total_env_steps=ONE_ITER, env=env, algo_config=small,
                                         eval_every_iters=0, eval_envs=2), warm, demos=demos)
    # The continuation: belief terms off, so its first iteration (policy warm-up: the
    # discriminator trains, the policy does not move) leaves the actor as loaded. A warm start
    # of its own (30000 BC steps asked) would have moved every weight.
    off = {**small, "bc_warmstart_steps": 30000, "zeta_forward": 0.0, "zeta_backward": 0.0, "zeta_mi": 0.0,
           "adv_belief_weight": 0.0}
    cont = tmp_path / "cont.pt"
    res = train_and_save(mission, TrainOptions(algo="bci", total_env_steps=ONE_ITER, env=env, algo_config=off,
                                               eval_every_iters=0, eval_envs=2, init_from=str(warm)), cont, demos=demos)
    assert res.history[0]["trpo_accepted"] == 0.0  # the warm-up iteration
    (_, a), (header, b) = load_checkpoint(warm), load_checkpoint(cont)
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    init = header["config"]["init"]
    assert init["path"] == str(warm) and init["sha256"] == file_sha256(warm) and init["algorithm"] == "bci"
    # Two more iterations do move it (TRPO from the loaded actor).
    more = tmp_path / "more.pt"
    train_and_save(mission, TrainOptions(algo="bci", total_env_steps=3 * ONE_ITER, env=env, algo_config=off,
                                         eval_every_iters=0, eval_envs=2, init_from=str(warm)), more, demos=demos)
    sc = load_checkpoint(more)[1].state_dict()
    assert any(not torch.equal(sa[k], sc[k]) for k in sa)


def test_init_that_cannot_start_the_training_is_a_clear_error(tmp_path: Path) -> None:
    def train(*extra: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "fieldbci", "train", str(MISSIONS / "tiny.yaml"), "--steps", "100",
                               "--demo-episodes", "1", "--horizon", "10", "--out", str(tmp_path / "x.pt"), *extra],
                              capture_output=True, text=True, timeout=240)

    bc8 = MISSIONS / "policies" / "bc_8.pt"  # a bc policy, plan_cmd layout, 8 followers
    r = train("--algo", "bci", "--init", str(bc8))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"--init {bc8}" in r.stderr and "'bc' policy" in r.stderr and "--obs engineered" in r.stderr, r.stderr
    assert "8 followers" in r.stderr, r.stderr
    r = train("--algo", "bci", "--init", str(tmp_path / "none.pt"))
    assert r.returncode == 2 and "none.pt: not found" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "x.pt").exists()
