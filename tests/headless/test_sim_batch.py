"""`fieldbci sim` / `fieldbci eval` over a directory or a family: real flights on JSBSim in a
process pool, one table row per flight, the mean with its 95 % CI, followers lost."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fieldbci.api import generate_missions
from fieldbci.cli import main
from fieldbci.scoring import score_log
from fieldbci.scoring.aggregate import t_quantile_975

REPO = Path(__file__).resolve().parents[2]
TINY_FAMILY = REPO / "tests" / "mission" / "data" / "tiny_family.yaml"


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "fieldbci", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_sim_over_a_directory_prints_a_row_per_mission_and_the_ci_row(tmp_path: Path) -> None:
    missions = generate_missions(TINY_FAMILY, 3, 17, out_dir=tmp_path / "m")
    out = _cli("sim", str(tmp_path / "m"), "--followers", "expert-telemetry", "--workers", "2",
               "--log-dir", str(tmp_path / "logs"), "--json", str(tmp_path / "t.json"), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    rows = [ln.split() for ln in lines if ln.startswith("tiny_fam-s17-")]
    assert [r[0] for r in rows] == [m.name for m in missions]
    assert [r[1] for r in rows] == ["0", "1", "2"]  # flight k uses seed + k
    assert all(r[-1] == "yes" for r in rows)
    mean = next(ln for ln in lines if ln.startswith("mean +- 95% CI"))
    assert mean.rstrip().endswith("3/3")
    assert "0 of 3 flights lost a follower" in out.stdout
    table = json.loads((tmp_path / "t.json").read_text())
    jr = table["rows"]
    assert [r["mission"] for r in jr] == [m.name for m in missions]
    for r in jr:
        assert r["completed"] and r["followers_lost"] == 0 and r["separation_violations"] == 0
        assert 0.2 < r["slot_error_mean_cruise_m"] < 1.2 and r["slot_error_max_m"] < 3.0
        assert r["normalized_reward"] > 0.7
        # The row is the log's score (what `fieldbci score` says of it).
        s = score_log(r["log"])
        assert s["normalized_reward"] == r["normalized_reward"]
        assert s["completion_time_s"] == r["completion_time_s"]
    rewards = np.array([r["normalized_reward"] for r in jr])
    ci = table["summary"]["normalized_reward"]
    assert ci["mean"] == pytest.approx(rewards.mean(), abs=1e-12)
    assert ci["ci95"] == pytest.approx(t_quantile_975(2) * rewards.std(ddof=1) / math.sqrt(3), rel=1e-9)
    assert f"{ci['mean']:.3f} +- {ci['ci95']:.3f}" in mean
    (run_dir,) = (tmp_path / "logs").iterdir()  # one timestamped directory per batch
    assert len(list(run_dir.glob("*.mcap"))) == 3 and f"logs: {run_dir}" in out.stdout


def test_sim_over_a_family_with_hover_followers_loses_every_follower(tmp_path: Path) -> None:
    # Cut at 45 s of sim time: lost in the cruise (from about 20 s), long before any landing.
    out = _cli("sim", str(TINY_FAMILY), "--n", "2", "--seed", "4", "--followers", "hover", "--no-log",
               "--max-sim-s", "45", "--json", str(tmp_path / "h.json"), cwd=tmp_path)
    table = json.loads((tmp_path / "h.json").read_text())
    assert out.returncode in (0, 1), out.stderr
    for r in table["rows"]:
        # The hover follower stays where the cruise began while the master flies away.
        assert r["followers_lost"] == r["followers"] and r["lost_followers"] == list(range(1, r["followers"] + 1))
        assert r["slot_error_max_m"] > 5.0
    assert "2 of 2 flights lost a follower" in out.stdout
    assert "family tiny_fam, seed 4:" in out.stdout
    assert all(r["log"] is None for r in table["rows"])  # --no-log: nothing kept


def test_eval_over_a_directory_flies_the_checkpoint_and_counts_an_unfinished_run_as_zero(tmp_path: Path) -> None:
    generate_missions(REPO / "missions" / "families" / "spiral_5.yaml", 1, 17, out_dir=tmp_path / "m")
    out = _cli("eval", str(tmp_path / "m"), "--policy", str(REPO / "missions" / "policies" / "bci_spiral5.pt"),
               "--max-sim-s", "40", "--log-dir", str(tmp_path / "logs"), "--json", str(tmp_path / "e.json"),
               cwd=tmp_path)
    assert out.returncode == 1, out.stderr  # stopped at 40 s of sim time: not completed
    table = json.loads((tmp_path / "e.json").read_text())
    (row,) = table["rows"]
    assert row["policy"] == "bci" and not row["completed"] and row["seed"] == 0
    assert table["summary"]["normalized_reward"]["mean"] == 0.0
    assert "incomplete flights count with reward 0" in out.stdout
    assert Path(row["log"]).exists()


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["sim", "{dir}", "--n", "3", "--no-log"], "--n is for a family"),
        (["sim", "{empty}", "--no-log"], "no mission files"),
        (["sim", "{dir}", "--log", "{tmp}/x.mcap"], "--log names one file"),
        (["sim", "{bad}", "--no-log"], "1 of 2 mission files are invalid; nothing flown"),
        (["sim", "{family}", "--n", "0", "--no-log"], "--n must be >= 1"),
        (["sim", "{family}", "--seed", "-1", "--no-log"], "--seed must be >= 0"),
        (["sim", "{family}", "--workers", "0", "--no-log"], "--workers must be >= 1"),
        (["sim", "{repo}/missions/tiny.yaml", "--n", "3", "--no-log"], "--n and --json are for a directory"),
        (["eval", "{family}", "--policy", "{repo}/missions/policies/bci_spiral5.pt"], "trained for 5 followers"),
        (["missions", "generate", "{family}", "--n", "2", "--out", "{repo}/missions/tiny.yaml"],
         "exists and is not a directory"),
    ],
)
def test_bad_batch_input_is_a_clear_error(argv: list[str], expected: str, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    generate_missions(TINY_FAMILY, 1, 0, out_dir=tmp_path / "d")
    (tmp_path / "e").mkdir()
    bad = tmp_path / "b"
    generate_missions(TINY_FAMILY, 1, 0, out_dir=bad)
    (bad / "zz.yaml").write_text("name: zz\nswarm: {followers: 0}\n")
    sub = {"{dir}": str(tmp_path / "d"), "{empty}": str(tmp_path / "e"), "{bad}": str(bad),
           "{family}": str(TINY_FAMILY), "{repo}": str(REPO), "{tmp}": str(tmp_path)}
    args = []
    for a in argv:
        for k, v in sub.items():
            a = a.replace(k, v)
        args.append(a)
    assert main(args) == 2
    err = capsys.readouterr().err
    assert expected in err, err


def _row(i: int, reward: float, completed: bool, master_cmd: float | None) -> dict[str, object]:
    return {"index": i, "mission": f"m{i}", "seed": i, "normalized_reward": reward,
            "normalized_reward_master_cmd": master_cmd, "slot_error_mean_cruise_m": 0.5 + i,
            "slot_error_max_m": 2.0, "followers_lost": i, "separation_violations": 0,
            "completion_time_s": 60.0 + 10 * i, "completed": completed}


def test_table_mean_counts_an_unfinished_flight_as_reward_zero_and_shows_the_master_cmd_reward() -> None:
    from fieldbci.commands.batch import format_table, summarize

    rows = [_row(0, 0.9, True, 0.7), _row(1, 0.8, True, 0.6), _row(2, 0.95, False, 0.9)]
    s = summarize(rows)
    assert s["normalized_reward"]["mean"] == pytest.approx((0.9 + 0.8 + 0.0) / 3)
    assert s["normalized_reward_master_cmd"]["mean"] == pytest.approx((0.7 + 0.6 + 0.0) / 3)
    assert s["completion_time_s"]["mean"] == pytest.approx(65.0) and s["completion_time_s"]["n"] == 2
    assert s["flights_losing_a_follower"] == 2 and s["followers_lost_total"] == 3 and s["completed"] == 2
    text = format_table(rows, s)
    assert "reward (master cmd)" in text.splitlines()[0]
    assert text.splitlines()[-1].rstrip().endswith("2/3")
    plain = [_row(0, 0.9, True, None)]
    assert "reward (master cmd)" not in format_table(plain, summarize(plain))
