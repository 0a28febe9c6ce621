from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from fieldbci.learning.nets import (
    ACTOR_KINDS,
    BeliefActor,
    MlpActor,
    ObsNormalizer,
    build_actor,
    register_actor,
)

D = 25


def test_mlp_shapes_and_spec_round_trip() -> None:
    a = MlpActor(D, hidden=(32, 16))
    x = torch.randn(4, 5, D)
    assert a(x).shape == (4, 5, 3) and a.log_std.shape == (3,) and not a.recurrent
    b = build_actor(a.spec())
    b.load_state_dict(a.state_dict())
    torch.testing.assert_close(a(x), b(x))
    assert "obs_norm.mean" in a.state_dict()  # the normaliser travels with the weights


@pytest.mark.parametrize("obs_skip", [False, True])
def test_belief_step_equals_unroll(obs_skip: bool) -> None:
    torch.manual_seed(0)
    a = BeliefActor(D, belief_dim=16, hidden=8, obs_skip=obs_skip)
    a.obs_norm.update(torch.randn(100, D) * 3 + 1)
    t, b = 6, 4
    obs, prev = torch.randn(t, b, D), torch.randn(t, b, 3)
    h0 = a.initial_state(b)
    assert h0.shape == (b, 16) and a.recurrent
    means, beliefs = a.unroll(obs, prev, h0)
    assert means.shape == (t, b, 3) and beliefs.shape == (t, b, 16)
    h = h0
    for k in range(t):
        m, h = a.step(obs[k], prev[k], h)
        torch.testing.assert_close(m, means[k])
        torch.testing.assert_close(h, beliefs[k])
    c = build_actor(a.spec())
    c.load_state_dict(a.state_dict())
    torch.testing.assert_close(c.unroll(obs, prev, h0)[0], means)
    assert c.spec()["obs_skip"] is obs_skip


def test_belief_skip_reads_the_current_observation() -> None:
    """With the skip, the mean moves with o_t at a fixed belief; without it, it cannot."""
    torch.manual_seed(1)
    b = 4
    obs = torch.randn(b, D)
    for skip in (False, True):
        a = BeliefActor(D, belief_dim=16, hidden=8, obs_skip=skip)
        h = torch.randn(b, 16)
        enc_a, enc_b = a.encoder(a.obs_norm(obs)), a.encoder(a.obs_norm(obs + 1.0))
        moved = (a._mean(h, enc_a) - a._mean(h, enc_b)).abs().max().item()
        assert (moved > 1e-4) is skip, (skip, moved)


def test_old_belief_spec_without_skip_still_builds() -> None:
    spec = BeliefActor(D, belief_dim=16, hidden=8).spec()
    del spec["obs_skip"]  # checkpoints written before the skip existed
    assert build_actor(spec).obs_skip is False


def test_belief_without_prev_action_input_ignores_it() -> None:
    """Off, the previous action cannot reach the belief (no copycat shortcut); on (the
    default, and every checkpoint written before the switch), it moves it."""
    torch.manual_seed(2)
    t, b = 5, 3
    obs = torch.randn(t, b, D)
    prev_a, prev_b = torch.randn(t, b, 3), 4.0 * torch.randn(t, b, 3)
    for use in (False, True):
        a = BeliefActor(D, belief_dim=16, hidden=8, obs_skip=True, prev_action_input=use)
        h0 = a.initial_state(b)
        m_a, b_a = a.unroll(obs, prev_a, h0)
        m_b, b_b = a.unroll(obs, prev_b, h0)
        moved = (b_a - b_b).abs().max().item()
        assert (moved > 1e-4) is use, (use, moved)
        with torch.inference_mode():
            m_step, _ = a.step_inference(obs[0], prev_b[0], h0)
        torch.testing.assert_close(m_step, m_b[0])
        c = build_actor(a.spec())
        c.load_state_dict(a.state_dict())
        assert c.prev_action_input is use
        torch.testing.assert_close(c.unroll(obs, prev_a, h0)[0], m_a)
    spec = BeliefActor(D, belief_dim=16, hidden=8).spec()
    del spec["prev_action_input"]  # checkpoints written before the switch
    assert build_actor(spec).prev_action_input is True


def test_normalizer_matches_numpy_and_clips() -> None:
    rng = np.random.default_rng(0)
    xs = [rng.normal(3.0, 2.0, size=(n, 4)) for n in (10, 50, 7)]
    norm = ObsNormalizer(4)
    for x in xs:
        norm.update(torch.tensor(x, dtype=torch.float32))
    allx = np.concatenate(xs)
    np.testing.assert_allclose(norm.mean.numpy(), allx.mean(0), atol=1e-4)
    np.testing.assert_allclose(norm.var.numpy(), allx.var(0), rtol=1e-3)
    z = norm(torch.full((1, 4), 1e6))
    assert torch.all(z == 10.0)


def test_registry() -> None:
    assert ACTOR_KINDS["mlp"] is MlpActor and ACTOR_KINDS["belief"] is BeliefActor
    with pytest.raises(ValueError, match="registered twice"):
        register_actor("mlp")(type("Other", (nn.Module,), {}))
    with pytest.raises(KeyError, match="unknown actor kind"):
        build_actor({"kind": "nope"})
