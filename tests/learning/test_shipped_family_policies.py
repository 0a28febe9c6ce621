"""The shipped family-trained policies (`missions/policies/{bci,magail,ilpo,bc}_{5,8}.pt`).

Their headers say what they were trained for (the shipped family, 50 missions of family seed
0, every slot name of the family) and how (one demonstration set, link and budget for every
algorithm); `make demo`'s flight (spiral_5.yaml with bci_5.pt) is flown and held to its
formation in tests/headless/test_pinned_figures.py. On unseen family missions (generated with
a family seed training never used) the BCI policies for 5 and 8 followers keep every follower,
crowd none and stay within 1.25x of the telemetry-fed law: one mission of each 20-mission
table (docs/results.md) is flown, 8 followers here, 5 followers in
tests/trial/test_shipped_gap.py (mission 000 of seed 60601, whose headless flight is also the
SITL gap's; until session 16 also mission 000 of seed 9001 here: 0.733 / 0.699 m = 1.05x).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from fieldbci.learning.checkpoint import load_checkpoint
from fieldbci.learning.policy import file_sha256, load_policy
from fieldbci.mission import Mission
from fieldbci.mission.family import load_family
from fieldbci.scoring.lost import followers_lost_in_flight
from fieldbci.scoring.trial import score_data
from fieldbci.telemetry import read_log
from fieldbci.trial.compare import fly_headless

ROOT = Path(__file__).resolve().parents[2]
POLICIES = ROOT / "missions" / "policies"
FAMILIES = ROOT / "missions" / "families"


@pytest.mark.parametrize("algo", ["bci", "magail", "ilpo", "bc"])
@pytest.mark.parametrize("n", [5, 8])
def test_shipped_family_policy_headers(algo: str, n: int) -> None:
    path = POLICIES / f"{algo}_{n}.pt"
    header, _actor = load_checkpoint(path)
    assert header["algorithm"] == algo
    # Every shipped family policy sees the master and its command predicted along the flight
    # plan (plan_cmd), from the telemetry-fed expert's demonstrations with a quarter of the
    # followers starting far off their slots (session 6's recipe; the 5-follower ones since
    # session 15, before that `obs: plan` from the truth-fed expert, now previous/*_5_plan.pt).
    assert header["obs"] == "plan_cmd", header.get("obs")
    env = header["envelope"]
    assert env["n_followers"] == n and env["n_missions"] == 50
    family_slots = set(load_family(FAMILIES / f"spiral_{n}.yaml").spec.swarm.slots)
    assert set(env["slots"]) == family_slots, "trained on every slot name of the family"
    assert header["missions"][0] == f"spiral_{n}-s0-000"
    # Every algorithm had the same demonstrations, link and env-step budget.
    cfg = header["config"]
    assert cfg["total_env_steps"] == 32000 and cfg["seed"] == 0, cfg
    episodes = 256
    assert cfg["env"]["extra_loss_prob"] == 0.3 and cfg["demo_sequences"] == episodes * n, cfg
    demos = cfg["demos_meta"]
    assert demos["n_episodes"] == episodes and demos["obs"] == header["obs"], demos
    assert demos["noise_std_mps"] == (0.0 if algo == "ilpo" else 1.0), demos  # ILPO: the same episodes, clean
    assert cfg["env"]["expert_source"] == "telemetry" and cfg["env"]["far_start_fraction"] == 0.25, cfg["env"]


def _lost(log_path: Path) -> int:
    _, series = score_data(read_log(log_path), with_series=True)
    assert series is not None
    return len(followers_lost_in_flight(series))


def _assert_the_bar(mission: Mission, ckpt: Path, tmp_path: Path) -> None:
    """Issue 11's bar on one mission, run seed 9001: the checkpoint and `expert-telemetry` both
    complete with no follower lost and no separation violation, the checkpoint's cruise slot
    error within 1.25x of the law's."""
    scores = {}
    for name, policy in (("bci", load_policy(ckpt)), ("tele", "expert-telemetry")):
        log_path = tmp_path / f"{name}.mcap"
        s = fly_headless(mission, policy, seed=9001, log_path=log_path)
        assert s["completed"] and _lost(log_path) == 0 and s["separation_violations"] == 0, (name, s)
        scores[name] = s["mean_position_error_cruise_m"]
    print(scores)
    assert scores["bci"] <= 1.25 * scores["tele"], scores


