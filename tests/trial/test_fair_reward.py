"""The privileged expert earns the normalized reward on a tight spiral, headless and through
the full SITL stack (on spiral_5 the new figure beside the paper-literal one:
tests/scoring/test_sim_flight.py, from that module's expert flight).

missions/tight_2.yaml: radius 18 m at 6 m/s (0.33 rad/s), followers left and right at 4 m.
A follower holding its slot flies 1.33 m/s off the master's command, beyond the 1 m/s
tolerance, so the paper-literal rule (`normalized_reward_master_cmd`) scores the expert as
wrong for most of the cruise (measured seed 0: 0.63 headless, 0.78 SITL) and the
rigid-slot rule (`normalized_reward`) as right (0.995 headless, 1.000 SITL).
"""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

from fieldbci.mission import load_mission
from fieldbci.trial.compare import fly_headless, fly_sitl

ROOT = Path(__file__).resolve().parents[2]


def _check_tight(score: dict, *, old_below: float) -> None:
    assert score["completed"] and not score["truncated"], score["warnings"]
    assert score["mean_position_error_cruise_m"] < 0.5, score  # it really holds its slots
    assert score["normalized_reward"] >= 0.95, score
    assert score["normalized_reward_master_cmd"] < old_below, score
    for row in score["per_vehicle"][1:]:
        assert row["normalized_reward"] >= 0.95, row
        assert row["normalized_reward_master_cmd"] < row["normalized_reward"], row


def test_expert_on_a_tight_spiral_headless(tmp_path: Path) -> None:
    mission = load_mission(ROOT / "missions" / "tight_2.yaml")
    score = fly_headless(mission, "expert", seed=0, log_path=tmp_path / "tight-headless.mcap")
    print("tight_2 headless:", score["normalized_reward"], score["normalized_reward_master_cmd"])
    _check_tight(score, old_below=0.8)


def test_expert_on_a_tight_spiral_through_sitl(tmp_path: Path) -> None:
    mission = load_mission(ROOT / "missions" / "tight_2.yaml")
    # In lockstep (the default) as fast as the machine allows: the world waits for the
    # controllers, so a busy machine gives a slower trial, not another one (before lockstep
    # this flew at 2x: at 5x a loaded machine missed control ticks).
    score = asyncio.run(fly_sitl(mission, "expert", seed=0, log_path=tmp_path / "tight-sitl.mcap", speed=math.inf,
                                 base_port=0))
    print("tight_2 SITL:", score["normalized_reward"], score["normalized_reward_master_cmd"])
    _check_tight(score, old_below=0.92)
