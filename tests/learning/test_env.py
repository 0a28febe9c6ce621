from __future__ import annotations

import numpy as np
import pytest

from fieldbci.learning.env import EnvConfig, FormationEnv
from fieldbci.learning.obs import OBS_DIM, OBS_LAYOUT
from fieldbci.mission import Mission
from fieldbci.mission.formation import expert_follower_velocity

AGE = OBS_LAYOUT.index("age_s")
HAS = OBS_LAYOUT.index("has_broadcast")


def test_shapes_dtypes_and_fixed_horizon(tiny: Mission) -> None:
    env = FormationEnv(tiny, EnvConfig(n_envs=3, horizon_steps=7, seed=1))
    assert (env.obs_dim, env.act_dim, env.n_envs, env.n_followers, env.dt_s) == (OBS_DIM, 3, 3, 3, 0.05)
    obs = env.reset()
    assert obs.shape == (3, 3, OBS_DIM) and obs.dtype == np.float32
    dones = []
    for _ in range(14):
        r = env.step(np.zeros((3, 3, 3), np.float32))
        assert r.obs.shape == (3, 3, OBS_DIM) and r.expert_action.shape == (3, 3, 3)
        assert r.master_cmd.shape == (3, 3) and r.slot_error_m.shape == (3, 3)
        assert r.imitation_hit.shape == (3, 3) and r.imitation_hit.dtype == bool
        dones.append(bool(r.done.all()) if r.done.any() else False)
        assert r.done.all() or not r.done.any()
        if r.done.any():
            # Auto-reset: the new first observation has no broadcast yet, the final one had.
            assert np.all(r.obs[..., HAS] == 0.0) and np.any(r.final_obs[..., HAS] == 1.0)
            assert np.all(env.last_action == 0.0)
    assert [i for i, d in enumerate(dones) if d] == [6, 13]
    with pytest.raises(ValueError, match="action shape"):
        env.step(np.zeros((3, 2, 3)))


def _trajectory(mission: Mission, seed: int, steps: int = 60) -> np.ndarray:
    env = FormationEnv(mission, EnvConfig(n_envs=4, horizon_steps=40, seed=seed))
    out = [env.reset()]
    for _ in range(steps):
        out.append(env.step(env.expert_action + 0.3).obs)
    return np.stack(out)


def test_deterministic_under_seed(tiny: Mission) -> None:
    a, b, c = _trajectory(tiny, 5), _trajectory(tiny, 5), _trajectory(tiny, 6)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1


def test_expert_flies_formation_and_idle_drifts(spiral5: Mission) -> None:
    cfg = EnvConfig(n_envs=16, horizon_steps=300, seed=2)
    env = FormationEnv(spiral5, cfg)
    env.reset()
    err, hit = [], []
    for _ in range(300):
        r = env.step(env.expert_action)
        err.append(r.slot_error_m.mean())
        hit.append(r.imitation_hit.mean())
    assert np.mean(err[100:]) < 0.4  # settled from the 1 m start jitter
    assert np.mean(hit) > 0.85
    env = FormationEnv(spiral5, cfg)
    env.reset()
    for _ in range(299):
        r = env.step(np.zeros((16, 5, 3), np.float32))
    assert r.slot_error_m.mean() > 20.0  # hovering followers are left behind


def test_imitation_hit_rule(tiny: Mission) -> None:
    env = FormationEnv(tiny, EnvConfig(n_envs=8, horizon_steps=100, seed=3))
    env.reset()
    for _ in range(60):
        cmd = env.master_cmd
        copy = np.repeat(cmd[:, None, :], 3, axis=1)
        r = env.step(copy)
        assert r.imitation_hit.all()  # tiny's gentle turn: the master's command is within 1 m/s of every slot's
    for _ in range(30):
        off = np.repeat(env.master_cmd[:, None, :], 3, axis=1) + np.array([0.0, 0.0, 5.0], np.float32)
        assert not env.step(off).imitation_hit.any()  # 5 m/s of sink is never within 1 m/s