def test_shipped_bci_8_on_an_unseen_mission(tmp_path: Path) -> None:
    """The same bar for `bci_8.pt` (session 6's recipe: plan_cmd, recovery starts, the
    telemetry-fed expert's demonstrations) on mission 000 of family seed 9001, run seed 9001,
    with the family's link-loss fallback (swarm.link_timeout_s 2 s) and collision prevention
    (2 m). Measured in session 11, before the collision prevention: 0.678 / 0.620 m = 1.09x
    (the 20-mission table: 1.24x, docs/results.md "Issue 11 (session 11)")."""
    from fieldbci.api import generate_missions

    mission = list(generate_missions(FAMILIES / "spiral_8.yaml", 1, 9001))[0]
    assert mission.swarm.link_timeout_s == 2.0 and mission.swarm.collision_prevention_m == 2.0
    _assert_the_bar(mission, POLICIES / "bci_8.pt", tmp_path)


# Session 19's ablation of BCI's adversarial phase: each variant continues the stored warm start
# (`fieldbci train --init ablation/bci_5_warmstart.pt`) with one term switched off, and
# `bci_5_init_full.pt` with none (the reference they are paired against: the same start).
ABLATIONS = {
    "bci_5_init_full": {},
    "bci_5_no_forward": {"zeta_forward": 0.0},
    "bci_5_no_backward": {"zeta_backward": 0.0},
    "bci_5_no_mi": {"zeta_mi": 0.0},
    "bci_5_no_adv": {"adv_belief_weight": 0.0},
}


@pytest.mark.parametrize("name", sorted(ABLATIONS))
def test_shipped_bci_5_ablations_start_from_one_warm_start(name: str) -> None:
    header, _ = load_checkpoint(POLICIES / "ablation" / f"{name}.pt")
    full, _ = load_checkpoint(POLICIES / "bci_5.pt")
    init = header["config"]["init"]
    assert init["sha256"] == file_sha256(POLICIES / "ablation" / "bci_5_warmstart.pt"), init
    # The shipped bci_5.pt's configuration but for the switched-off term: same budget, env,
    # demonstrations.
    algo, ref = header["config"]["algo"], full["config"]["algo"]
    assert {k for k in ref if algo.get(k) != ref[k]} == set(ABLATIONS[name]), name
    assert all(algo[k] == v for k, v in ABLATIONS[name].items())
    for key in ("total_env_steps", "seed", "env", "demo_sequences"):
        assert header["config"][key] == full["config"][key], key
    assert header["config"]["demos_meta"] == full["config"]["demos_meta"]


def test_shipped_raw_layout_and_bc_rnn_policies() -> None:
    """`bci_5_raw.pt` and `bc_5_raw.pt` (the raw observation: no dead-reckoning, master command
    or phase) learn from the same 256 episodes as the plan_cmd policies, seen raw; `bc_rnn_5.pt`
    (recurrent BC, plan_cmd) from the very same demonstrations; each with BCI's supervised budget
    (1500 x 16 windows of 400 steps = 9.6 M labelled samples)."""
    bci, _ = load_checkpoint(POLICIES / "bci_5.pt")
    ref_demos = bci["config"]["demos_meta"]
    for name, algo, obs in (("bci_5_raw", "bci", "raw"), ("bc_5_raw", "bc", "raw"), ("bc_rnn_5", "bc_rnn", "plan_cmd")):
        header, _ = load_checkpoint(POLICIES / f"{name}.pt")
        assert header["algorithm"] == algo and header["obs"] == obs, name
        demos = header["config"]["demos_meta"]
        assert demos["obs"] == obs and demos["n_episodes"] == 256 and demos["seed"] == 0, name
        # The same episodes: the expert flew them identically, whatever the layout recorded.
        assert demos["expert_imitation_hit"] == ref_demos["expert_imitation_hit"], name
        assert demos["expert_slot_error_m"] == ref_demos["expert_slot_error_m"], name
        assert header["envelope"] == bci["envelope"], name
        cfg = header["config"]["algo"]
        samples = {"bci": lambda c: c["bc_warmstart_steps"] * c["bc_batch"] * c["bc_window"],
                   "bc": lambda c: c["updates_per_iter"] * 5 * c["batch_size"],
                   "bc_rnn": lambda c: c["updates_per_iter"] * 5 * c["rnn_batch_sequences"] * 400}[algo](cfg)
        assert samples == 9_600_000, (name, samples)
