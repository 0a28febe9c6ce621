"""The shipped BCI checkpoint on spiral_5, flown headless and through the full SITL stack.

This is the issue's sim-to-SITL figure on one seed (the note reports five with
`fieldbci bench gap`, means within 5 %). One flight is one draw of GPS error and radio
fading: per seed the position errors were measured 0-13 % apart, rewards under 1 % and
completion times under 3 %, so the bounds here sit above one draw's spread while still
catching a stack or a checkpoint that flies differently through SITL. Flown in lockstep at
`speed` max (as fast as the machine allows): the world waits for its controllers, so a
machine shared with another test gives a slower trial, not another one (before lockstep this
flew at 3x: followers left offboard at 5x under -n 2).
"""

from __future__ import annotations

import math
from pathlib import Path

from fieldbci.mission import load_mission
from fieldbci.scoring import score_log
from fieldbci.trial.compare import compare_sim_to_sitl

ROOT = Path(__file__).resolve().parents[2]


def test_shipped_bci_spiral5_scores_alike_headless_and_through_sitl(tmp_path: Path) -> None:
    mission = load_mission(ROOT / "missions" / "spiral_5.yaml")
    out = compare_sim_to_sitl(mission, str(ROOT / "missions" / "policies" / "bci_spiral5.pt"), seed=0,
                              out_dir=tmp_path, speed=math.inf, base_port=0)
    head, sitl, gap = out["headless"], out["sitl"], out["relative_gap"]
    print("sim-to-SITL:", out)
    assert out["policy_algo"] == "bci"
    for side in (head, sitl):
        assert side["normalized_reward"] > 0.97, out
        assert side["mean_position_error_m"] < 1.0, out
        # 315 m at 9 m/s, 1.5 m/s^2 ramps and four 10 s hovers: ~99 s when every hover
        # settles at once; each settle timeout would add up to 30 s.
        assert side["completion_time_s"] < 115.0, out
    assert gap["normalized_reward"] <= 0.03, out
    # Issue 10's bar. Under lockstep the SITL side is the same trial at any speed and load
    # (seed 0: 0.624 m headless, 0.596 m SITL, 4.5 %); before it, this had to allow 25 %.
    assert gap["mean_position_error_m"] <= 0.10, out
    assert gap["completion_time_s"] <= 0.10, out
    # The headless side is the flight `fieldbci eval` flies (seed 0), held here to what the README
    # promises of bci_spiral5.pt (tests/learning/test_shipped_policies.py holds bci_spiral8.pt to it).
    s = score_log(out["headless_log"])
    assert s["completed"] and s["separation_violations"] == 0, s
    assert s["mean_position_error_cruise_m"] < 1.0, s  # ~0.6 m: the 0.3 m navigation error's floor
    assert all(row["mean_position_error_m"] < 1.5 for row in s["per_vehicle"][1:]), s["per_vehicle"]