@pytest.mark.parametrize("extra", [0.0, 0.5])
def test_radio_loss_matches_outage_probability(spiral5: Mission, extra: float) -> None:
    env = FormationEnv(spiral5, EnvConfig(n_envs=64, horizon_steps=200, seed=4, extra_loss_prob=extra))
    env.reset()
    for _ in range(200):
        env.step(env.expert_action)
    sent = int(env.n_sent.sum())
    # 10 Hz at t = 0, 0.1, ..., 10.0 (101), plus the first of the auto-reset episode.
    assert sent == 64 * 5 * 102
    p_out = env.expected_loss_fraction()
    assert 0.2 < p_out < 0.4  # ~3 m links: about a quarter lost (DESIGN.md)
    expected = 1.0 - (1.0 - p_out) * (1.0 - extra)
    # Binomial std over ~32k draws is ~0.003; 0.015 is 5 sigma.
    assert abs(env.radio_loss_fraction() - expected) < 0.015


def test_age_grows_while_packets_are_lost(spiral5: Mission) -> None:
    env = FormationEnv(spiral5, EnvConfig(n_envs=32, horizon_steps=300, seed=5, extra_loss_prob=0.3))
    o = env.reset()
    ages, has = [o[..., AGE]], [o[..., HAS]]
    for _ in range(200):
        o = env.step(env.expert_action).obs
        ages.append(o[..., AGE])
        has.append(o[..., HAS])
    a, h = np.stack(ages), np.stack(has) == 1.0
    both = h[1:] & h[:-1]  # a message was visible before and after the step
    d = np.diff(a, axis=0)
    grew = np.isclose(d, 0.05, atol=1e-4)
    fresh = d < 0
    assert np.all((grew | fresh)[both])  # one step older, unless a newer message arrived
    assert np.all(a[1:][fresh & both] < 0.06)  # a new message is one step old when first seen
    assert a[h].max() > 0.5  # several broadcasts in a row lost: the view went stale
    assert 0.3 < float(np.mean(h[-1])) <= 1.0
    # Broadcasts every other step, delivered with ~(1 - 0.27) x 0.7 = 0.51.
    frac_fresh = 2.0 * float(fresh[both].mean())
    assert 0.4 < frac_fresh < 0.62


def test_total_loss_never_shows_the_master(tiny: Mission) -> None:
    env = FormationEnv(tiny, EnvConfig(n_envs=4, horizon_steps=50, seed=6, extra_loss_prob=1.0))
    o = env.reset()
    for _ in range(40):
        o = env.step(env.expert_action).obs
        assert np.all(o[..., HAS] == 0.0) and np.all(o[..., AGE] == 5.0)


def test_partial_auto_reset_leaves_other_envs_alone(tiny: Mission) -> None:
    cfg = EnvConfig(n_envs=4, horizon_steps=50, seed=7)
    ref, env = FormationEnv(tiny, cfg), FormationEnv(tiny, cfg)
    ref.reset()
    env.reset()
    for _ in range(10):
        ref.step(ref.expert_action)
        env.step(env.expert_action)
    env.step_count[0] = cfg.horizon_steps - 1  # env 0 finishes one step early
    r_ref, r = ref.step(ref.expert_action), env.step(env.expert_action)
    assert r.done.tolist() == [True, False, False, False] and not r_ref.done.any()
    assert env.step_count.tolist() == [0, 11, 11, 11] and env.t_s[0] == 0.0
    np.testing.assert_array_equal(env.guidance.s_m[1:], ref.guidance.s_m[1:])
    np.testing.assert_array_equal(env.m_pos[1:], ref.m_pos[1:])
    np.testing.assert_array_equal(r.master_cmd[1:], r_ref.master_cmd[1:])
    np.testing.assert_array_equal(r.final_obs[1:], r_ref.obs[1:])
    assert np.all(r.obs[0, :, HAS] == 0.0) and np.all(env.last_action[0] == 0.0)



def test_recovery_starts_put_that_fraction_far_off_their_slot(spiral5: Mission) -> None:
    near = FormationEnv(spiral5, EnvConfig(n_envs=200, horizon_steps=40, seed=3))
    near.reset()
    far_cfg = EnvConfig(n_envs=200, horizon_steps=40, seed=3, far_start_fraction=0.5, far_start_max_m=20.0)
    far = FormationEnv(spiral5, far_cfg)
    far.reset()
    e_near, e_far = near._slot_errors(), far._slot_errors()
    # 1 m per axis near the slot: practically never 6 m off; half the followers uniform in 0-20 m
    # (about 70 % of those beyond 6 m once the near-slot jitter is added).
    assert float((e_near > 6.0).mean()) < 0.01
    assert 0.28 < float((e_far > 6.0).mean()) < 0.42
    assert float(e_far.max()) < 20.0 + 5.0
    again = FormationEnv(spiral5, far_cfg)
    again.reset()
    np.testing.assert_array_equal(again._slot_errors(), e_far)
    with pytest.raises(ValueError, match="far_start_fraction"):
        EnvConfig(far_start_fraction=1.5)


