"""The POMDP's imitation hit is the scorer's rigid-slot rule: on a tight turn the correct
action scores and the master's raw command does not, for the followers beside the master."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fieldbci.learning.env import EnvConfig, FormationEnv
from fieldbci.mission import load_mission
from fieldbci.mission.formation import rigid_slot_velocity_ned_mps

ROOT = Path(__file__).resolve().parents[2]


def test_hit_is_the_rigid_slot_rule_on_a_tight_turn() -> None:
    mission = load_mission(ROOT / "missions" / "tight_2.yaml")  # 18 m at 6 m/s, left/right at 4 m
    env = FormationEnv(mission, EnvConfig(n_envs=16, horizon_steps=400, seed=11, random_start=False))
    env.reset()
    n_new = n_old = n_turning = 0
    run = np.zeros(16, dtype=np.int64)  # consecutive steps at full turn rate, per env
    for _ in range(400):  # 20 s: the whole mission
        # The rigid-slot velocity of the command now, from the env's own master state.
        correct = rigid_slot_velocity_ned_mps(env.m_cmd, env.m_yaw_rate_cmd, env.m_yaw, env.offsets_frd_m)
        assert np.allclose(correct, env._correct_action())
        # At full speed a slot 4 m beside the master flies 1.33 m/s off its command; once the
        # whole 1 s window (21 steps) is at full speed, the master's command misses but where
        # its correction for its own navigation error brings one of them within 1 m/s.
        run = np.where(np.abs(env.m_yaw_rate_cmd) * 4.0 > 1.3, run + 1, 0)
        turning = run > env.hist_len
        old = env._imitation_hit_master_cmd(correct)
        r = env.step(correct)
        assert r.imitation_hit.all()  # the correct action always scores
        n_new += int(r.imitation_hit[turning].sum())
        n_old += int(old[turning].sum())
        n_turning += 2 * int(turning.sum())
    # Measured (seed 11): 1120 follower-steps in a steady turn, 1120 new hits, 14 old hits.
    assert n_turning >= 16 * 2 * 30  # 1.5 s of steady full-speed turn per env at least
    assert n_new == n_turning
    assert n_old <= 0.1 * n_turning


def test_expert_scores_higher_on_the_new_rule_on_a_tight_spiral() -> None:
    mission = load_mission(ROOT / "missions" / "tight_2.yaml")
    env = FormationEnv(mission, EnvConfig(n_envs=8, horizon_steps=400, seed=3))
    env.reset()
    new = old = 0.0
    for _ in range(400):
        a = env.expert_action.astype(np.float64)
        old += float(env._imitation_hit_master_cmd(a).mean())
        new += float(env.step(a).imitation_hit.mean())
    # Measured (seed 3): 0.96 new, 0.85 old (random starts, so part of each episode hovers).
    assert new / 400 >= 0.93
    assert new / 400 - old / 400 >= 0.07
