"""`fieldbci score` and `fieldbci log info`: output, plots, and every kind of bad input."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from mcap.writer import Writer

from fieldbci.cli import main

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def hand(tmp_path_factory: pytest.TempPathFactory, hand_log_writer: Callable[..., Path]) -> Path:
    return hand_log_writer(tmp_path_factory.mktemp("cli") / "hand.mcap")


def test_score_json_keys(hand: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["score", str(hand), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("normalized_reward", "normalized_reward_master_cmd", "mean_position_error_m", "mean_position_error_cruise_m", "completion_time_s",
                "min_separation_m", "separation_violations", "link_delivery_ratio", "link_delay_s", "per_vehicle"):
        assert key in out
    assert set(out["energy_j"]) == {"computation", "communication", "comp_comm", "propulsion", "total"}
    e = out["energy_j"]
    assert e["comp_comm"] == pytest.approx(e["computation"] + e["communication"], rel=1e-9)
    assert e["total"] == pytest.approx(e["comp_comm"] + e["propulsion"], rel=1e-9)
    # The hand log's master holds its heading: the rigid-slot rule and the paper's agree.
    assert out["normalized_reward_master_cmd"] == out["normalized_reward"]
    assert all("normalized_reward_master_cmd" in row for row in out["per_vehicle"][1:])
    assert out["completion_time_s"] == 7.5 and len(out["per_vehicle"]) == 4


def test_score_several_logs_table_and_plots(hand: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plots = tmp_path / "plots"
    assert main(["score", str(hand), str(hand), "--json", "--plots", str(plots)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_runs"] == 2 and len(out["runs"]) == 2
    (group,) = out["groups"]
    assert (group["policy_algo"], group["n_followers"], group["n_runs"]) == ("hand", 3, 2)
    # Two identical runs: the mean is the run's value and the interval is zero wide.
    assert group["metrics"]["completion_time_s"] == {"mean": 7.5, "ci95": 0.0, "std": 0.0, "n": 2}
    pngs = sorted(p.relative_to(plots).as_posix() for p in plots.rglob("*.png"))
    assert "metrics_by_algorithm.png" in pngs
    assert len([p for p in pngs if p.endswith("position_error.png")]) == 2
    for p in plots.rglob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000
    assert main(["score", str(hand), str(hand)]) == 0
    text = capsys.readouterr().out
    assert "mean with 95% CI" in text and "normalized reward" in text


def test_log_info(hand: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["log", "info", str(hand)]) == 0
    out = capsys.readouterr().out
    assert "complete" in out and "/uav3/truth" in out and "policy_algo: hand" in out
    assert main(["log", "info", "--json", str(hand)]) == 0
    info = json.loads(capsys.readouterr().out)
    truth = next(t for t in info["topics"] if t["topic"] == "/uav1/truth")
    assert truth["messages"] == 11 and truth["end_s"] == 10.0
    assert info["truncated"] is False and info["duration_s"] == 10.0


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _no_metadata(path: Path) -> Path:
    buf = io.BytesIO()
    w = Writer(buf)
    w.start()
    sid = w.register_schema("x", "jsonschema", b"{}")
    cid = w.register_channel("/uav0/truth", "json", sid)
    w.add_message(cid, 0, b"{}", 0)
    w.finish()
    path.write_bytes(buf.getvalue())
    return path


def _metadata_without_mission(path: Path) -> Path:
    buf = io.BytesIO()
    w = Writer(buf)
    w.start()
    w.add_metadata("fieldbci", {"seed": "1"})
    w.finish()
    path.write_bytes(buf.getvalue())
    return path


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda d: _write(d / "notes.mcap", b"hello, not a log\n"), "not an MCAP file"),
        (lambda d: _write(d / "empty.mcap", b""), "empty file"),
        (lambda d: d, "is a directory"),
        (lambda d: d / "nope.mcap", "no such file"),
        (lambda d: _no_metadata(d / "nometa.mcap"), "no 'fieldbci' metadata"),
        (lambda d: _metadata_without_mission(d / "nomission.mcap"), "no mission in the log's metadata"),
    ],
)
def test_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str], make: Callable[[Path], Path], needle: str) -> None:
    path = make(tmp_path)
    for argv in (["score", str(path)], ["score", "--json", str(path)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert needle in err and str(path) in err and "Traceback" not in err


def test_vehicle_missing(tmp_path: Path, capsys: pytest.CaptureFixture[str], hand_log_writer: Callable[..., Path]) -> None:
    path = hand_log_writer(tmp_path / "missing.mcap", skip_truth_of=2)
    assert main(["score", str(path)]) == 2
    err = capsys.readouterr().err
    assert "uav2 missing" in err and str(path) in err
    # `log info` still describes it: it is a valid log, just not a scorable one.
    assert main(["log", "info", str(path)]) == 0


def test_cut_before_first_chunk(tmp_path: Path, hand: Path, capsys: pytest.CaptureFixture[str]) -> None:
    raw = hand.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[:4])  # inside the magic
    assert main(["score", str(cut)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    # Walk the top-level records to the first chunk and cut the file in its middle: the
    # header and metadata survive, no message does.
    p = 8
    while raw[p] != 0x06:
        p += 9 + int.from_bytes(raw[p + 1 : p + 9], "little")
    chunk_len = int.from_bytes(raw[p + 1 : p + 9], "little")
    cut.write_bytes(raw[: p + chunk_len // 2])
    assert main(["log", "info", str(cut)]) == 0
    out = capsys.readouterr().out
    assert "TRUNCATED" in out and "seed: 7" in out
    assert main(["score", str(cut)]) == 2
    assert "no ground truth" in capsys.readouterr().err


def test_bad_input_real_process_no_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_text("not mcap")
    res = subprocess.run([sys.executable, "-m", "fieldbci", "score", str(bad)], capture_output=True, text=True,
                         cwd=REPO, timeout=120)
    assert res.returncode == 2
    assert "Traceback" not in res.stderr and f"{bad}: not an MCAP file" in res.stderr
