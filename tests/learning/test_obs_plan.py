"""The `plan` observation: the master predicted along the mission's flight plan; the env and the
policy runtime build the same features from the same broadcast; a plan policy needs its mission."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from fieldbci.core.records import FollowerView, MasterBroadcast
from fieldbci.learning.checkpoint import save_checkpoint
from fieldbci.learning.env import EnvConfig, FormationEnv
from fieldbci.learning.obs import OBS_LAYOUT, obs_from_views
from fieldbci.learning.policy import load_policy
from fieldbci.learning.train import TrainOptions, train_policy
from fieldbci.mission import Mission
from fieldbci.mission.guidance import Phase
from fieldbci.mission.predict import FlightPlan

IDX = {name: i for i, name in enumerate(OBS_LAYOUT)}


def _view(bc: MasterBroadcast | None, age_s: float, own: tuple[float, float, float]) -> FollowerView:
    return FollowerView(
        t_ns=0, follower_index=0, pos_ned_m=own, vel_ned_mps=(0.0, 0.0, 0.0), yaw_rad=0.0,
        slot_offset_frd_m=(-3.0, 0.0, 0.0), last_broadcast=bc, broadcast_age_s=age_s,
        prev_action_ned_mps=(0.0, 0.0, 0.0),
    )


def test_plan_slot_error_follows_the_turn(spiral5: Mission) -> None:
    plan = FlightPlan.from_mission(spiral5)
    sp = spiral5.spiral
    s0, v = 90.0, spiral5.path.cruise_speed_mps  # past hover 0, 2 s of cruise before braking for hover 1
    p0 = sp.position_ned(np.array([s0]))[0]
    yaw0 = float(sp.heading_rad(np.array([s0]))[0])
    vel0 = sp.tangent_ned(np.array([s0]))[0] * v
    bc = MasterBroadcast(0, tuple(p0), tuple(vel0), yaw0, tuple(vel0), int(Phase.CRUISE),
                         path_s_m=s0, path_speed_mps=v, hover_index=1)
    age = 2.0
    # A follower exactly in its slot (3 m behind) of where the carrot is after 2 s of cruise.
    s1 = s0 + v * age
    yaw1 = float(sp.heading_rad(np.array([s1]))[0])
    p1 = sp.position_ned(np.array([s1]))[0]
    own = p1 + np.array([-3.0 * math.cos(yaw1), -3.0 * math.sin(yaw1), 0.0])
    o_plan = obs_from_views([_view(bc, age, tuple(own))], "plan", plan)[0]
    o_line = obs_from_views([_view(bc, age, tuple(own))], "engineered")[0]
    # The plan sees the follower in its slot; the straight line puts the slot outside the turn.
    assert float(np.linalg.norm(o_plan[0:3])) < 0.05, o_plan[0:3]
    assert float(np.linalg.norm(o_line[0:3])) > 0.5, o_line[0:3]
    np.testing.assert_allclose(o_plan[[IDX["yaw_cos"], IDX["yaw_sin"]]], [math.cos(yaw1), math.sin(yaw1)], atol=1e-5)
    # Command and velocity turn with the path; age, slot and phase are as in the engineered layout.
    assert abs(math.atan2(o_plan[IDX["master_cmd_e_mps"]], o_plan[IDX["master_cmd_n_mps"]]) - yaw1) < 1e-3
    for name in ("age_s", "has_broadcast", "slot_f_m", "slot_r_m", "phase_cruise"):
        assert o_plan[IDX[name]] == pytest.approx(o_line[IDX[name]])
    with pytest.raises(ValueError, match="flight plan"):
        obs_from_views([_view(bc, age, tuple(own))], "plan")


@pytest.mark.parametrize("kind", ["plan", "plan_cmd"])
def test_env_and_runtime_build_the_same_plan_observation(spiral5: Mission, kind: str) -> None:
    env = FormationEnv(spiral5, EnvConfig(n_envs=2, horizon_steps=60, seed=4, obs=kind))
    env.reset()
    for _ in range(40):
        r = env.step(env.expert_action)
    ch, plan = env.channel, FlightPlan.from_mission(spiral5)
    b, has = ch.newest, ch.has
    assert has.all() and np.isfinite(b["path_s"]).all()
    n = env.n_followers
    for e in range(2):
        views = []
        for i in range(n):
            bc = MasterBroadcast(
                int(ch.newest_sent_ns[e, i]), tuple(b["pos"][e, i]), tuple(b["vel"][e, i]), float(b["yaw"][e, i]),
                tuple(b["cmd"][e, i]), int(b["phase"][e, i]), path_s_m=float(b["path_s"][e, i]),
                path_speed_mps=float(b["path_v"][e, i]), hover_index=int(b["hover"][e, i]),
                hover_elapsed_s=float(b["hover_t"][e, i]),
            )
            age = float(env.t_s[e] - ch.newest_sent_ns[e, i] / 1e9)
            gps = env.f_pos[e, i] + env.nav.pos_err_m[e, 1 + i]
            vel = env.f_vel[e, i] + env.nav.vel_err_mps[e, 1 + i]
            views.append(FollowerView(0, i, tuple(gps), tuple(vel), 0.0, tuple(env.offsets_frd_m[i]), bc, age,
                                      (0.0, 0.0, 0.0)))
        np.testing.assert_allclose(obs_from_views(views, kind, plan), r.obs[e], atol=2e-4)


def test_a_plan_policy_needs_its_mission(tiny: Mission, tmp_path: Path) -> None:
    opts = TrainOptions(algo="bc", total_env_steps=80, env=EnvConfig(n_envs=2, horizon_steps=40, obs="plan"),
                        demo_episodes=2, eval_envs=2, algo_config={"updates_per_iter": 5})
    res = train_policy(tiny, opts)
    assert res.header["obs"] == "plan" and res.header["obs_layout"] == list(OBS_LAYOUT)
    pol = load_policy(save_checkpoint(tmp_path / "plan.pt", res.actor, res.header))
    assert pol.needs_mission
    bc = MasterBroadcast(0, (0.0, 0.0, -20.0), (5.0, 0.0, 0.0), 0.0, (5.0, 0.0, 0.0), 0,
                         path_s_m=10.0, path_speed_mps=5.0, hover_index=0)
    pol.reset(1)
    with pytest.raises(RuntimeError, match="mission bound"):
        pol.act([_view(bc, 0.5, (-3.0, 0.0, -20.0))])
    pol.bind_mission(tiny)
    got = pol.act([_view(bc, 0.5, (-3.0, 0.0, -20.0))])
    want = res.actor(torch.from_numpy(obs_from_views([_view(bc, 0.5, (-3.0, 0.0, -20.0))], "plan",
                                                     FlightPlan.from_mission(tiny))))
    np.testing.assert_allclose(got, want.detach().double().numpy(), rtol=1e-5, atol=1e-6)


def test_after_the_go_a_hold_broadcast_predicts_the_master_leaving_from_rest(spiral5: Mission) -> None:
    plan = FlightPlan.from_mission(spiral5)
    sp = spiral5.spiral
    p_start = sp.position_ned(np.array([0.0]))[0]
    yaw0 = float(sp.heading_rad(np.array([0.0]))[0])
    # The master's last broadcast from its hold before the cruise: at rest, no plan point.
    hold = MasterBroadcast(0, tuple(p_start), (0.0, 0.0, 0.0), yaw0, (0.0, 0.0, 0.0), int(Phase.CRUISE))
    go_ns, t_ns = 500_000_000, 3_500_000_000  # the cruise started 0.5 s after it; 3 s of cruise since
    age = t_ns / 1e9
    own = (float(p_start[0]), float(p_start[1]), float(p_start[2]))

    def view(go: int | None) -> FollowerView:
        return FollowerView(t_ns=t_ns, follower_index=0, pos_ned_m=own, vel_ned_mps=(0.0, 0.0, 0.0), yaw_rad=0.0,
                            slot_offset_frd_m=(0.0, 0.0, 0.0), last_broadcast=hold, broadcast_age_s=age,
                            prev_action_ned_mps=(0.0, 0.0, 0.0), cruise_start_ns=go)

    o_go, o_blind = (obs_from_views([view(g)], "plan", plan)[0] for g in (go_ns, None))
    # 3 s of the guidance's 1.5 m/s^2 ramp from rest along the plan: 6.75 m, at 4.5 m/s.
    s1, v1 = plan.carrot(np.array([0.0]), np.array([0.0]), plan.stop_s_m(np.array([0])), np.array([3.0]))
    want = sp.position_ned(s1)[0] - p_start
    assert 6.0 < float(s1[0]) < 7.0 and 4.0 < float(v1[0]) < 5.0
    np.testing.assert_allclose(o_go[0:3], want, atol=1e-3)
    assert float(np.linalg.norm(o_go[3:6])) == pytest.approx(float(v1[0]), abs=1e-3)
    assert o_go[IDX["age_s"]] == pytest.approx(min(age, 5.0))  # the age is still the message's
    # Without the go the hold is all it knows: the master still there, at rest.
    assert float(np.linalg.norm(o_blind[0:3])) < 1e-6 and float(np.linalg.norm(o_blind[3:6])) < 1e-6
    # A broadcast with a plan point is predicted from it, go or not.
    cruising = MasterBroadcast(0, tuple(p_start), (0.0, 0.0, 0.0), yaw0, (0.0, 0.0, 0.0), int(Phase.CRUISE),
                               path_s_m=0.0, path_speed_mps=0.0, hover_index=0)
    a = obs_from_views([dataclasses.replace(view(go_ns), last_broadcast=cruising)], "plan", plan)[0]
    b = obs_from_views([dataclasses.replace(view(None), last_broadcast=cruising)], "plan", plan)[0]
    np.testing.assert_array_equal(a, b)


def test_plan_cmd_predicts_the_command_and_phase_after_a_hover_ends(spiral5: Mission) -> None:
    plan = FlightPlan.from_mission(spiral5)
    sp = spiral5.spiral
    h_s = float(plan.stop_s_m(np.array([0]))[0])  # hover point 0
    p_h = sp.position_ned(np.array([h_s]))[0]
    yaw_h = float(sp.heading_rad(np.array([h_s]))[0])
    hover_s = float(plan.hover_s(np.array([0]))[0])
    # Sent 1 s before the hover's nominal end, read 4 s later: 3 s of the ramp out of it.
    bc = MasterBroadcast(0, tuple(p_h), (0.0, 0.0, 0.0), yaw_h, (0.0, 0.0, 0.0), int(Phase.HOVER),
                         path_s_m=h_s, path_speed_mps=0.0, hover_index=0, hover_elapsed_s=hover_s - 1.0)
    view = _view(bc, 4.0, tuple(p_h))
    o_plan = obs_from_views([view], "plan", plan)[0]
    o_cmd = obs_from_views([view], "plan_cmd", plan)[0]
    s1, v1 = plan.carrot(np.array([h_s]), np.array([0.0]), plan.stop_s_m(np.array([1])), np.array([3.0]))
    want = sp.tangent_ned(s1)[0] * v1[0]
    assert 4.0 < float(v1[0]) < 5.0
    # Both predict where the master is and how fast it goes ...
    np.testing.assert_allclose(o_plan[0:6], o_cmd[0:6], atol=1e-6)
    np.testing.assert_allclose(o_cmd[3:6], want, atol=1e-3)
    # ... but only plan_cmd says it now flies that (plan: the hover's 0 m/s and "hover").
    cmd = slice(IDX["master_cmd_n_mps"], IDX["master_cmd_d_mps"] + 1)
    np.testing.assert_allclose(o_cmd[cmd], want, atol=1e-3)
    assert float(np.linalg.norm(o_plan[cmd])) < 1e-6
    assert (o_plan[IDX["phase_hover"]], o_cmd[IDX["phase_hover"]], o_cmd[IDX["phase_cruise"]]) == (1.0, 0.0, 1.0)
    # A fresh message: the two layouts are one.
    fresh = _view(dataclasses.replace(bc, hover_elapsed_s=1.0), 0.05, tuple(p_h))
    np.testing.assert_array_equal(obs_from_views([fresh], "plan", plan), obs_from_views([fresh], "plan_cmd", plan))
