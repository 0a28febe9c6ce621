"""The async Python API end to end: `Trial` flies tiny.yaml through the real stack
(shim vehicles on JSBSim, MAVSDK over UDP on loopback, controllers, radio, MCAP) at 5x,
and the scorer reads the log it leaves."""

from __future__ import annotations

import asyncio
from pathlib import Path

from fieldbci import api
from fieldbci.telemetry import read_log

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def test_trial_api_flies_tiny_with_the_expert(tmp_path: Path) -> None:
    log_path = tmp_path / "tiny.mcap"
    samples: list[api.TrialProgress] = []

    async def main() -> api.TrialResult:
        mission = api.load_mission(MISSIONS / "tiny.yaml")
        policy = api.load_policy("expert")
        async with api.Trial(mission, policy=policy, speed=5.0, log_path=log_path, base_port=0,
                             progress=samples.append, progress_period_s=0.5) as trial:
            return await trial.run()

    result = asyncio.run(main())
    assert result.completed and not result.aborted and result.failures == []
    assert result.landed == {0: True, 1: True, 2: True, 3: True}
    # Flown faster than real time (how much faster is `fieldbci bench trial`'s business).
    assert result.sim_s > 40.0
    assert result.realtime_factor > 1.0, result.realtime_factor
    assert {s.stage for s in samples} >= {"assemble", "cruise", "land"}

    score = api.score(result.log_path)
    assert score == result.score
    assert score["completed"] and not score["truncated"]
    assert score["normalized_reward"] > 0.9
    assert score["mean_position_error_m"] < 0.5
    assert score["mean_position_error_cruise_m"] < 0.5
    assert score["separation_violations"] == 0 and score["min_separation_m"] > 1.5
    # The radio was really in the loop: some broadcasts lost, most delivered.
    assert 0.5 < score["link_delivery_ratio"] < 0.95
    assert score["policy_algo"] == "expert" and score["source"] == "fly"

    data = read_log(log_path)
    assert not data.truncated
    phases = [m["phase"] for m in data.topic("/mission").messages]
    assert phases[:3] == ["takeoff", "assemble", "cruise_start"]
    assert phases[-3:] == ["cruise_end", "land", "landed"]
    assert phases.count("hover_start") == 2 and phases.count("hover_end") == 2
    for k in range(4):
        truth = data.vehicle(k, "truth")
        assert truth.messages[-1]["on_ground"], f"uav{k} not on the ground at the end"
        assert len(data.vehicle(k, "telemetry")) > 300
        assert len(data.vehicle(k, "setpoint")) > 300
    # Followers only ever saw the master through the radio: their policy steps carry the age
    # of the newest delivered broadcast, which grows when packets are lost.
    ages = [m["obs_age_s"] for m in data.vehicle(1, "policy").messages if m["obs_age_s"] is not None]
    assert max(ages) > 0.1 and min(ages) >= 0.0
