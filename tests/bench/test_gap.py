"""`fieldbci bench gap`: the expert flown headless and through SITL on tiny.yaml, one seed."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from fieldbci.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_bench_gap_flies_both_ways_and_reports_the_gap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_json = tmp_path / "gap.json"
    rc = main(["bench", "gap", "--mission", str(ROOT / "missions" / "tiny.yaml"), "--policy", "expert",
               "--seeds", "3", "--speed", "5", "--base-port", "0", "--out-dir", str(tmp_path / "logs"),
               "--json", str(out_json)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "normalized_reward" in printed and "(headless / SITL)" in printed
    fig = json.loads(out_json.read_text())
    assert fig["seeds"] == [3] and len(fig["per_seed"]) == 1
    run = fig["per_seed"][0]
    assert Path(run["headless_log"]).is_file() and Path(run["sitl_log"]).is_file()
    for side in ("headless", "sitl"):
        assert run[side]["normalized_reward"] > 0.9, run
        assert run[side]["mean_position_error_m"] < 0.5, run
    rew = fig["summary"]["normalized_reward"]
    want = abs(rew["sitl"]["mean"] - rew["headless"]["mean"]) / rew["headless"]["mean"]
    assert rew["relative_gap_of_means"] == pytest.approx(want)
    assert rew["relative_gap_of_means"] < 0.1


@pytest.mark.parametrize(("argv", "needle"), [
    (["--seeds", "one"], "--seeds"),
    (["--seeds", ","], "--seeds"),
    (["--speed", "0"], "--speed"),
    (["--speed", "50"], "--speed: must be within 0.1..20 x real time, got 50 (or max)"),
    (["--policy", "/nonexistent.pt"], "nonexistent"),
])
def test_bench_gap_bad_arguments(argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["bench", "gap", "--mission", str(ROOT / "missions" / "tiny.yaml"), *argv])
    assert rc == 2
    assert needle in capsys.readouterr().err


def test_bench_gap_takes_speed_max_as_fly_does() -> None:
    from fieldbci.cli import build_parser

    args = build_parser().parse_args(["bench", "gap", "--speed", "max"])
    assert args.speed == math.inf
