from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from fieldbci.learning.demos import generate_demos
from fieldbci.learning.env import EnvConfig
from fieldbci.learning.train import TrainOptions, train_and_save
from fieldbci.mission import Mission
from fieldbci.telemetry import read_log

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def test_eval_flies_jsbsim_logs_and_scores(tiny: Mission, tmp_path: Path) -> None:
    env = EnvConfig(n_envs=16, horizon_steps=200)
    demos = generate_demos(tiny, 16, env_config=env, seed=0)
    ckpt = tmp_path / "bc.pt"
    res = train_and_save(tiny, TrainOptions(algo="bc", total_env_steps=16 * 200 * 3, env=env, eval_every_iters=0),
                         ckpt, demos=demos)
    assert res.header["figures"]["final_eval"]["slot_error_m"] < 1.5
    logs, out = tmp_path / "logs", tmp_path / "scores.json"
    r = subprocess.run(
        [sys.executable, "-m", "fieldbci", "eval", str(MISSIONS / "tiny.yaml"), "--policy", str(ckpt),
         "--runs", "1", "--seed", "3", "--log-dir", str(logs), "--json", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "normalized_reward" in r.stdout and "bc" in r.stdout  # the score table
    mcaps = sorted(logs.glob("*.mcap"))
    assert [p.name for p in mcaps] == ["tiny-bc-seed3.mcap"]
    scores = json.loads(out.read_text())
    run = scores["runs"][0]
    assert run["policy_algo"] == "bc" and run["source"] == "eval" and run["completed"]
    # A BC policy trained for seconds still follows: most steps imitate, error about a metre.
    assert run["normalized_reward"] > 0.6
    assert run["mean_position_error_cruise_m"] < 1.5
    data = read_log(mcaps[0])
    assert data.info["policy_sha256"] == run["policy_sha256"] and len(run["policy_sha256"]) == 64


def test_eval_refuses_checkpoint_of_another_mission(tiny: Mission, tmp_path: Path) -> None:
    env = EnvConfig(n_envs=2, horizon_steps=10)
    demos = generate_demos(tiny, 1, env_config=env)
    ckpt = tmp_path / "bc.pt"
    train_and_save(tiny, TrainOptions(algo="bc", total_env_steps=20, env=env, eval_every_iters=0,
                                      algo_config={"updates_per_iter": 2}), ckpt, demos=demos)
    r = subprocess.run(
        [sys.executable, "-m", "fieldbci", "eval", str(MISSIONS / "spiral_5.yaml"), "--policy", str(ckpt),
         "--log-dir", str(tmp_path / "l")],
        capture_output=True, text=True, timeout=120,
    )
    # A 3-follower policy cannot fly 5 followers: refused, naming the flag that overrides it.
    assert r.returncode == 2 and "trained for 3 followers" in r.stderr and "Traceback" not in r.stderr
    assert "--allow-other-mission" in r.stderr
    assert not (tmp_path / "l").exists()
