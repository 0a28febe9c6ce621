from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from fieldbci.learning.checkpoint import load_checkpoint

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def _fieldbci(*args: str, timeout: int = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "fieldbci", *args], capture_output=True, text=True, timeout=timeout)


def test_train_bc_cli_writes_a_checkpoint(tmp_path: Path) -> None:
    out = tmp_path / "bc.pt"
    r = _fieldbci("train", str(MISSIONS / "tiny.yaml"), "--algo", "bc", "--steps", "1600", "--envs", "8",
                  "--horizon", "100", "--demo-episodes", "4", "--eval-every", "1",
                  "--config", '{"updates_per_iter": 40}', "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "reward" in r.stderr and "bc_loss" in r.stderr and "1600/1600" in r.stderr  # the progress bar
    assert "eval normalized reward" in r.stdout
    header, actor = load_checkpoint(out)
    assert header["algorithm"] == "bc" and header["mission_name"] == "tiny"
    assert header["config"]["total_env_steps"] == 1600 and header["config"]["env"]["n_envs"] == 8
    figs = header["figures"]
    assert len(figs["history"]) == 2 and len(figs["evals"]) == 3  # every iteration, plus the final
    assert figs["history"][-1]["bc_loss"] < figs["history"][0]["bc_loss"]
    assert 0.0 <= figs["final_eval"]["normalized_reward"] <= 1.0
    assert "--algo bc" in header["command"]


def test_train_bad_input_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "demos.npz"
    bad.write_text("not a zip")
    r = _fieldbci("train", str(MISSIONS / "tiny.yaml"), "--algo", "bc", "--demos", str(bad), "--out", str(tmp_path / "x.pt"))
    assert r.returncode == 2 and f"demonstrations file {bad}" in r.stderr and "Traceback" not in r.stderr
    r = _fieldbci("train", str(MISSIONS / "tiny.yaml"), "--algo", "bc", "--config", '{"nope": 1}', "--out", str(tmp_path / "x.pt"),
                  "--demo-episodes", "1", "--horizon", "10")
    assert r.returncode == 2 and "nope: unknown key" in r.stderr and "Traceback" not in r.stderr
    for flag, val in (("--far-start", "1.5"), ("--far-start-max-m", "-1"), ("--blackout-rate", "-0.5")):
        for cmd in ("train", "demos"):
            extra = ("--algo", "bc") if cmd == "train" else ()
            r = _fieldbci(cmd, str(MISSIONS / "tiny.yaml"), *extra, flag, val, "--out", str(tmp_path / "x.out"))
            assert r.returncode == 2 and f"{flag} must be" in r.stderr and "Traceback" not in r.stderr, (cmd, flag, r.stderr)
            assert not (tmp_path / "x.out").exists()
