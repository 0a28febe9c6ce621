"""Same seed, same trial: in lockstep a trial's score depends on its seed, never on the machine.

The full stack (JSBSim vehicles in their own process or a thread, MAVSDK over UDP, the
controllers, radio and MCAP log) flies a short mission at --speed max: seed 0 twice (the
vehicles once in a child process, once in a thread: different timing, the same world), and
seed 1 for the spread that seeds make. Issue 13 asks the same-seed spread to be at most a
tenth of the spread across seeds; lockstep makes it zero. (`fieldbci bench lockstep` does the
five-and-five version on missions/tiny.yaml.)
"""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from typing import Any

import pytest
from mission_helpers import SHORT_TINY  # tests/mission_helpers.py

from fieldbci.mission import parse_mission
from fieldbci.telemetry.reader import read_log
from fieldbci.trial.trial import Trial

METRICS = ("normalized_reward", "mean_position_error_m", "mean_position_error_cruise_m", "completion_time_s",
           "min_separation_m", "energy_per_vehicle_j")


def _fly(tmp_path: Path, seed: int, vehicles: str, *, lockstep: bool = True,
         speed: float = math.inf) -> tuple[Any, dict[str, Any]]:
    mission = parse_mission(SHORT_TINY)

    async def go() -> Any:
        async with Trial(mission, policy="expert", speed=speed, seed=seed, base_port=0, vehicles=vehicles,
                         log_path=tmp_path / f"seed{seed}-{vehicles}.mcap", lockstep=lockstep) as trial:
            return await trial.run()

    result = asyncio.run(go())
    assert result.completed and not result.failures, result.failures
    assert result.score is not None
    return result, result.score


def test_same_seed_same_trial(tmp_path: Path) -> None:
    r_a, a = _fly(tmp_path, 0, "process")
    r_b, b = _fly(tmp_path, 0, "thread")
    _, c = _fly(tmp_path, 1, "thread")
    for m in METRICS:
        assert a[m] == b[m], (m, a[m], b[m])  # identical, not merely close
    across = {m: abs(float(a[m]) - float(c[m])) for m in METRICS}
    assert across["mean_position_error_m"] > 1e-4, across  # the seeds do make a difference
    for m in METRICS:
        assert abs(float(a[m]) - float(b[m])) <= 0.1 * across[m]
    assert r_a.sim_s == r_b.sim_s and r_a.missed_ticks == r_b.missed_ticks == 0
    print(f"speed max achieved {r_a.realtime_factor:.1f}x (process) and {r_b.realtime_factor:.1f}x (thread); "
          f"seed 1 vs 0: {across}")


def test_without_lockstep_the_world_keeps_the_wall_clock(tmp_path: Path) -> None:
    """`--no-lockstep`: the path before lockstep still flies the mission, at the speed asked."""
    result, score = _fly(tmp_path, 0, "thread", lockstep=False, speed=5.0)
    # The wall clock paces it: never faster than asked. How close to 5x it gets depends on the
    # machine's load (4.9x idle, 3.8x beside the rest of the suite): that is `bench trial`'s
    # figure, not a test's; here only that it ran sped up at all.
    assert score["complete"] and 1.0 < result.realtime_factor <= 5.1, result.realtime_factor
    assert read_log(tmp_path / "seed0-thread.mcap").info["lockstep"] == "false"


def test_max_speed_needs_lockstep() -> None:
    with pytest.raises(Exception, match="needs lockstep"):
        Trial(parse_mission(SHORT_TINY), speed=math.inf, lockstep=False)
