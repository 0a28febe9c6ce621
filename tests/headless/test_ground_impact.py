"""A follower flown into the ground by its own commands is a wreck, not a rocket.

At 80 % extra broadcast loss a learned follower that never heard the master flew a steady
descent at 9 m/s into the ground (bench learning, spiral_5 family seed 9100, mission 004, run
seed 5000, session 16): JSBSim's gear flipped it, the contact forces threw it 350 m up at 180 m/s,
and 27 s later its state was NaN and the whole run failed, so the benchmark dropped that run
from the policy's mean. A crash is what a field trial would have had: the vehicle stays where it
hit, motors dead, the trial records the crash and goes on without it, and the run is scored
with that follower lost.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from test_runner import BroadcastFollower  # tests/headless/test_runner.py

from fieldbci.core.records import FollowerView
from fieldbci.headless.runner import run_headless
from fieldbci.mission import load_mission
from fieldbci.scoring.lost import followers_lost_in_flight
from fieldbci.scoring.trial import score_data
from fieldbci.telemetry import FlightLog, read_log

REPO = Path(__file__).resolve().parents[2]
DIVE_NED_MPS = (6.0, 0.0, 2.0)  # 6 m/s along the ground, 2 m/s down: a landing never moves so


class DivingFollower(BroadcastFollower):
    """Follower 0 flies `DIVE_NED_MPS` whatever it sees; the others fly `BroadcastFollower`'s
    law (the expert law on the newest delivered broadcast, dead-reckoned over its age)."""

    algo = "dive-test"

    def act(self, views: Sequence[FollowerView]) -> NDArray[np.float64]:
        out = super().act(views)
        out[0] = DIVE_NED_MPS
        return out


def test_a_follower_flown_into_the_ground_is_a_wreck_and_the_trial_goes_on(tmp_path: Path) -> None:
    mission = load_mission(REPO / "missions" / "tiny.yaml")
    path = tmp_path / "dive.mcap"
    log = FlightLog.create(path, mission=mission, seed=0, speed=0.0, source="sim", policy_algo="dive-test")
    try:
        result = run_headless(mission, follower_policy=DivingFollower(), seed=0, log=log)
    finally:
        log.close()
    data = read_log(path)
    events = data.topic("/events")
    crash_i = [i for i, m in enumerate(events.messages) if m.get("kind") == "crashed"]
    crashes = [events.messages[i] for i in crash_i]
    assert [m.get("vehicle") for m in crashes] == [1], crashes
    assert "flown into the ground at 6." in crashes[0]["message"], crashes  # at the speed it was flown
    t_crash_s = float(events.t_ns[crash_i[0]]) / 1e9
    truth = data.topic("/uav1/truth")
    t_s = truth.t_ns / 1e9
    pos = truth.vectors("pos_ned_m")
    assert np.isfinite(pos).all()
    # Where it hit it stays: after the crash never more than 1 m above the ground nor 1 m
    # from where it came down (the old world flipped it and threw it up and away).
    after = t_s >= t_crash_s
    assert after.sum() > 50, "the log goes on after the crash"
    ground_down_m = float(pos[0, 2])  # resting on its pad at the start
    assert float((ground_down_m - pos[after, 2]).max()) < 1.0
    assert float(np.linalg.norm(pos[after, :2] - pos[after][0, :2], axis=1).max()) < 1.0
    # The trial went on and was scored: the wreck is a lost follower, the others are not.
    score, series = score_data(data, with_series=True)
    assert series is not None
    lost = followers_lost_in_flight(series)
    print("crash at", t_crash_s, "lost", lost, "completed", result.completed, score.get("normalized_reward"),
          score.get("complete"), score.get("incomplete_reasons"))
    assert lost == [0]
