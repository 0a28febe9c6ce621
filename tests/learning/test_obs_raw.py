"""The raw observation layout: hand-computed features, no dead-reckoning / command / phase, the
env and the policy runtime build it from the checkpoint header, old checkpoints keep working."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from fieldbci.core.records import FollowerView, MasterBroadcast
from fieldbci.errors import FieldbciError
from fieldbci.learning.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from fieldbci.learning.demos import Demos, generate_demos
from fieldbci.learning.env import EnvConfig, FormationEnv
from fieldbci.learning.nets import MlpActor
from fieldbci.learning.obs import AGE_CLIP_S, OBS_DIM, RAW_LAYOUT, obs_from_views
from fieldbci.learning.policy import LearnedPolicy, load_policy
from fieldbci.learning.train import TrainOptions, train_policy
from fieldbci.mission import Mission

IDX = {name: i for i, name in enumerate(RAW_LAYOUT)}
BC = MasterBroadcast(
    t_sent_ns=900_000_000, pos_ned_m=(10.0, 0.0, -20.0), vel_ned_mps=(0.0, 9.0, 0.0), yaw_rad=math.pi / 2,
    vel_cmd_ned_mps=(0.0, 9.5, 0.0), phase=1,
)
SHIPPED = Path(__file__).resolve().parents[2] / "missions" / "policies" / "bci_spiral5.pt"


def _view(bc: MasterBroadcast | None, age: float) -> FollowerView:
    return FollowerView(
        t_ns=1_000_000_000, follower_index=0, pos_ned_m=(12.0, 1.0, -19.0), vel_ned_mps=(0.5, 8.0, 0.1),
        yaw_rad=0.0, slot_offset_frd_m=(0.0, -3.0, 0.0), last_broadcast=bc, broadcast_age_s=age,
        prev_action_ned_mps=(0.0, 0.0, 0.0),
    )


def test_raw_features_by_hand() -> None:
    o = obs_from_views([_view(BC, 0.4)], "raw")[0]
    assert o.shape == (len(RAW_LAYOUT),) == (16,)
    # Master as broadcast minus own GPS, NOT moved over the 0.4 s age (9 m/s * 0.4 s = 3.6 m).
    np.testing.assert_allclose(o[:3], [-2.0, -1.0, -1.0], atol=1e-6)
    np.testing.assert_allclose(o[IDX["master_vel_e_mps"]], 9.0)
    np.testing.assert_allclose(o[IDX["own_vel_e_mps"]], 8.0)
    np.testing.assert_allclose(o[IDX["age_s"]], 0.4, atol=1e-6)
    np.testing.assert_allclose(o[[IDX["yaw_cos"], IDX["yaw_sin"]]], [0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(o[[IDX["slot_f_m"], IDX["slot_r_m"], IDX["slot_d_m"]]], [0.0, -3.0, 0.0])
    # No command (9.5 m/s) and no phase anywhere in it.
    assert not any(n.startswith(("master_cmd", "phase", "slot_err")) for n in RAW_LAYOUT)
    assert not np.any(np.isclose(o, 9.5))
    none = obs_from_views([_view(None, math.inf)], "raw")[0]
    assert np.all(none[:6] == 0.0) and none[IDX["has_broadcast"]] == 0.0 and none[IDX["age_s"]] == AGE_CLIP_S
    with pytest.raises(ValueError, match="unknown observation layout"):
        obs_from_views([_view(BC, 0.1)], "cooked")


def test_env_builds_the_raw_layout(tiny: Mission) -> None:
    env = FormationEnv(tiny, EnvConfig(n_envs=2, horizon_steps=20, seed=3, obs="raw"))
    o = env.reset()
    assert env.obs_dim == 16 and o.shape == (2, tiny.n_followers, 16)
    for _ in range(10):
        r = env.step(env.expert_action)
    seen = r.obs[..., IDX["has_broadcast"]] > 0
    # Relative position of the broadcast master is within the formation's few metres.
    assert seen.any() and np.all(np.abs(r.obs[..., :3][seen]) < 15.0)
    with pytest.raises(ValueError, match="obs must be one of"):
        EnvConfig(obs="cooked")


def test_train_raw_stores_layout_and_the_runtime_uses_it(tiny: Mission, tmp_path: Path) -> None:
    env_cfg = EnvConfig(n_envs=2, horizon_steps=40, obs="raw")
    opts = TrainOptions(algo="bc", total_env_steps=80, env=env_cfg, demo_episodes=2, eval_envs=2,
                        algo_config={"updates_per_iter": 5})
    res = train_policy(tiny, opts)
    assert res.header["obs"] == "raw" and res.header["obs_layout"] == list(RAW_LAYOUT)
    path = save_checkpoint(tmp_path / "raw.pt", res.actor, res.header)
    pol = load_policy(path)
    assert pol.obs_kind == "raw"
    pol.reset(1)
    a = pol.act([_view(BC, 0.2)])
    want = res.actor(torch.from_numpy(obs_from_views([_view(BC, 0.2)], "raw"))).detach().double().numpy()
    np.testing.assert_allclose(a, want, rtol=1e-5, atol=1e-6)
    # A raw actor under a header that claims the engineered layout is refused, naming both sizes.
    with pytest.raises(CheckpointError) as ei:
        bad = save_checkpoint(tmp_path / "bad.pt", res.actor, {**res.header, "obs": "engineered"})
        load_checkpoint(bad)
    assert "16" in str(ei.value.details) and str(OBS_DIM) in str(ei.value.details)
    # Demonstrations in one layout cannot train the other.
    demos = generate_demos(tiny, 1, env_config=EnvConfig(n_envs=1, horizon_steps=40), seed=0)
    with pytest.raises(FieldbciError, match="engineered observation layout, training uses raw"):
        train_policy(tiny, opts, demos=demos)
    saved = Demos.load(generate_demos(tiny, 1, env_config=env_cfg, seed=0).save(tmp_path / "d.npz"))
    assert saved.obs_kind == "raw" and saved.obs_dim == 16


def test_checkpoints_without_an_obs_field_stay_engineered(tmp_path: Path) -> None:
    header, actor = load_checkpoint(SHIPPED)
    assert "obs" not in header  # written before the choice of layout existed
    pol = LearnedPolicy(actor, header)
    assert pol.obs_kind == "engineered"
    pol.reset(1)
    got = pol.act([_view(BC, 0.1)])
    o = torch.from_numpy(obs_from_views([_view(BC, 0.1)]))
    h = actor.initial_state(1)
    with torch.no_grad():
        want, _ = actor.step(o, torch.zeros(1, 3), h)
    np.testing.assert_allclose(got, want.double().numpy(), rtol=1e-5, atol=1e-6)
    assert MlpActor(OBS_DIM).spec()["obs_dim"] == OBS_DIM