def test_telemetry_expert_flies_by_the_estimates(spiral5: Mission) -> None:
    truth = FormationEnv(spiral5, EnvConfig(n_envs=8, horizon_steps=40, seed=5))
    tele = FormationEnv(spiral5, EnvConfig(n_envs=8, horizon_steps=40, seed=5, expert_source="telemetry"))
    truth.reset()
    tele.reset()
    for _ in range(20):
        a = truth.expert_action
        truth.step(a)  # the same world: only the labels differ
        tele.step(a)
    np.testing.assert_array_equal(truth.f_pos, tele.f_pos)
    nav = tele.nav
    want = expert_follower_velocity(tele.m_pos + nav.pos_err_m[:, 0], tele.m_yaw, tele.m_yaw_rate, tele.m_cmd,
                                    tele.f_pos + nav.pos_err_m[:, 1:], tele.offsets_frd_m, tele.config.max_speed_mps)
    np.testing.assert_allclose(tele.expert_action, want, atol=1e-5)
    # The labels differ by the law's gain times the relative estimation error (0.3 m GPS noise).
    diff = np.linalg.norm(tele.expert_action - truth.expert_action, axis=-1)
    assert 0.1 < float(np.median(diff)) < 1.5
    with pytest.raises(ValueError, match="expert_source"):
        EnvConfig(expert_source="oracle")


def test_training_blackouts_make_long_silences_common(spiral5: Mission) -> None:
    def stale_fraction(rate_hz: float) -> float:
        env = FormationEnv(spiral5, EnvConfig(n_envs=8, horizon_steps=400, seed=2, blackout_rate_hz=rate_hz))
        env.reset()
        ages = []
        for _ in range(300):
            env.step(env.expert_action)
            ages.append(env.obs_age_s.copy())
        return float((np.array(ages) > 2.0).mean())

    # 1-6 s blackouts starting at 0.1 Hz per link: about a quarter of the time deaf, 2 s
    # into a blackout for roughly 10 % of the steps; without them a 2 s silence is rare.
    assert stale_fraction(0.0) < 0.02
    assert 0.05 < stale_fraction(0.1) < 0.2
    with pytest.raises(ValueError, match="blackout"):
        EnvConfig(blackout_rate_hz=-1.0)


def test_start_blackouts_deafen_a_link_after_its_first_broadcast(spiral5: Mission) -> None:
    env = FormationEnv(spiral5, EnvConfig(n_envs=16, horizon_steps=400, seed=3, start_blackout_fraction=0.5))
    env.reset()
    ages, heard = [], []
    for _ in range(120):  # 6 s, the longest start blackout
        env.step(env.expert_action)
        ages.append(env.obs_age_s.copy())
        heard.append(np.isfinite(env.obs_age_s))
    a = np.array(ages)  # (T, E, N)
    # A deaf link first heard a broadcast (the hold, as at a mission's go), then nothing for
    # 1-6 s: at 1 s about half the links are more than 0.9 s stale, none without the option.
    stale_1s = (a[19] > 0.9) & np.array(heard)[19]
    assert 0.35 < stale_1s.mean() < 0.65
    assert np.array(heard)[19].mean() > 0.95
    longest = np.where(np.isfinite(a), a, 0.0).max(axis=0)  # the longest silence after a broadcast
    assert (longest[stale_1s] >= 0.95).all() and longest.max() <= 6.2
    # After the start blackout the link hears again: by 7 s nearly every link has a fresh one.
    for _ in range(20):
        env.step(env.expert_action)
    assert (env.obs_age_s < 2.0).mean() > 0.9
    # Off by default: no link is deaf at the start.
    env0 = FormationEnv(spiral5, EnvConfig(n_envs=16, horizon_steps=400, seed=3))
    env0.reset()
    for _ in range(20):
        env0.step(env0.expert_action)
    assert (env0.obs_age_s > 0.9).mean() < 0.05
    with pytest.raises(ValueError, match="start_blackout_fraction"):
        EnvConfig(start_blackout_fraction=1.5)
