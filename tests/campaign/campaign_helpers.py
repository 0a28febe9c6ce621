"""Shared bits of the campaign tests: campaign files on tiny.yaml and the CLI in a subprocess."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path
from typing import Any

from mission_helpers import SHORT_TINY  # tests/mission_helpers.py

REPO = Path(__file__).resolve().parents[2]
TINY = REPO / "missions" / "tiny.yaml"
# Columns that say how and where a run was executed, not what it flew.
EXECUTION_COLUMNS = {"wall_s", "cpu_s", "host", "executor", "finished_at", "log_path"}


def write(path: Path, text: str) -> Path:
    """The campaign `text` at `path`, with TINY and REPO replaced by their paths and SHORT by
    that of SHORT_TINY, written beside it."""
    if "SHORT" in text:
        short = path.with_name("tiny-short.yaml")
        short.write_text(SHORT_TINY)
        text = text.replace("SHORT", str(short))
    path.write_text(text.replace("TINY", str(TINY)).replace("REPO", str(REPO)))
    return path


def cli(*args: str, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    # The timeout only stops a hung command: test_executors' three campaign runs took 245 s together
    # in the idle suite, and its Ray run alone ran past 240 s on a machine loaded beside the suite
    # (session 18).
    return subprocess.run([sys.executable, "-m", "fieldbci", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def nan_checkpoint(path: Path, n_followers: int) -> Path:
    """A real checkpoint (the shipped BCI actor's spec) whose weights are all NaN: it loads,
    and its first act() returns non-finite velocities, which the runner refuses (raises)."""
    import torch

    from fieldbci.learning.checkpoint import load_checkpoint, save_checkpoint

    header, actor = load_checkpoint(REPO / "missions" / "policies" / "bci_spiral5.pt")
    with torch.no_grad():
        for p in actor.parameters():
            p.fill_(float("nan"))
    return save_checkpoint(path, actor, {**header, "n_followers": n_followers})
