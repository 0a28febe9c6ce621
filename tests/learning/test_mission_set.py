"""Training over a set of missions, and the envelope rule of eval/fly: accept inside, warn
outside a range, refuse another swarm size or an unknown slot (naming --allow-other-mission)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fieldbci.errors import FieldbciError
from fieldbci.learning.checkpoint import save_checkpoint
from fieldbci.learning.env import EnvConfig
from fieldbci.learning.envelope import check_envelope, check_policy_for_mission
from fieldbci.learning.mission_set import MissionSetEnv, load_training_missions, set_sha256
from fieldbci.learning.train import TrainOptions, train_policy
from fieldbci.mission import Mission, load_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
TINY = (MISSIONS / "tiny.yaml").read_text()


def _write(d: Path, name: str, text: str) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    p = d / f"{name}.yaml"
    p.write_text(text.replace("name: tiny", f"name: {name}"))
    return p


@pytest.fixture(scope="module")
def pool_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("pool")
    _write(d, "slow", TINY.replace("cruise_speed_mps: 9.0", "cruise_speed_mps: 4.0"))
    _write(d, "fast", TINY)
    _write(d, "wide", TINY.replace("cruise_speed_mps: 9.0", "cruise_speed_mps: 7.0")
           .replace("start_radius_m: 30.0", "start_radius_m: 40.0"))
    return d


def test_load_file_directory_and_refusals(pool_dir: Path, tmp_path: Path) -> None:
    assert [m.name for m in load_training_missions(MISSIONS / "tiny.yaml")] == ["tiny"]
    pool = load_training_missions(pool_dir)
    assert [m.name for m in pool] == ["fast", "slow", "wide"]  # sorted by file name
    mixed = tmp_path / "mixed"
    _write(mixed, "a", TINY)
    (mixed / "b.yaml").write_text((MISSIONS / "spiral_5.yaml").read_text())
    with pytest.raises(FieldbciError, match="different follower counts") as ei:
        load_training_missions(mixed)
    assert any("3 followers" in d for d in ei.value.details) and any("5 followers" in d for d in ei.value.details)
    with pytest.raises(FieldbciError, match="no mission YAMLs"):
        load_training_missions(_empty(tmp_path))


def _empty(tmp_path: Path) -> Path:
    d = tmp_path / "empty"
    d.mkdir()
    return d


def test_family_file_goes_through_generate_missions(tmp_path: Path) -> None:
    fam = tmp_path / "fam.yaml"
    fam.write_text("family: f\nswarm: {followers: 3}\n")
    try:
        from fieldbci.api import generate_missions  # noqa: F401
    except ImportError:
        # Before the mission families are merged: a clear error, not a traceback.
        with pytest.raises(FieldbciError, match="mission family file"):
            load_training_missions(fam)
    else:  # after the merge: the generator validates the family (this one lacks ranges)
        with pytest.raises(FieldbciError):
            load_training_missions(fam)


def test_mission_set_env_redraws_missions_every_episode(pool_dir: Path) -> None:
    pool = load_training_missions(pool_dir)
    cfg = EnvConfig(n_envs=6, horizon_steps=5, seed=4)
    env = MissionSetEnv(pool, cfg, sub_batches=3)
    assert env.sizes == [2, 2, 2] and env.n_followers == 3
    obs = env.reset()
    assert obs.shape == (6, 3, env.obs_dim)
    draws = [tuple(env.drawn)]
    for _ in range(5 * 6):
        r = env.step(env.expert_action)
        assert r.obs.shape == (6, 3, env.obs_dim) and r.slot_error_m.shape == (6, 3)
        if r.done.any():
            assert r.done.all() and np.all(env.step_count == 0)
            draws.append(tuple(env.drawn))
    assert len(draws) == 7
    assert len({m for d in draws for m in d}) == 3  # every mission of the pool got flown
    again = MissionSetEnv(pool, cfg, sub_batches=3)
    assert tuple(again.drawn) == draws[0]  # same seed, same draws


def test_envelope_accept_warn_refuse(pool_dir: Path, tmp_path: Path) -> None:
    pool = load_training_missions(pool_dir)
    opts = TrainOptions(algo="bc", total_env_steps=40, env=EnvConfig(n_envs=3, horizon_steps=20), demo_episodes=3,
                        eval_envs=3, algo_config={"updates_per_iter": 2})
    res = train_policy(pool, opts)
    env = res.header["envelope"]
    assert env["n_followers"] == 3 and env["n_missions"] == 3
    assert env["ranges"]["cruise_speed_mps"] == [4.0, 9.0] and env["ranges"]["radius_max_m"] == [32.0, 40.0]
    assert res.header["mission_sha256"] == set_sha256(pool) and res.header["missions"] == ["fast", "slow", "wide"]
    # Inside: a mission never trained on, speed 6 m/s: accepted without a word.
    inside = load_mission(_write(tmp_path, "inside", TINY.replace("cruise_speed_mps: 9.0", "cruise_speed_mps: 6.0")))
    assert check_envelope(env, inside) == ([], [])
    assert check_policy_for_mission(res.header, inside, allow_other_mission=False) == []
    # Outside a range: flown, with a warning naming the figure and the range.
    fast = load_mission(_write(tmp_path, "fast12", TINY.replace("cruise_speed_mps: 9.0", "cruise_speed_mps: 12.0")))
    warnings = check_policy_for_mission(res.header, fast, allow_other_mission=False)
    assert warnings == ["cruise_speed_mps 12 outside the trained range 4..9"]
    # Unknown slot (tiny's formation is left, right, back): refused, naming the flag.
    odd = load_mission(_write(tmp_path, "odd", TINY.replace("formation: [left, right, back]", "formation: [left, right, up]")))
    with pytest.raises(FieldbciError, match="cannot fly odd") as ei:
        check_policy_for_mission(res.header, odd, allow_other_mission=False)
    assert "slot(s) up never seen" in ei.value.details[0] and "--allow-other-mission" in ei.value.details[-1]
    # ... and flown with it, the refusal then a warning.
    assert "never seen" in check_policy_for_mission(res.header, odd, allow_other_mission=True)[0]
    # Another swarm size, through the CLI: exit 2, no traceback, the flag named.
    ckpt = save_checkpoint(tmp_path / "set.pt", res.actor, res.header)
    r = subprocess.run(
        [sys.executable, "-m", "fieldbci", "eval", str(MISSIONS / "spiral_5.yaml"), "--policy", str(ckpt),
         "--log-dir", str(tmp_path / "l")], capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 2 and "trained for 3 followers" in r.stderr and "--allow-other-mission" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "l").exists()


def test_checkpoint_without_envelope_keeps_its_own_mission_rule(tiny: Mission, tmp_path: Path) -> None:
    header = {"algorithm": "bc", "mission_sha256": tiny.sha256, "mission_name": "tiny", "n_followers": 3}
    assert check_policy_for_mission(header, tiny, allow_other_mission=False) == []
    other = load_mission(_write(tmp_path, "other", TINY.replace("cruise_speed_mps: 9.0", "cruise_speed_mps: 6.0")))
    with pytest.raises(FieldbciError) as ei:
        check_policy_for_mission(header, other, allow_other_mission=False)
    assert "without an envelope" in ei.value.details[0] and "--allow-other-mission" in ei.value.details[-1]
