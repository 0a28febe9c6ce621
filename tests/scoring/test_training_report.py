"""`fieldbci report training CKPT...`: curves from the checkpoint headers, figures written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from fieldbci.cli import main
from fieldbci.scoring.training import read_curve

POLICIES = Path(__file__).resolve().parents[2] / "missions" / "policies"


def test_training_report_reads_every_shipped_header_and_writes_png_and_svg(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ckpts = [POLICIES / f"{a}_spiral{n}.pt" for n in (5, 8) for a in ("bci", "magail", "ilpo", "bc")]
    assert main(["report", "training", *map(str, ckpts), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for ck in ckpts:
        header = json.loads(torch.load(ck, weights_only=True)["header_json"])
        final = header["figures"]["final_eval"]["normalized_reward"]
        assert f"({ck.stem}): {header['n_followers']} followers" in out and f"final reward {final:.4f}" in out
        curve = read_curve(ck)
        assert curve.eval_steps == [e["env_steps"] for e in header["figures"]["evals"]]
        # Only the adversarial algorithms have a discriminator.
        assert bool(curve.disc_accuracy) == (header["algorithm"] in ("bci", "magail"))
        assert all(0.0 <= a <= 1.0 for a in curve.disc_accuracy)
    for ext in ("png", "svg"):
        assert (tmp_path / f"training.{ext}").stat().st_size > 10_000


def test_training_report_bad_checkpoint_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"nope")
    assert main(["report", "training", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "checkpoint" in err and "bad.pt" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()
