"""Pinned headless figures: a refactor that changes any flight by one bit shows up here.

Issue 15 asked that a refactor keep "the shipped policies' scores ... the same figures as
before, seed for seed". Figures moved in the 4th decimal once without a test noticing: the
headless runner's guidance clock became t / 1e9 instead of t * 1e-9, and one bit of the clock
decided `elapsed >= hover duration` one 50 ms control step later (hover 0 of spiral_5 seed 0
ended at 45.15 s instead of 45.1 s; every figure after it moved). These tests fly spiral_5.yaml
with two shipped checkpoints, one per observation layout: `bci_5.pt` (what `make demo` flies)
the whole mission, `bci_spiral5.pt` its first 50 s of sim time (takeoff, assembly, 30 s of
cruise through the end of the first hover point); they score the MCAP log and compare every
figure with the value measured on this tree: counts and hover lists exactly, real figures
(times included) to a relative 1e-5, far below the 20 ms log grid for a time and far below
what a changed flight moves (another CPU moves their last digits). The whole demo flight is
also held to what a user of `make demo` must see: every follower in formation.

A failure here is not a bug by itself: it says the flight changed. If the change is intended
(a new law, a fixed rate), re-measure (`pytest tests/headless/test_pinned_figures.py -s`
prints each flight's figures) and update the values in the same commit, saying why they
moved. JSBSim and torch are deterministic for a given build on a given machine; another CPU
(another vector unit under torch's matmuls) moves the last digits, which `REL_TOL` allows.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import torch

from fieldbci.controllers.policies import policy_algo, policy_sha256
from fieldbci.headless.runner import run_headless
from fieldbci.learning.policy import load_policy
from fieldbci.mission import load_mission
from fieldbci.scoring import score_log
from fieldbci.scoring.lost import followers_lost_in_flight
from fieldbci.scoring.trial import score_data
from fieldbci.telemetry import FlightLog, read_log

ROOT = Path(__file__).resolve().parents[2]
MAX_SIM_S: dict[str, float | None] = {"bci_5.pt": None, "bci_spiral5.pt": 50.0}  # None: the whole mission
SEED = 0
# Another machine moves the last digits of the real figures: a fresh venv on an AMD EPYC
# against the one these were pinned on gave energy_j.communication 0.150289096175 ->
# 0.150289096849 and min_separation_m 1.88523 -> 1.885231 (4e-9 and 5e-7 relative); the
# changes this test is for move them by 1e-4 and more (the guidance clock's bit: 2e-4).
REL_TOL = 1e-5

# Measured on this tree: `fieldbci eval missions/spiral_5.yaml --policy CKPT --runs 1 --seed 0
# [--max-sim-s 50] --json J` gives the same numbers (it flies on one torch thread too).
PINNED: dict[str, dict[str, Any]] = {
    "bci_5.pt": {  # the whole mission (completed); session 15's policy (session 6's recipe), the
        # session-5 one it replaced (now previous/bci_5_plan.pt) flew 0.747 m, min separation 1.885 m
        "duration_s": 152.42, "normalized_reward": 0.989102, "normalized_reward_master_cmd": 0.97025,
        "mean_position_error_m": 0.651073, "mean_position_error_cruise_m": 0.695317,
        "energy_j.computation": 14.910947328, "energy_j.communication": 0.480043380551,
        "energy_j.propulsion": 131269.329, "min_separation_m": 1.504956, "min_separation_t_s": 27.34,
        "separation_violations": 0, "link.transmissions": 5285, "link.delivered": 3745,
        "link.delay_s": 0.00074971, "link.delay_max_s": 0.001293304, "phases_s.cruise_start": 20.45,
        "phases_s.hovers": [[35.1, 45.1], [59.75, 69.85], [84.5, 95.05], [109.7, 122.25]],
        "completion_time_s": 101.8, "completed": True,
    },
    "bci_spiral5.pt": {
        "duration_s": 49.98, "flown.normalized_reward": 0.999662,
        "flown.normalized_reward_master_cmd": 0.994585, "flown.mean_position_error_m": 0.646632,
        "flown.mean_position_error_cruise_m": 0.639811, "energy_j.computation": 4.328275968,
        "energy_j.communication": 0.151578001617, "energy_j.propulsion": 44352.019,
        "min_separation_m": 2.050019, "min_separation_t_s": 27.52, "separation_violations": 0,
        "link.transmissions": 1675, "link.delivered": 1199, "link.delay_s": 0.000750486,
        "link.delay_max_s": 0.001289689, "phases_s.cruise_start": 20.45, "phases_s.hovers": [[35.1, 45.1]],
    },
}

# Every figure of a run's score that the flight decides (not the log path or hashes); a
# truncated run has the mission-window ones under "flown".
KEYS = (
    "duration_s", "flown.normalized_reward", "flown.normalized_reward_master_cmd",
    "flown.mean_position_error_m", "flown.mean_position_error_cruise_m", "energy_j.computation",
    "energy_j.communication", "energy_j.propulsion", "min_separation_m", "min_separation_t_s",
    "separation_violations", "link.transmissions", "link.delivered", "link.delay_s", "link.delay_max_s",
    "phases_s.cruise_start", "phases_s.hovers",
)


def _get(d: dict[str, Any], dotted: str) -> Any:
    for part in dotted.split("."):
        d = d[part]
    return d


def _keys(ckpt: str) -> tuple[str, ...]:
    if MAX_SIM_S[ckpt] is not None:
        return KEYS
    return (*(k.removeprefix("flown.") for k in KEYS), "completion_time_s", "completed")


def _fly(ckpt: str, tmp_path: Path) -> tuple[dict[str, Any], Path]:
    # One torch thread, as every runner flies a policy (campaign workers, the trial): the sums of
    # a matmul change order with the thread count, and another test of this worker may have set it.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _fly_one_thread(ckpt, tmp_path)
    finally:
        torch.set_num_threads(threads)


def _fly_one_thread(ckpt: str, tmp_path: Path) -> tuple[dict[str, Any], Path]:
    mission = load_mission(ROOT / "missions" / "spiral_5.yaml")
    policy = load_policy(ROOT / "missions" / "policies" / ckpt)
    log_path = tmp_path / "flight.mcap"
    log = FlightLog.create(log_path, mission=mission, seed=SEED, speed=0.0, source="eval",
                           policy_algo=policy_algo(policy), policy_sha256=policy_sha256(policy))
    try:
        result = run_headless(mission, follower_policy=policy, seed=SEED, log=log, max_sim_s=MAX_SIM_S[ckpt])
    finally:
        log.close()
    cut_s = MAX_SIM_S[ckpt]
    if cut_s is None:
        assert result.completed, result.summary_lines()
    else:
        assert not result.completed and abs(result.sim_s - cut_s) < 0.05, result.sim_s
    scores = score_log(log_path)
    return {k: _get(scores, k) for k in _keys(ckpt)}, log_path


@pytest.mark.parametrize("ckpt", sorted(PINNED))
def test_headless_figures_unchanged(ckpt: str, tmp_path: Path) -> None:
    got, log_path = _fly(ckpt, tmp_path)
    print(f"{ckpt!r}: {got!r},")
    changed = {k: (PINNED[ckpt].get(k), got[k]) for k in _keys(ckpt) if not _same(PINNED[ckpt].get(k), got[k])}
    assert not changed, f"{ckpt}: figures moved (pinned, now): {changed}"
    if MAX_SIM_S[ckpt] is None:
        _the_demo_keeps_formation(got, log_path)


def _the_demo_keeps_formation(got: dict[str, Any], log_path: Path) -> None:
    """What `make demo` flies (spiral_5.yaml with bci_5.pt, seed 0), whatever the pinned values
    say: every follower in formation to the landing."""
    _, series = score_data(read_log(log_path), with_series=True)
    assert series is not None and followers_lost_in_flight(series) == [], got
    assert got["normalized_reward"] > 0.97 and got["separation_violations"] == 0, got
    # ~0.6 m is the floor that the 0.3 m navigation error of master and follower sets.
    assert got["mean_position_error_cruise_m"] < 1.0, got
    # 315 m at 9 m/s, 1.5 m/s^2 ramps and four 10 s hovers: ~99 s when every hover settles at once.
    assert got["completion_time_s"] < 115.0, got


def _same(pinned: Any, got: Any) -> bool:
    """Counts and lists (the hovers) exactly; real figures, times included, to REL_TOL."""
    if isinstance(pinned, float) and isinstance(got, float):
        return got == pytest.approx(pinned, rel=REL_TOL, abs=0.0)
    return bool(got == pinned)

