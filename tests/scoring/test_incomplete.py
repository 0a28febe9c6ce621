"""Incomplete runs never score as good ones: `complete: false` with its reasons, mission
metrics only over windows that exist, and aggregates that keep them apart.

Hand-made logs on tiny.yaml, so every window is known: the master flies north at 5 m/s
from cruise_start (t = 1 s); the followers hold their slots exactly up to t = 4 s and drift
1 m off from there on (the flight home after an abort, or just a worse second half).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fieldbci.cli import main
from fieldbci.mission import load_mission
from fieldbci.mission.slots import slot_positions_ned
from fieldbci.scoring import score_log
from fieldbci.scoring.aggregate import aggregate
from fieldbci.telemetry import FlightLog, read_log

REPO = Path(__file__).resolve().parents[2]
S = 1_000_000_000
HZ = 10


def _write(path: Path, *, end_s: float = 10.0, abort_s: float | None = None, finish: bool = True,
           fail: tuple[int, str] | None = None, landed: list[int] | None = None) -> Path:
    """A trial log up to `end_s`; `abort_s`: abort + land records then; `finish`: the mission's
    hover/cruise end records at 8-9 s; `fail`: (vehicle, kind) error record at 3 s."""
    mission = load_mission(REPO / "missions" / "tiny.yaml")
    offsets = mission.slot_offsets_frd_m()
    with FlightLog.create(path, mission=mission, seed=3, source="fly", policy_algo="hand") as log:
        log.mission(0, "takeoff")
        log.mission(1 * S, "cruise_start")
        log.mission(2 * S, "hover_start", hover_index=0)
        log.mission(3 * S, "hover_end", hover_index=0)
        if finish:
            log.mission(8 * S, "hover_start", hover_index=1)
            log.mission(9 * S, "hover_end", hover_index=1)
            log.mission(9 * S, "cruise_end")
            log.mission(9 * S, "land")
        if abort_s is not None:
            log.event(int(abort_s * S), None, "abort", "interrupted (SIGINT)", "warning")
            log.mission(int(abort_s * S), "land")
        if fail is not None:
            log.event(3 * S, fail[0], fail[1], "no telemetry for 2 s", "error")
        if landed is not None:
            log.mission(int(end_s * S), "landed", detail=f"landed: {landed}")
        for i in range(int(end_s * HZ) + 1):
            t_s = i / HZ
            master = np.array([5.0 * t_s, 0.0, -10.0])
            slots = slot_positions_ned(master[None], np.array([0.0]), offsets)[0]
            pos = np.vstack([master, slots + ([0.0, 0.0, 0.0] if t_s <= 4.0 else [1.0, 0.0, 0.0])])
            state = SimpleNamespace(pos_ned_m=pos, vel_ned_mps=np.zeros((4, 3)), rpy_rad=np.zeros((4, 3)),
                                    rates_frd_radps=np.zeros((4, 3)), motor_cmd=np.full((4, 4), 0.5),
                                    propulsion_power_w=np.full(4, 100.0), on_ground=np.zeros(4, dtype=bool))
            for k in range(4):
                log.truth(int(t_s * S), k, state)
                # Followers copy the master's command until 4 s, then fly 3 m/s off it.
                vel = [5.0, 0.0, 0.0] if k == 0 or t_s <= 4.0 else [2.0, 0.0, 0.0]
                log.setpoint(int(t_s * S), k, vel, yaw_rad=0.0 if k == 0 else None,
                             yaw_rate_radps=0.0 if k == 0 else None)
    return path


def test_complete_run_is_complete(tmp_path: Path) -> None:
    s = score_log(_write(tmp_path / "ok.mcap", landed=[0, 1, 2, 3]))
    assert s["complete"] is True and s["incomplete_reasons"] == []
    assert s["completion_time_s"] == 8.0  # cruise_start 1 s to the last hover's end 9 s
    assert s["window_s"]["mission"] == 8.0
    # Ticks at 1.0..4.0 s in the slots exactly, 4.1..9.0 s (50 of the 81 in [1, 9] s) at 1 m.
    assert s["mean_position_error_m"] == pytest.approx(50 / 81, abs=1e-6)
    assert "flown" not in s and not any(row["failed"] for row in s["per_vehicle"])


def test_sigint_and_sigkill_of_the_same_run_score_the_same_window(tmp_path: Path) -> None:
    """SIGINT: abort at 4 s, then the flight home logged (errors of 1 m) until 10 s.
    SIGKILL: the log stops at 4 s. Both flew the same 3 s of mission: same figures."""
    interrupted = score_log(_write(tmp_path / "int.mcap", abort_s=4.0, finish=False, end_s=10.0,
                                   landed=[0, 1, 2, 3]))
    killed = score_log(_write(tmp_path / "kill.mcap", finish=False, end_s=4.0))
    for s in (interrupted, killed):
        assert s["complete"] is False
        assert s["normalized_reward"] is None and s["mean_position_error_m"] is None
        assert s["completion_time_s"] is None and s["flown"]["completion_time_s"] is None
        assert s["flown"]["window_s"]["mission"] == 3.0  # cruise_start 1 s .. the cut at 4 s
        assert s["flown"]["mean_position_error_m"] == pytest.approx(0.0, abs=1e-9)
        assert s["flown"]["normalized_reward"] == 1.0
        assert all(row["normalized_reward"] is None and row["flown"]["normalized_reward"] == 1.0
                   for row in s["per_vehicle"][1:])
    assert [r["kind"] for r in interrupted["incomplete_reasons"]] == ["abort", "mission_not_finished"]
    assert interrupted["incomplete_reasons"][0]["message"] == "aborted: interrupted (SIGINT)"
    assert interrupted["incomplete_reasons"][0]["t_s"] == 4.0
    assert [r["kind"] for r in killed["incomplete_reasons"]] == ["mission_not_finished"]


def test_truncated_log_scores_only_what_it_holds(tmp_path: Path) -> None:
    whole = _write(tmp_path / "whole.mcap", end_s=10.0, landed=[0, 1, 2, 3])
    cut = tmp_path / "cut.mcap"
    blob = whole.read_bytes()
    cut.write_bytes(blob[: int(len(blob) * 0.6)])
    data = read_log(cut)
    assert data.truncated
    s = score_log(cut)
    kinds = [r["kind"] for r in s["incomplete_reasons"]]
    assert s["complete"] is False and "truncated" in kinds
    assert s["normalized_reward"] is None and s["mean_position_error_m"] is None
    t_last = float(data.vehicle(0, "truth").t_ns.max()) / S
    win = s["flown"]["window_s"]["mission"]
    # The flown window is what the file still holds: from cruise_start to the mission's end
    # (if its records survived) or to the last truth sample, never more.
    assert 0.0 < win <= min(8.0, t_last - 1.0) + 1e-6


def test_lost_vehicle_and_not_landed_make_a_run_incomplete(tmp_path: Path) -> None:
    s = score_log(_write(tmp_path / "lost.mcap", fail=(2, "vehicle_lost"), landed=[0, 1, 3]))
    assert s["complete"] is False
    assert [r["kind"] for r in s["incomplete_reasons"]] == ["vehicle_failed", "not_landed"]
    assert s["incomplete_reasons"][0]["message"] == "vehicle 2 vehicle_lost: no telemetry for 2 s"
    assert s["incomplete_reasons"][1]["message"] == "vehicles [2] not landed at the end"
    # The mission ran to its end: the healthy followers' own figures stand, the lost one's
    # and the swarm's move under "flown".
    rows = s["per_vehicle"]
    assert rows[2]["failed"] and rows[2]["normalized_reward"] is None and "flown" in rows[2]
    for k in (1, 3):
        assert not rows[k]["failed"] and rows[k]["mean_position_error_m"] == pytest.approx(50 / 81, abs=1e-6)
    assert s["normalized_reward"] is None and s["flown"]["window_s"]["mission"] == 8.0


def test_aggregate_leaves_incomplete_runs_out_unless_asked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = _write(tmp_path / "good.mcap", landed=[0, 1, 2, 3])
    aborted = _write(tmp_path / "aborted.mcap", abort_s=4.0, finish=False, landed=[0, 1, 2, 3])
    assert main(["score", str(good), str(aborted), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_runs"] == 1 and out["include_incomplete"] is False
    assert [b["log"] for b in out["incomplete"]] == [str(aborted)]
    assert out["incomplete"][0]["reasons"][0] == "aborted: interrupted (SIGINT)"
    (group,) = out["groups"]
    assert (group["n_runs"], group["n_incomplete"]) == (1, 1)
    err = group["metrics"]["mean_position_error_m"]
    assert err["n"] == 1 and err["mean"] == pytest.approx(50 / 81, abs=1e-6)
    assert group["metrics"]["completion_time_s"]["mean"] == 8.0

    assert main(["score", str(good), str(aborted), "--json", "--include-incomplete"]) == 0
    out = json.loads(capsys.readouterr().out)
    (group,) = out["groups"]
    assert out["n_runs"] == 2 and group["n_runs"] == 2
    err = group["metrics"]["mean_position_error_m"]
    assert err["n"] == 2 and err["mean"] == pytest.approx((50 / 81 + 0.0) / 2, abs=1e-6)
    assert group["metrics"]["completion_time_s"]["n"] == 1  # the aborted run has none to give

    assert main(["score", str(good), str(aborted)]) == 0
    text = capsys.readouterr().out
    assert "complete: false" in text and "INCOMPLETE RUN" in text
    assert "incomplete runs (1, left out of the means" in text
    assert f"{aborted}: aborted: interrupted (SIGINT)" in text


def test_a_truncated_log_alone_in_its_group_is_flagged(tmp_path: Path) -> None:
    """The run that used to become its group's only row without a flag."""
    whole = _write(tmp_path / "w.mcap", landed=[0, 1, 2, 3])
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: int(whole.stat().st_size * 0.6)])
    runs = [score_log(cut)]
    agg = aggregate(runs)
    (group,) = agg["groups"]
    assert group["n_runs"] == 0 and group["n_incomplete"] == 1
    assert group["metrics"]["normalized_reward"]["mean"] is None
    assert any("truncated" in r for r in agg["incomplete"][0]["reasons"])
    assert math.isclose(aggregate(runs, include_incomplete=True)["groups"][0]["metrics"]["normalized_reward"]["mean"],
                        runs[0]["flown"]["normalized_reward"])
