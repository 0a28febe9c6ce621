"""A campaign of `runner: sitl` flies each run through the whole stack (vehicles' process,
MAVSDK over UDP on free ports chosen at start, lockstep) and its row holds what `fieldbci fly` of the
same mission (tiny cut down: campaign_helpers.SHORT_TINY), policy and seed scores: in lockstep
the same seed is the same trial, whoever flies it. `speed: max` is accepted as `fly --speed max` is."""

from __future__ import annotations

import json
from pathlib import Path

from campaign_helpers import cli, write

from fieldbci import api

CAMPAIGN = """
name: sitl-tiny
runner: sitl
runs: 1
seed: 5
speed: max
grid:
  mission: [SHORT]
  policy: [expert-telemetry]
"""
SAME = ("normalized_reward", "normalized_reward_master_cmd", "mean_position_error_m",
        "mean_position_error_cruise_m", "completion_time_s", "separation_violations")


def test_a_sitl_campaign_row_is_the_fly_of_the_same_seed(tmp_path: Path) -> None:
    res = cli("campaign", "run", str(write(tmp_path / "c.yaml", CAMPAIGN)), "--out", str(tmp_path / "out"),
              "--workers", "1", cwd=tmp_path, timeout=400)
    assert res.returncode == 0, res.stderr
    rows = api.load_results(tmp_path / "out").to_pylist()
    assert len(rows) == 1 and rows[0]["status"] == "ok" and rows[0]["seed"] == 5, rows
    row = rows[0]
    assert Path(row["log_path"]).is_file()
    fly = cli("fly", str(tmp_path / "tiny-short.yaml"), "--policy", "expert-telemetry", "--seed", "5", "--speed", "max", "--base-port", "0",
              "--log", str(tmp_path / "fly.mcap"), "--json", cwd=tmp_path, timeout=400)
    assert fly.returncode == 0, fly.stderr
    score = json.loads(fly.stdout)["score"]
    assert score["completed"] and score["mean_position_error_cruise_m"] > 0.01, score
    assert {m: row[m] for m in SAME} == {m: score[m] for m in SAME}


def test_a_sitl_speed_out_of_range_is_refused(tmp_path: Path) -> None:
    for bad, says in (("0.05", "speed"), ("fast", "speed"), ("25", "speed")):
        f = write(tmp_path / "c.yaml", CAMPAIGN.replace("speed: max", f"speed: {bad}"))
        res = cli("campaign", "run", str(f), "--out", str(tmp_path / "out"), cwd=tmp_path)
        assert res.returncode == 2 and says in res.stderr and "Traceback" not in res.stderr, (bad, res.stderr)
