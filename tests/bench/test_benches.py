"""Every `fieldbci bench` section on a tiny budget: it runs, prints its figures, and they add up.

Speeds are not asserted (that is what the benches are for, on a quiet machine); what is
asserted is the shape of every figure and the arithmetic between them.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from fieldbci.cli import main
from fieldbci.shim.server import MAX_LAG_WALL_S

ROOT = Path(__file__).resolve().parents[2]
TINY = str(ROOT / "missions" / "tiny.yaml")


def _json_out(argv: list[str], capsys: pytest.CaptureFixture[str]) -> dict[str, Any]:
    assert main(argv) == 0
    out = capsys.readouterr().out
    return json.loads(out[out.index("{"):])


def test_dynamics_bench(capsys: pytest.CaptureFixture[str]) -> None:
    fig = _json_out(["bench", "dynamics", "--mission", TINY, "--sim-s", "1", "--sizes", "64",
                     "--surrogate-steps", "40", "--workers", "2", "--json"], capsys)
    js, par, (sur,) = fig["jsbsim"], fig["parallel"], fig["surrogate"]
    assert js["vehicles"] == 4 and js["sim_s"] == 1.0 and js["still_flying"] is True
    assert js["real_time_factor"] == pytest.approx(js["sim_s"] / js["wall_s"])
    assert js["step_us"] == pytest.approx(js["wall_s"] / 400 * 1e6)  # 400 steps of 2.5 ms
    assert 0 < js["jsbsim_run_cpu_us_per_step"] < js["step_cpu_us"]
    assert par["workers"] == 2 and par["sim_s"] == 1.0 and par["still_flying"] is True
    assert sur["vehicles"] == 64 and sur["steps"] == 40
    assert sur["vehicle_steps_per_s"] == pytest.approx(64 * 40 / sur["wall_s"])


def test_scoring_bench(capsys: pytest.CaptureFixture[str]) -> None:
    fig = _json_out(["bench", "scoring", "--minutes", "0.2", "--write-ticks", "100", "--mission", TINY,
                     "--json"], capsys)
    w, (s,) = fig["write"], fig["score"]
    assert w["messages_written"] > 400 and w["bytes"] > 10_000 and w["sim_s"] == pytest.approx(2.0)
    assert set(w["producer_us_per_message"]) == {"truth", "setpoint", "policy", "radio"}
    assert s["minutes"] == 0.2 and s["messages"] > 1000
    assert s["total_wall_s"] == pytest.approx(s["read_wall_s"] + s["score_wall_s"])
    assert s["cpu_s_per_minute"] == pytest.approx(s["total_cpu_s"] / 0.2)
    assert s["normalized_reward"] > 0.95  # the synthetic expert flies its slots


def test_learning_bench_env_gap_policy(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "learning.json"
    assert main(["bench", "learning", "--sections", "env,gap,policy", "--missions", TINY, "--env-batch", "8",
                 "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "env  tiny" in printed and "gap  point-mass vs JSBSim" in printed and "policy mlp" in printed
    fig = json.loads(out.read_text())
    (env,) = fig["env"]
    assert env["n_envs"] == 8 and env["n_followers"] == 3
    assert env["follower_steps_per_s"] == pytest.approx(env["env_steps_per_s"] * 8 * 3)
    gap = fig["gap"]
    assert gap["duration_s"] == 28.0 and 0.0 < gap["vel_rms_mps"] < 2.0 and gap["vel_max_mps"] >= gap["vel_rms_mps"]
    assert set(fig["policy"]) == {"mlp", "belief"}
    for r in fig["policy"].values():
        assert 0 < r["median_us"] <= r["p99_us"]


def test_learning_bench_compare(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "compare.json"
    assert main(["bench", "learning", "--sections", "compare", "--missions", TINY, "--algos", "bc", "--seeds", "0",
                 "--steps", "800", "--runs", "1", "--demo-episodes", "2", "--envs", "4", "--horizon", "100",
                 "--out-dir", str(tmp_path / "runs"), "--json", str(out)]) == 0
    assert re.search(r"^bc\s+3\s+1\s", capsys.readouterr().out, re.M)  # the table row: bc, 3 followers, 1 run
    cmp = json.loads(out.read_text())["compare"]
    assert cmp["algos"] == ["bc"] and cmp["steps"] == 800
    bc = cmp["tiny"]["bc"]
    assert bc["n_runs"] == 1
    assert 0.0 <= bc["metrics"]["normalized_reward"]["mean"] <= 1.0
    assert bc["metrics"]["completion_time_s"]["mean"] > 10.0
    assert bc["train_wall_s"]["mean"] > 0


def test_sitl_bench(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "sitl", "--mission", TINY, "--speeds", "5", "--window", "1", "--base-port", "0"]) == 0
    out = capsys.readouterr().out
    row = re.search(r"^\s+5\s+([\d.]+)\s+([\d.]+)%\s+([\d.]+)%\s+(-?[\d.]+)%\s+([\d.]+)\s+(\d+)\s+(kept|LOST)$",
                    out, re.M)
    assert row is not None, out
    ratio, cpu, physics, shim = (float(row.group(i)) for i in (1, 2, 3, 4))
    # Over a 1 s window the loop may run ahead by what it caught up after a slip (at most
    # MAX_LAG_WALL_S of sim at 5x), never more.
    assert 0.5 < ratio <= 5.0 * (1.0 + MAX_LAG_WALL_S / 1.0) + 0.1
    assert cpu == pytest.approx(physics + shim, abs=0.15)
    # Kept: not behind by more than 5 % (a window that caught up after a slip runs ahead, 5.44x
    # seen on a busy machine, and is kept: the bench's rule, `Result.keeps_clock`).
    assert (row.group(7) == "kept") == (ratio >= 0.95 * 5.0)
    assert "highest speed keeping the clock" in out


def test_trial_bench(capsys: pytest.CaptureFixture[str]) -> None:
    fig = _json_out(["bench", "trial", "--mission", TINY, "--speeds", "5", "--base-port", "0",
                     "--latency-steps", "50", "--json"], capsys)
    (run,) = fig["runs"]
    assert run["speed_asked"] == 5.0 and run["completed"] is True and run["failures"] == []
    assert run["speed_actual"] == pytest.approx(run["sim_s"] / run["wall_s"])
    assert run["keeps_clock"] == (abs(run["speed_actual"] / 5.0 - 1.0) <= 0.05)
    assert run["normalized_reward"] > 0.8 and isinstance(run["separation_violations"], int)
    assert fig["fastest_speed_keeping_clock"] == (5.0 if run["keeps_clock"] else None)
    # CPU seconds per sim second by part (the figure that compares runs on a busy machine).
    c = run["cpu_s_per_sim_s"]
    assert c["vehicles"] == pytest.approx(run["cpu_vehicles_thread_s"] / run["sim_s"])
    assert c["controllers"] == pytest.approx(run["cpu_controllers_process_s"] / run["sim_s"])
    assert 0.0 < c["vehicles_physics"] < c["vehicles"]
    assert c["vehicles_physics"] + c["vehicles_mavlink_and_loop"] == pytest.approx(c["vehicles"])
    assert 0.0 < c["controllers_event_loop"] < c["controllers"] and c["controllers_flight_log_writer"] > 0.0
