"""`swarm.collision_prevention_m` in the headless runner: a follower whose policy flies it
straight at the master is held off by the guard (real JSBSim, tiny.yaml), the guard's episodes
are in the log, and a mission without the setting flies exactly as before."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from collision_helpers import RamsTheMaster, tiny_mission  # tests/collision_helpers.py

from fieldbci.headless.result import HeadlessResult
from fieldbci.headless.runner import run_headless
from fieldbci.mission import Mission, parse_mission
from fieldbci.telemetry import FlightLog, read_log

# One xdist worker flies this module's module-scoped flight once for all its tests (`make test`
# runs `--dist loadgroup`; split over two workers the fixture flew on both).
pytestmark = pytest.mark.xdist_group("collision_prevention")


REPO = Path(__file__).resolve().parents[2]


def _fly(mission: Mission, path: Path, policy: Any) -> tuple[HeadlessResult, Any]:
    log = FlightLog.create(path, mission=mission, seed=0, speed=0.0, source="sim")
    try:
        result = run_headless(mission, follower_policy=policy, seed=4, log=log)
    finally:
        log.close()
    return result, read_log(path)


@pytest.fixture(scope="module")
def rammed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[HeadlessResult, Any]]:
    # GPS errors of 0.05 m: the guard works on the ground station's estimates, and this checks
    # the guard itself; with 0.3 m errors per axis on each vehicle the estimated distance is off
    # by 0.7 m (one sigma) and a guard needs that much more margin (docs/collision.md).
    d = tmp_path_factory.mktemp("cp")
    return {"off": _fly(tiny_mission(None, 0.05), d / "off.mcap", RamsTheMaster()),
            "on": _fly(tiny_mission(2.0, 0.05), d / "on.mcap", RamsTheMaster())}


def test_without_the_guard_the_rammer_flies_into_the_master(rammed: dict[str, tuple[HeadlessResult, Any]]) -> None:
    r, _ = rammed["off"]
    assert r.completed
    assert r.min_separation_m < 1.0, r.summary_lines()
    assert r.separation_violation_s > 5.0
    assert float(r.slot_error_mean_cruise_m[0]) > 2.5, r.slot_error_mean_cruise_m


def test_the_guard_keeps_every_pair_apart(rammed: dict[str, tuple[HeadlessResult, Any]]) -> None:
    r, data = rammed["on"]
    assert r.completed
    assert r.min_separation_m >= 1.5, r.summary_lines()
    assert r.separation_violation_s == 0.0
    # The rammer's slot is 3 m from the master: flown into the master it is 3 m off its slot
    # (below); held off about the guard's 2 m, about 1 m off it.
    assert 0.7 < float(r.slot_error_mean_cruise_m[0]) < 1.8, r.slot_error_mean_cruise_m
    # The others fly their slots as without the guard (3 m from the master and each other).
    assert float(np.max(r.slot_error_mean_cruise_m[1:])) < 1.2, r.slot_error_mean_cruise_m
    ev = [m for m in data.topic("/events").messages if str(m["kind"]).startswith("collision_prevention")]
    starts = [m for m in ev if m["kind"] == "collision_prevention"]
    ends = [m for m in ev if m["kind"] == "collision_prevention_end"]
    assert starts and {int(m["vehicle"]) for m in starts} >= {1}, ev
    assert "master" in str(starts[0]["message"]) and "2 m" in str(starts[0]["message"])
    assert len(ends) == len(starts)  # every episode closed, the last at the cruise's end


def test_a_mission_without_the_setting_hashes_as_before_and_an_idle_guard_changes_nothing() -> None:
    plain = parse_mission((REPO / "missions" / "tiny.yaml").read_text(), source="tiny")
    assert tiny_mission(None).sha256 == plain.sha256  # checkpoints and logs made before still match
    assert tiny_mission(2.0).sha256 != plain.sha256
    # A guard that never acts (0.1 m: no pair comes within reach of it) leaves the flight bit
    # for bit as without one.
    a = run_headless(plain, follower_policy="expert-telemetry", seed=1, max_sim_s=40.0)
    b = run_headless(tiny_mission(0.1), follower_policy="expert-telemetry", seed=1, max_sim_s=40.0)
    assert a.min_separation_m == b.min_separation_m
    assert np.array_equal(a.slot_error_mean_cruise_m, b.slot_error_mean_cruise_m)
