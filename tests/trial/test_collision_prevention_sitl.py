"""`swarm.collision_prevention_m` in SITL (shim vehicles, MAVSDK, lockstep, MCAP): the follower
whose policy flies it into the master (tests/headless/test_collision_prevention.py) is held off
by the ground station's guard on its command, as headless."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

from collision_helpers import RamsTheMaster, tiny_mission  # tests/collision_helpers.py

from fieldbci.api import Trial, TrialResult
from fieldbci.scoring import score_log
from fieldbci.telemetry import read_log


def test_the_guard_holds_the_rammer_off_the_master_in_sitl(tmp_path: Path) -> None:
    path = tmp_path / "sitl.mcap"

    async def main() -> TrialResult:
        async with Trial(tiny_mission(2.0, 0.05), policy=RamsTheMaster(), speed=math.inf, seed=0, base_port=0,
                         log_path=path) as trial:
            return await trial.run()

    result = asyncio.run(main())
    assert result.completed, result.summary()
    score = score_log(path)
    assert score["separation_violations"] == 0 and score["min_separation_m"] >= 1.5, score["min_separation_m"]
    rammer = next(r for r in score["per_vehicle"] if r["vehicle"] == 1)
    # Its slot is 3 m from the master; held off about 2 m from it, it is about 1 m off its slot.
    assert 0.7 < float(rammer["mean_position_error_cruise_m"]) < 1.8, rammer
    ev = read_log(path).topic("/events").messages
    starts = [m for m in ev if m["kind"] == "collision_prevention"]
    assert any(int(m["vehicle"]) == 1 and "master" in str(m["message"]) for m in starts), starts
    assert len([m for m in ev if m["kind"] == "collision_prevention_end"]) == len(starts)
