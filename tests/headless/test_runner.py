"""Whole headless trials on JSBSim: bad and learned-style followers on tiny.yaml, and the
sim-time limit (spiral_5 with expert followers: the runner's figures of that flight are
checked in tests/scoring/test_sim_flight.py, on the flight it scores from its log; the MCAP
log through `fieldbci sim` in test_sim_command.py)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.records import FollowerView
from fieldbci.headless.runner import run_headless
from fieldbci.mission import load_mission
from fieldbci.mission.formation import expert_follower_velocity

REPO = Path(__file__).resolve().parents[2]


class BroadcastFollower:
    """A non-privileged follower: the expert law fed only from its views (noisy own GPS,
    the newest delivered broadcast, dead-reckoned over its age)."""

    algo = "broadcast-expert"

    def __init__(self) -> None:
        self.seen: list[FollowerView] = []

    def reset(self, n_followers: int) -> None:
        self.n = n_followers

    def act(self, views: Sequence[FollowerView]) -> NDArray[np.float64]:
        self.seen.extend(views)
        out = np.zeros((len(views), 3))
        for i, v in enumerate(views):
            b = v.last_broadcast
            if b is None:
                continue
            mpos = np.array(b.pos_ned_m) + np.array(b.vel_ned_mps) * v.broadcast_age_s
            out[i] = expert_follower_velocity(
                mpos[None], np.array([b.yaw_rad]), np.zeros(1), np.array([b.vel_cmd_ned_mps]),
                np.array([[v.pos_ned_m]]), np.array([v.slot_offset_frd_m]),
            )[0, 0]
        return out


def test_followers_see_only_noisy_sensors_and_delivered_broadcasts() -> None:
    mission = load_mission(REPO / "missions" / "tiny.yaml")
    policy = BroadcastFollower()
    learned = run_headless(mission, follower_policy=policy, seed=3)
    hover = run_headless(mission, follower_policy="hover", seed=3)
    assert learned.completed and hover.completed
    assert learned.policy == "broadcast-expert" and hover.policy == "hover"
    views = policy.seen
    assert {v.follower_index for v in views} == {0, 1, 2}
    ages = np.array([v.broadcast_age_s for v in views if v.last_broadcast is not None])
    assert ages.min() >= 0.0 and np.median(ages) < 0.2  # 10 Hz broadcasts, some lost
    assert ages.max() > 0.15  # ...and losses show as older views
    # The policy's first step: the broadcasts of the hold before the cruise are there (as in
    # SITL), the master at rest with no plan point yet.
    first = views[:3]
    assert all(v.last_broadcast is not None and v.broadcast_age_s < 0.5 for v in first), [v.broadcast_age_s for v in first]
    assert all(math.isnan(v.last_broadcast.path_s_m) and v.last_broadcast.hover_index == -1 for v in first if v.last_broadcast)
    assert all(v.last_broadcast.vel_cmd_ned_mps == (0.0, 0.0, 0.0) for v in first if v.last_broadcast)
    # Own position is the estimate: truth plus a Gauss-Markov error (std 0.3 m, tau 2 s), so
    # consecutive views 50 ms apart differ from their own velocity by 0.3 sqrt(2 (1 - e^-0.025))
    # = 0.067 m per axis: correlated, not white (white 0.3 m noise would give 0.42 m).
    f0 = [v for v in views if v.follower_index == 0]
    pos = np.array([v.pos_ned_m for v in f0])
    vel = np.array([v.vel_ned_mps for v in f0])
    jump = pos[1:] - pos[:-1] - vel[:-1] * 0.05
    assert 0.045 < float(jump.std(axis=0).mean()) < 0.1
    # The bad follower stays where it was: its error grows as the master leaves.
    assert hover.mean_slot_error_cruise_m > 10.0
    assert learned.mean_slot_error_cruise_m < 1.2  # seeds 3-5: 0.76-1.01 m
    assert hover.completion_s > learned.completion_s  # never settles: every hover times out


def test_max_sim_s_stops_the_trial() -> None:
    r = run_headless(load_mission(REPO / "missions" / "tiny.yaml"), seed=0, max_sim_s=12.0)
    assert not r.completed
    assert 12.0 <= r.sim_s < 12.1
    assert np.isnan(r.completion_s)
