"""The swarm keeps clear of a vehicle flying its own failsafe, in SITL (shim vehicles, MAVSDK,
lockstep, MCAP) and headless alike (`fieldbci.faults.keepclear`).

missions/tiny.yaml with the formation [up, down, right] and a 15 s first hover: `up` is 3 m
above the master, `down` 3 m below it. Without keeping clear, PX4's landing of `up` in place
comes down through both (headless, before this rule: 0.29 m).
"""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from fieldbci.api import Trial, TrialResult
from fieldbci.core.rates import GPS_FIX_HZ
from fieldbci.headless.runner import run_headless
from fieldbci.mission import Mission, parse_mission
from fieldbci.scoring import score_log
from fieldbci.scoring.faults import fault_event_sequence
from fieldbci.telemetry import FlightLog, read_log

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
CONTROL_S = 0.05
MIN_SEP_M = 1.5


def _mission(faults: list[dict[str, Any]]) -> Mission:
    spec = yaml.safe_load((MISSIONS / "tiny.yaml").read_text())
    spec["swarm"]["formation"] = ["up", "down", "right"]
    spec["path"]["hover_points"][0]["hover_s"] = 15.0
    spec["faults"] = faults
    return parse_mission(yaml.safe_dump(spec), source="tiny up/down/right + faults")


def _fly_both(mission: Mission, tmp_path: Path) -> tuple[TrialResult, Path, Path]:
    sitl_log, hl_log = tmp_path / "sitl.mcap", tmp_path / "headless.mcap"

    async def main() -> TrialResult:
        async with Trial(mission, policy="expert", speed=math.inf, seed=0, base_port=0, log_path=sitl_log) as trial:
            return await trial.run()

    result = asyncio.run(main())
    log = FlightLog.create(hl_log, mission=mission, seed=0, speed=0.0, source="sim")
    try:
        assert run_headless(mission, follower_policy="expert", seed=0, log=log).completed
    finally:
        log.close()
    return result, sitl_log, hl_log


def _events(path: Path, kind: str) -> list[tuple[float, int | None, str]]:
    ev = read_log(path).topic("/events")
    return [(int(t) / 1e9, m["vehicle"], m["message"]) for t, m in zip(ev.t_ns, ev.messages, strict=True)
            if m["kind"] == kind]


def _non_faulted_min_separation(path: Path, faulted: int) -> float:
    score = score_log(path)
    return min(float(row["min_separation_m"]) for row in score["per_vehicle"] if row["vehicle"] != faulted)


def test_a_follower_losing_gps_above_the_master_leaves_before_px4_lands_it(tmp_path: Path) -> None:
    mission = _mission([{"kind": "gps_loss", "vehicle": 1, "at_hover": 0}])
    result, sitl_log, hl_log = _fly_both(mission, tmp_path)
    assert result.completed, result.summary()
    assert [(f.k, f.kind) for f in result.failures] == [(1, "failsafe")]
    seqs = []
    for path in (sitl_log, hl_log):
        data = read_log(path)
        assert not data.truncated
        seq = fault_event_sequence(data)
        assert [(k, kind) for _, k, kind in seq] == [(1, "fault_start"), (1, "leave_formation"),
                                                     (1, "vehicle:failsafe"), (1, "failsafe"), (1, "touchdown")]
        t0, t_leave, t_fs = seq[0][0], seq[1][0], seq[2][0]
        assert 0.0 < t_leave - t0 <= 1 / GPS_FIX_HZ + 2 * CONTROL_S  # its next fix report
        assert t_fs - t0 == pytest.approx(6.0, abs=0.1)  # EKF2_NOAID_TOUT + COM_POS_FS_DELAY
        # When PX4 takes it, it is out of the master's column: its escape slot is 4.5 m to the left.
        m, f = data.vehicle(0, "truth"), data.vehicle(1, "truth")
        i = int(np.searchsorted(f.t_ns, t_fs * 1e9))
        gap = f.vectors("pos_ned_m")[i, :2] - m.vectors("pos_ned_m")[min(i, len(m.t_ns) - 1), :2]
        assert float(np.hypot(*gap)) > 3.0, (path.name, gap)  # twice the minimum separation
        # Nobody else came closer than the mission's minimum separation to any vehicle.
        assert _non_faulted_min_separation(path, 1) >= MIN_SEP_M
        assert score_log(path)["separation_violations"] == 0
        seqs.append([t - t0 for t, _, _ in seq[:4]])
    assert seqs[0] == pytest.approx(seqs[1], abs=1 / GPS_FIX_HZ + 2 * CONTROL_S), seqs


def test_the_others_keep_out_of_the_column_of_a_follower_landing_at_once(tmp_path: Path) -> None:
    """`up`'s battery drops under BAT_CRIT_THR: PX4 lands it at once, no time to leave. The master and
    `down` below it are pushed out of its column and keep their distance, in both stacks."""
    mission = _mission([{"kind": "battery_drop", "vehicle": 1, "at_hover": 0, "remaining": 0.05}])
    result, sitl_log, hl_log = _fly_both(mission, tmp_path)
    assert result.completed, result.summary()
    for path in (sitl_log, hl_log):
        pushed = {k for _, k, _ in _events(path, "keep_clear")}
        assert {0, 2} <= pushed, (path.name, pushed)
        msg = next(m for _, k, m in _events(path, "keep_clear") if k == 0)
        assert "vehicle 1" in msg and "the column below it (landing)" in msg
        assert _non_faulted_min_separation(path, 1) >= MIN_SEP_M, path.name
        assert score_log(path)["separation_violations"] == 0
        seq = fault_event_sequence(read_log(path))
        assert [(k, kind) for _, k, kind in seq] == [(1, "fault_start"), (1, "vehicle:failsafe"), (1, "failsafe"),
                                                     (1, "touchdown")]
