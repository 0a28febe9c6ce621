"""Pinned headless figures: a refactor that changes any flight by one bit shows up here.

Issue 15 asked that a refactor keep "the shipped policies' scores ... the same figures as
before, seed for seed". Figures moved in the 4th decimal once without a test noticing: the
headless runner's guidance clock became t / 1e9 instead of t * 1e-9, and one bit of the clock
decided `elapsed >= hover duration` one 50 ms control step later (hover 0 of spiral_5 seed 0
ended at 45.15 s instead of 45.1 s; every figure after it moved). These tests fly the first
50 s of sim time of spiral_5.yaml (takeoff, assembly, 30 s of cruise through the end of the
first hover point) with two shipped checkpoints, one per observation layout, score the MCAP
log and compare every figure with the value measured on this tree: counts and hover lists
exactly, real figures (times included) to a relative 1e-5, far below the 20 ms log grid for a
time and far below what a changed flight moves (another CPU moves their last digits).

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
from fieldbci.telemetry import FlightLog

ROOT = Path(__file__).resolve().parents[2]
MAX_SIM_S = 50.0
SEED = 0
# Another machine moves the last digits of the real figures: a fresh venv on an AMD EPYC
# against the one these were pinned on gave energy_j.communication 0.150289096175 ->
# 0.150289096849 and min_separation_m 1.88523 -> 1.885231 (4e-9 and 5e-7 relative); the
# changes this test is for move them by 1e-4 and more (the guidance clock's bit: 2e-4).
REL_TOL = 1e-5

# Measured on this tree: `fieldbci eval missions/spiral_5.yaml --policy CKPT --runs 1 --seed 0
# --max-sim-s 50 --json J` gives the same numbers (it flies on one torch thread too).
PINNED: dict[str, dict[str, Any]] = {
    "bci_5.pt": {
        "duration_s": 49.98, "flown.normalized_reward": 1.0, "flown.normalized_reward_master_cmd": 0.980372,
        "flown.mean_position_error_m": 0.665046, "flown.mean_position_error_cruise_m": 0.694367,
        "energy_j.computation": 4.328275968, "energy_j.communication": 0.150289096175,
        "energy_j.propulsion": 44277.548, "min_separation_m": 1.88523, "min_separation_t_s": 30.22,
        "separation_violations": 0, "link.transmissions": 1675, "link.delivered": 1205,
        "link.delay_s": 0.000742496, "link.delay_max_s": 0.001289177, "phases_s.cruise_start": 20.45,
        "phases_s.hovers": [[35.1, 45.1]],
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

# Every figure of a truncated run's score that the flight decides (not the log path or hashes).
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


def _fly(ckpt: str, tmp_path: Path) -> dict[str, Any]:
    # One torch thread, as every runner flies a policy (campaign workers, the trial): the sums of
    # a matmul change order with the thread count, and another test of this worker may have set it.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _fly_one_thread(ckpt, tmp_path)
    finally:
        torch.set_num_threads(threads)


def _fly_one_thread(ckpt: str, tmp_path: Path) -> dict[str, Any]:
    mission = load_mission(ROOT / "missions" / "spiral_5.yaml")
    policy = load_policy(ROOT / "missions" / "policies" / ckpt)
    log_path = tmp_path / "flight.mcap"
    log = FlightLog.create(log_path, mission=mission, seed=SEED, speed=0.0, source="eval",
                           policy_algo=policy_algo(policy), policy_sha256=policy_sha256(policy))
    try:
        result = run_headless(mission, follower_policy=policy, seed=SEED, log=log, max_sim_s=MAX_SIM_S)
    finally:
        log.close()
    assert not result.completed and abs(result.sim_s - MAX_SIM_S) < 0.05, result.sim_s
    scores = score_log(log_path)
    return {k: _get(scores, k) for k in KEYS}


@pytest.mark.parametrize("ckpt", sorted(PINNED))
def test_headless_figures_unchanged(ckpt: str, tmp_path: Path) -> None:
    got = _fly(ckpt, tmp_path)
    print(f"{ckpt!r}: {got!r},")
    changed = {k: (PINNED[ckpt][k], got[k]) for k in KEYS if not _same(PINNED[ckpt][k], got[k])}
    assert not changed, f"{ckpt}: figures moved (pinned, now): {changed}"


def _same(pinned: Any, got: Any) -> bool:
    """Counts and lists (the hovers) exactly; real figures, times included, to REL_TOL."""
    if isinstance(pinned, float) and isinstance(got, float):
        return got == pytest.approx(pinned, rel=REL_TOL, abs=0.0)
    return bool(got == pinned)

