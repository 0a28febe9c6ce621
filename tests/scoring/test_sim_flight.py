"""Real headless flights (JSBSim) logged and scored from the log alone: expert followers score
well (and the runner's own figures of that flight hold the formation, the timing and the
link), hovering followers through `fieldbci sim` clearly worse, and a `fieldbci sim` flight
SIGKILLed mid-cruise still reads and scores up to the cut."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from assembly_helpers import check_headless_flies_plan, check_plan_differs_per_vehicle

from fieldbci.headless.result import HeadlessResult
from fieldbci.headless.runner import run_headless
from fieldbci.mission import load_mission
from fieldbci.mission.assembly import assembly_plan
from fieldbci.scoring import score_log
from fieldbci.telemetry import FlightLog, read_log

# One xdist worker flies this module's module-scoped flight once for all its tests (`make test`
# runs `--dist loadgroup`; split over two workers the fixture flew on both).
pytestmark = pytest.mark.xdist_group("sim_flight")


REPO = Path(__file__).resolve().parents[2]
S = 1_000_000_000


def _sim(*args: str, timeout_s: float = 500) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "fieldbci", "sim", *args], capture_output=True, text=True,
                          cwd=REPO, timeout=timeout_s)


@pytest.fixture(scope="module")
def expert(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], HeadlessResult, Path]:
    """spiral_5, expert followers, seed 0, flown in this process the way `fieldbci sim --log`
    flies it (the CLI's own path is flown below with hovering followers and SIGKILLed): the
    log's scores and the runner's own in-process result of the same flight. One flight for
    the scorer's and the runner's checks (until session 17 tests/headless/test_runner.py flew
    it a second time)."""
    log = tmp_path_factory.mktemp("sim") / "spiral5-expert.mcap"
    mission = load_mission(REPO / "missions" / "spiral_5.yaml")
    flog = FlightLog.create(log, mission=mission, seed=0, speed=0.0, source="sim", policy_algo="expert",
                            policy_sha256="")
    try:
        result = run_headless(mission, follower_policy="expert", seed=0, log=flog)
    finally:
        flog.close()
    return score_log(log), result, log


def test_expert_spiral5_scores_from_the_log(expert: tuple[dict[str, Any], HeadlessResult, Path]) -> None:
    scores, result, _ = expert
    assert scores["completed"] and not scores["truncated"]
    assert scores["normalized_reward"] > 0.95
    assert scores["mean_position_error_m"] < 0.3
    assert scores["mean_position_error_cruise_m"] < 0.3
    assert all(row["normalized_reward"] > 0.95 for row in scores["per_vehicle"][1:])
    assert scores["separation_violations"] == 0 and scores["min_separation_m"] > 1.5
    # 315 m at 9 m/s, 4 stops with 1.5 m/s^2 ramps (6 s lost each) and four hovers of 10 s:
    # about 99 s when the formation settles at once.
    assert 92.0 < scores["completion_time_s"] < 108.0
    assert 0.6 < scores["link_delivery_ratio"] < 0.85  # about a quarter of broadcasts lost (DESIGN.md)
    assert scores["energy_j"]["computation"] > 0 and scores["energy_j"]["communication"] > 0
    assert scores["energy_j"]["propulsion"] > 1e4
    # The runner's own in-process figures (from its state, not the log) agree with the log's.
    assert scores["mean_position_error_cruise_m"] == pytest.approx(result.mean_slot_error_cruise_m, abs=2e-3)
    assert scores["mean_position_error_m"] == pytest.approx(result.mean_slot_error_mission_m, abs=2e-3)


def test_spiral5_expert_keeps_formation_by_the_runners_figures(expert: tuple[dict[str, Any], HeadlessResult, Path]) -> None:
    r = expert[1]
    assert r.completed
    assert r.slot_error_mean_cruise_m.shape == (5,)
    assert r.mean_slot_error_cruise_m < 0.3, r.summary_lines()
    assert r.mean_slot_error_mission_m < 0.3
    assert np.all(r.slot_error_max_cruise_m < 1.0)
    assert r.min_separation_m >= 1.5, r.summary_lines()
    assert r.separation_violation_s == 0.0


def test_spiral5_headless_takeoff_and_assembly_targets_are_the_sitl_plan(
        expert: tuple[dict[str, Any], HeadlessResult, Path]) -> None:
    """tests/headless/test_same_assembly_plan.py's check, on this flight (for the suite's time)."""
    mission = load_mission(REPO / "missions" / "spiral_5.yaml")
    plan = assembly_plan(mission)
    check_headless_flies_plan(read_log(expert[2]), plan)
    check_plan_differs_per_vehicle(mission, plan)


def test_spiral5_mission_timing_and_link(expert: tuple[dict[str, Any], HeadlessResult, Path]) -> None:
    r = expert[1]
    # 315 m at 9 m/s with 1.5 m/s^2 ramps into and out of 4 stops (~59 s) plus 4 hovers of 10 s.
    assert 92.0 < r.completion_s < 108.0
    assert r.sim_s > r.completion_s + 20.0  # takeoff, assembly and landing come on top
    # About a quarter of the broadcasts to a follower 3 m away are lost (DESIGN.md).
    assert 0.6 < r.delivery_ratio < 0.85
    # 10 Hz to each of 5 followers over the cruise, and over the hold before it (the master is
    # on the radio once assembled, as in SITL): a few seconds at most on this mission.
    assert 5 * 10 * (r.completion_s + 0.5) < r.broadcasts < 5 * 10 * (r.completion_s + 15.0)
    assert np.all(r.propulsion_energy_j > 100.0 * r.completion_s)  # > 100 W each, all along


def test_spiral5_reports_both_reward_figures(expert: tuple[dict[str, Any], HeadlessResult, Path]) -> None:
    """On the shipped mission (30-50 m radius, 3 m slots) the paper-literal rule was nearly fair
    already: both figures are reported, the rigid-slot one at least the old one for the expert,
    for the swarm and for every follower (the same flight as above, scored from its log)."""
    scores = expert[0]
    new, old = scores["normalized_reward"], scores["normalized_reward_master_cmd"]
    assert 0.0 <= old <= new <= 1.0 and new >= 0.95, (new, old)
    for row in scores["per_vehicle"][1:]:
        assert row["normalized_reward_master_cmd"] <= row["normalized_reward"], row


def test_hovering_followers_score_clearly_worse(expert: tuple[dict[str, Any], HeadlessResult, Path], tmp_path: Path) -> None:
    log = tmp_path / "spiral5-hover.mcap"
    # Hovering followers never settle. 50 s of sim time covers takeoff, assembly (the cruise
    # starts by 31 s) and about 20 s of the first cruise leg; scored up to there.
    res = _sim(str(REPO / "missions" / "spiral_5.yaml"), "--followers", "hover", "--max-sim-s", "50", "--log", str(log))
    assert res.returncode == 1, res.stderr  # not completed
    bad = score_log(log)
    good = expert[0]
    assert bad["policy_algo"] == "hover" and bad["completed"] is False
    # Not finished: no mission figures; the flown part is still there to compare, labelled so.
    assert bad["complete"] is False and good["complete"] is True
    assert [r["kind"] for r in bad["incomplete_reasons"]] == ["mission_not_finished"]
    assert bad["normalized_reward"] is None and bad["mean_position_error_m"] is None
    flown = bad["flown"]
    assert flown["window_s"]["mission"] > 10.0
    assert flown["normalized_reward"] < good["normalized_reward"] - 0.1
    assert flown["mean_position_error_m"] > 10.0 > 100 * good["mean_position_error_m"]
    # The CLI prints the runner's own figures of the flight and says it did not complete.
    m = re.search(r"mean slot error: cruise ([0-9.]+) m, mission ([0-9.]+) m", res.stdout)
    assert m and float(m.group(2)) > 10.0, res.stdout
    assert "NOT completed" in res.stdout and "link: " in res.stdout, res.stdout


def test_sigkilled_sim_reads_and_scores_up_to_the_cut(tmp_path: Path) -> None:
    log = tmp_path / "killed.mcap"
    # spiral_5, not tiny: its 86 s of guidance leave many seconds of wall time after the kill
    # point, so a fast machine cannot finish the mission between our poll and the kill.
    proc = subprocess.Popen([sys.executable, "-m", "fieldbci", "sim", str(REPO / "missions" / "spiral_5.yaml"), "--log", str(log)],
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    seen_t = 0
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
            if not log.exists() or log.stat().st_size < 1000:
                continue
            try:
                data = read_log(log)
            except Exception:  # noqa: BLE001 - before the first chunk there is little to read
                continue
            mission = data.topic("/mission")
            starts = [t for t, m in zip(mission.t_ns, mission.messages, strict=True) if m["phase"] == "cruise_start"]
            truth = data.topic("/uav0/truth").t_ns
            if starts and len(truth) and truth.max() > starts[0] + 5 * S:
                seen_t = int(truth.max())
                os.kill(proc.pid, signal.SIGKILL)
                break
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "the sim finished before it could be killed mid-cruise"
    data = read_log(log)
    assert data.truncated and not data.closed_cleanly
    assert int(data.topic("/uav0/truth").t_ns.max()) >= seen_t  # nothing already flushed is lost
    scores = score_log(log)
    assert scores["truncated"] is True and scores["completed"] is False
    assert scores["complete"] is False
    assert {r["kind"] for r in scores["incomplete_reasons"]} == {"truncated", "mission_not_finished"}
    # No mission figure from a cut log; the flown part's, over the window that exists (>= 5 s
    # of cruise before the kill, up to the last truth sample), under "flown".
    for key in ("normalized_reward", "mean_position_error_m", "completion_time_s"):
        assert scores[key] is None, key
    flown = scores["flown"]
    assert flown["window_s"]["mission"] >= 5.0
    assert flown["completion_time_s"] is None
    assert flown["normalized_reward"] > 0.9
    assert flown["mean_position_error_m"] < 0.3
    assert len(scores["per_vehicle"]) == 6  # spiral_5: master and 5 followers
    assert all(row["normalized_reward"] is None and row["flown"]["normalized_reward"] is not None
               for row in scores["per_vehicle"][1:])
