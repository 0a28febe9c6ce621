"""The shipped BCI checkpoints hold formation on JSBSim (headless, `fieldbci eval`'s path).

A whole mission, seed 0, scored from its MCAP log: what the README promises of
`missions/policies/bci_spiral5.pt` and `bci_spiral8.pt`. A checkpoint that loses a
follower (errors of tens of metres, reward ~0.9) or crowds one (separation < 1.5 m) fails.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from assembly_helpers import check_headless_flies_plan, check_plan_differs_per_vehicle

from fieldbci.learning.policy import load_policy
from fieldbci.mission import load_mission
from fieldbci.mission.assembly import assembly_plan
from fieldbci.telemetry import read_log
from fieldbci.trial.compare import fly_headless

ROOT = Path(__file__).resolve().parents[2]


# bci_spiral5.pt on spiral_5.yaml, seed 0: its first 50 s are flown and pinned figure for
# figure in tests/headless/test_pinned_figures.py.
@pytest.mark.parametrize("mission_file, ckpt", [("spiral_8.yaml", "bci_spiral8.pt")])
def test_shipped_bci_policy_keeps_formation_on_jsbsim(mission_file: str, ckpt: str, tmp_path: Path) -> None:
    mission = load_mission(ROOT / "missions" / mission_file)
    policy = load_policy(ROOT / "missions" / "policies" / ckpt)
    assert policy.algo == "bci"
    s = fly_headless(mission, policy, seed=0, log_path=tmp_path / "flight.mcap")
    summary = {k: s[k] for k in ("normalized_reward", "mean_position_error_cruise_m", "completion_time_s",
                                 "min_separation_m", "separation_violations")}
    print(mission.name, summary)
    assert s["completed"]
    assert s["normalized_reward"] > 0.97, summary
    # ~0.6 m is the floor that the 0.3 m navigation error of master and follower sets.
    assert s["mean_position_error_cruise_m"] < 1.0, summary
    assert all(row["mean_position_error_m"] < 1.5 for row in s["per_vehicle"][1:]), s["per_vehicle"]
    # 315 m at 9 m/s with 1.5 m/s^2 ramps and four 10 s hovers: ~99 s when all settle at once.
    assert s["completion_time_s"] < 115.0, summary
    assert s["separation_violations"] == 0, summary
    # tests/headless/test_same_assembly_plan.py's check on this flight (the assembly flies the
    # plan whatever the policy: it acts from the cruise on).
    plan = assembly_plan(mission)
    check_headless_flies_plan(read_log(tmp_path / "flight.mcap"), plan)
    check_plan_differs_per_vehicle(mission, plan)
