"""The sim-to-SITL gap: one checkpoint flown headless (JSBSim in-process, `fieldbci eval`'s
path) and through the full SITL stack (`fieldbci fly`'s path), both logs scored the same way.

The headless runner and the SITL trial share the mission, the guidance, the radio model and
the scorer; what differs is what a field trial adds: MAVLink over UDP, MAVSDK's offboard
stream, PX4-style modes, the vehicles' sensor noise in the telemetry the master judges the
formation by, and timing on the wall clock.
"""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from typing import Any

from fieldbci.mission.loader import Mission
from fieldbci.trial.trial import PolicyLike, Trial, resolve_policy

METRICS = ("normalized_reward", "normalized_reward_master_cmd", "mean_position_error_m", "mean_position_error_cruise_m",
           "completion_time_s")


def fly_headless(mission: Mission, policy: PolicyLike, *, seed: int, log_path: Path) -> dict[str, Any]:
    """One headless trial with a log; its score."""
    from fieldbci.controllers.policies import ExpertPolicy, policy_algo, policy_sha256
    from fieldbci.headless.runner import run_headless
    from fieldbci.scoring import score_log
    from fieldbci.telemetry import FlightLog

    pol = resolve_policy(policy)
    # The expert's own name: "expert" (truth) or "expert-telemetry" (every vehicle's noisy GPS).
    follower: Any = pol.algo if isinstance(pol, ExpertPolicy) else pol
    log = FlightLog.create(log_path, mission=mission, seed=seed, speed=0.0, source="eval",
                           policy_algo=policy_algo(pol), policy_sha256=policy_sha256(pol))
    try:
        run_headless(mission, follower_policy=follower, seed=seed, log=log)
    finally:
        log.close()
    return dict(score_log(log_path))


async def fly_sitl(mission: Mission, policy: PolicyLike, *, seed: int, log_path: Path, speed: float,
                   base_port: int) -> dict[str, Any]:
    """One SITL trial with a log; its score."""
    async with Trial(mission, policy=policy, speed=speed, seed=seed, log_path=log_path,
                     base_port=base_port, allow_other_mission=True) as trial:
        result = await trial.run()
    assert result.score is not None
    return result.score


def relative_gap(sitl: float | None, headless: float | None) -> float | None:
    """|sitl - headless| / |headless| (None where either is missing or headless is 0)."""
    if sitl is None or headless is None or headless == 0 or not math.isfinite(headless):
        return None
    return abs(sitl - headless) / abs(headless)


def compare_sim_to_sitl(mission: Mission, policy: PolicyLike, *, seed: int, out_dir: Path,
                        speed: float = 5.0, base_port: int = 14540) -> dict[str, Any]:
    """Both flights of `policy` on `mission`; scores and relative gaps of the headline metrics."""
    out_dir.mkdir(parents=True, exist_ok=True)
    pol = resolve_policy(policy)
    headless = fly_headless(mission, pol, seed=seed, log_path=out_dir / f"{mission.name}-headless.mcap")
    sitl = asyncio.run(fly_sitl(mission, pol, seed=seed, log_path=out_dir / f"{mission.name}-sitl.mcap",
                                speed=speed, base_port=base_port))
    return {
        "mission": mission.name,
        "policy_algo": sitl.get("policy_algo"),
        "headless": {m: headless.get(m) for m in METRICS},
        "sitl": {m: sitl.get(m) for m in METRICS},
        "relative_gap": {m: relative_gap(sitl.get(m), headless.get(m)) for m in METRICS},
        "headless_log": headless.get("log"),
        "sitl_log": sitl.get("log"),
    }
