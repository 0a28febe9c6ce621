"""Issue 11's bar for 5 followers in CI: the shipped family policy `bci_5.pt` on a mission it
never saw (mission 000 of family seed 60601, the first one, not a pick; training used family
seed 0), flown headless and through the full SITL stack with run seed 60601, and the
`expert-telemetry` law headless on the same mission and seed. Headless: no follower lost, no
separation violation, slot error within 1.25x of the law's (session 15: 0.855 / 0.824 m =
1.04x); SITL: the same, within 10 % of headless. (This test also holds the headless bar that
tests/learning/test_shipped_family_policies.py holds for bci_8.pt, on mission 000 of seed 9001:
one flight of bci_5.pt serves both, for the suite's time.)

Both sides of one seed fly the same GPS error process and the same gusts (`core.seeds`): the
gap is what the stack adds. Measured with session 15's `bci_5.pt`: slot error 0.855 headless /
0.850 m SITL (0.6 %), reward 0.924 / 0.914 (1.1 %), completion 58.8 / 61.15 s (4.0 %); with the
session-5 policy it replaced (session 14) 0.846 / 0.866 m (2.4 %). Before the seeds were shared
the two sides drew different noise and one mission's slot error differed by up to 22 % for that
alone. In lockstep at speed max (the world waits for its controllers: a machine shared with
another test gives a slower trial, not another one). The bench figure over three missions per
size: `docs/results.md`, "Issue 11 (session 14)" and "(session 15)".
"""

from __future__ import annotations

import math
from pathlib import Path

from fieldbci.api import generate_missions
from fieldbci.scoring.lost import followers_lost_in_flight
from fieldbci.scoring.trial import score_data
from fieldbci.telemetry import read_log
from fieldbci.trial.compare import compare_sim_to_sitl, fly_headless

ROOT = Path(__file__).resolve().parents[2]


def test_shipped_bci_5_on_an_unseen_mission_scores_alike_headless_and_through_sitl(tmp_path: Path) -> None:
    mission = next(iter(generate_missions(ROOT / "missions" / "families" / "spiral_5.yaml", 1, 60601)))
    assert mission.name == "spiral_5-s60601-000"
    out = compare_sim_to_sitl(mission, str(ROOT / "missions" / "policies" / "bci_5.pt"), seed=60601,
                              out_dir=tmp_path, speed=math.inf, base_port=0)
    gap = out["relative_gap"]
    print("sim-to-SITL:", out)
    assert out["policy_algo"] == "bci"
    for log in (out["headless_log"], out["sitl_log"]):
        score, series = score_data(read_log(log), with_series=True)
        assert score["completed"] and score["separation_violations"] == 0, (log, score)
        assert series is not None and followers_lost_in_flight(series) == [], log
        assert score["mean_position_error_cruise_m"] < 1.2, score  # ~0.85 m: this mission's noisy GPS
    # The headless bar: within 1.25x of the law on the same mission and run seed, which also
    # keeps every follower and crowds none.
    law_log = tmp_path / "law.mcap"
    law = fly_headless(mission, "expert-telemetry", seed=60601, log_path=law_log)
    _, law_series = score_data(read_log(law_log), with_series=True)
    assert law["completed"] and law["separation_violations"] == 0, law
    assert law_series is not None and followers_lost_in_flight(law_series) == []
    bci_m = out["headless"]["mean_position_error_cruise_m"]
    assert bci_m <= 1.25 * law["mean_position_error_cruise_m"], (bci_m, law["mean_position_error_cruise_m"])
    # The SITL half: within 10 % of headless.
    assert gap["normalized_reward"] <= 0.10, out
    assert gap["mean_position_error_cruise_m"] <= 0.10, out
    assert gap["completion_time_s"] <= 0.10, out
