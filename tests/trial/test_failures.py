"""Followers that fail mid-flight are reported and the trial finishes with the others:
vehicle 2 stops answering MAVLink (`silence`), vehicle 3's policy raises. Real stack."""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fieldbci.api import Trial, TrialResult, load_mission
from fieldbci.core.records import FollowerView
from fieldbci.mission.formation import expert_follower_velocity
from fieldbci.telemetry import read_log

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
BASE_PORT = 17400
FAIL_AFTER_STEPS = 60


class BroadcastFollower:
    """A non-privileged follower: the expert law on the newest delivered broadcast,
    extrapolated by its age. The copy flying follower index 2 raises after a while."""

    algo = "test-broadcast"
    sha256 = ""

    def __init__(self) -> None:
        self.calls = 0

    def reset(self, n_followers: int) -> None:
        self.calls = 0

    def act(self, views: Sequence[FollowerView]) -> NDArray[np.float64]:
        self.calls += 1
        out = np.zeros((len(views), 3))
        for i, v in enumerate(views):
            if v.follower_index == 2 and self.calls > FAIL_AFTER_STEPS:
                raise RuntimeError("simulated policy crash")
            b = v.last_broadcast
            if b is None:
                continue
            m_pos = np.array(b.pos_ned_m) + np.array(b.vel_ned_mps) * v.broadcast_age_s
            out[i] = expert_follower_velocity(
                m_pos[None], np.array([b.yaw_rad]), np.zeros(1), np.array([b.vel_cmd_ned_mps]),
                np.array([[v.pos_ned_m]]), np.array([v.slot_offset_frd_m]),
            )[0, 0]
        return out


def test_silenced_vehicle_and_crashed_policy_are_reported_and_the_rest_finish(tmp_path: Path) -> None:
    log_path = tmp_path / "failures.mcap"

    async def main() -> TrialResult:
        mission = load_mission(MISSIONS / "tiny.yaml")
        async with Trial(mission, policy=BroadcastFollower(), speed=5.0, log_path=log_path,
                         base_port=BASE_PORT) as trial:
            fleet = trial.fleet
            assert fleet is not None

            async def saboteur() -> None:
                async with asyncio.timeout(60.0):
                    await fleet.cruise_started.wait()
                await asyncio.sleep(0.6)  # ~3 s of sim time into the spiral
                trial.silence(2)

            async with asyncio.TaskGroup() as tg:
                tg.create_task(saboteur())
                result = await trial.run()
            return result

    result = asyncio.run(main())
    assert result.completed, result.summary()
    kinds = {f.k: f.kind for f in result.failures}
    assert kinds == {2: "vehicle_lost", 3: "policy_failed"}, result.summary()
    assert "simulated policy crash" in next(f.message for f in result.failures if f.k == 3)
    # The silent vehicle cannot be landed from here; everyone else is on the ground,
    # including vehicle 3, which held position after its policy failed and then came home.
    assert result.landed == {0: True, 1: True, 2: False, 3: True}

    data = read_log(log_path)
    assert not data.truncated
    events = data.topic("/events").messages
    assert any(e["vehicle"] == 2 and e["kind"] == "vehicle_lost" for e in events)
    assert any(e["vehicle"] == 3 and e["kind"] == "policy_failed" for e in events)
    assert any(e["vehicle"] == 2 and e["kind"] == "vehicle:radio" for e in events)  # the shim's own record
    for k in (0, 1, 3):
        assert data.vehicle(k, "truth").messages[-1]["on_ground"], k
    # The master stopped waiting for the lost followers at the hover points: the mission did not
    # run into the settle timeouts (tiny: 10 s each), and follower 1 stayed in formation.
    score = result.score
    assert score is not None
    hovers = score["phases_s"]["hovers"]
    assert all(b - a < 3.0 + 2.0 + 5.0 for a, b in hovers), hovers
    f1 = score["per_vehicle"][1]
    assert f1["mean_position_error_cruise_m"] < 1.0 and f1["normalized_reward"] > 0.8, f1
