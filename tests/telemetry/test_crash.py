"""A real process writing a flight log is killed with SIGKILL: the file still reads up to
its last complete chunk, says it is truncated, loses at most a few seconds of sim time, and
scores."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.stream_reader import StreamReader

from fieldbci.scoring.trial import score_data
from fieldbci.telemetry import read_log

REPO = Path(__file__).resolve().parents[2]
S = 1_000_000_000

# Flies the synthetic kinematic trial of spiral_5 paced at 2x real time and prints the sim
# time of the last tick it handed to the log.
WRITER = r"""
import sys, time
from types import SimpleNamespace
import numpy as np
from fieldbci.mission import load_mission
from fieldbci.telemetry import FlightLog
mission = load_mission(sys.argv[2])
n = mission.n_vehicles
log = FlightLog.create(sys.argv[1], mission=mission, seed=1, speed=2.0, source="test", policy_algo="expert")
log.mission(0, "cruise_start")
start = time.monotonic()
for i in range(10**6):
    t = i * 20_000_000
    s = min(9.0 * t / 1e9, mission.spiral.length_m)
    p = mission.spiral.position_ned(np.array([s]))[0]
    pos = np.tile(p, (n, 1)) + np.arange(n)[:, None] * [0.0, 3.0, 0.0]
    st = SimpleNamespace(pos_ned_m=pos, vel_ned_mps=np.zeros((n, 3)), rpy_rad=np.zeros((n, 3)),
                         rates_frd_radps=np.zeros((n, 3)), motor_cmd=np.zeros((n, 4)),
                         propulsion_power_w=np.full(n, 150.0), on_ground=np.zeros(n, bool))
    for k in range(n):
        log.truth(t, k, st)
    if i % 2 == 0:  # 25 Hz here: enough for the scorer
        for k in range(n):
            log.setpoint(t, k, [9.0, 0.0, 0.0])
    if i % 5 == 0:
        print(t, flush=True)
    time.sleep(max(0.0, start + t / 2e9 - time.monotonic()))
"""


def test_sigkilled_writer_leaves_a_readable_truncated_log(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path), str(REPO / "missions" / "spiral_5.yaml")],
        stdout=subprocess.PIPE, text=True, cwd=REPO,
    )
    last_t = 0
    deadline = time.monotonic() + 60
    try:
        assert proc.stdout is not None
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            last_t = int(line)
            if last_t >= 9 * S:  # 9 s of sim time, about 4.5 s of wall time
                break
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    assert last_t >= 9 * S, "writer did not reach 9 s of sim time"

    data = read_log(path)
    assert data.truncated
    assert not data.closed_cleanly
    assert data.truncation_reason
    assert data.chunks >= 2
    t_end = int(data.topic("/uav0/truth").t_ns.max())
    lost_s = (last_t - t_end) / S
    assert 0 <= lost_s <= 3.0, f"lost {lost_s:.2f} s of sim time"
    # All vehicles are there up to the cut (a chunk may close mid-tick: one sample apart).
    counts = [len(data.vehicle(k, "truth")) for k in range(data.n_vehicles)]
    assert max(counts) - min(counts) <= 1 and min(counts) >= 50 * 6

    # The mcap package's own sequential reader reads the same complete chunks, then fails
    # on the cut (it has no recovery): the same messages up to there.
    n_mcap = 0
    with pytest.raises(Exception):  # noqa: B017 - whichever error the cut record gives
        for rec in StreamReader(io.BytesIO(path.read_bytes()), validate_crcs=True).records:
            n_mcap += type(rec).__name__ == "Message"
    assert n_mcap == data.message_count

    scores, _ = score_data(data)
    assert scores["truncated"] is True and scores["completed"] is False
    assert scores["completion_time_s"] is None
    assert scores["duration_s"] == pytest.approx(t_end / S, abs=0.05)
    assert scores["complete"] is False and "truncated" in {r["kind"] for r in scores["incomplete_reasons"]}
    assert scores["normalized_reward"] is None  # a cut log has no mission figure...
    assert scores["flown"]["normalized_reward"] == 1.0  # ...only its flown part's: every vehicle commanded the same
    assert any("truncated" in w for w in scores["warnings"])
