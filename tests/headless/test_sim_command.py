"""`fieldbci sim` end to end: the real console entry point in a subprocess, on tiny.yaml."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from fieldbci.cli import main
from fieldbci.telemetry import read_log

REPO = Path(__file__).resolve().parents[2]


def _sim(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "fieldbci", "sim", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def test_sim_prints_errors_and_separation_and_writes_the_log(tmp_path: Path) -> None:
    out = _sim(str(REPO / "missions" / "tiny.yaml"), "--seed", "2", "--log-dir", str(tmp_path), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    rows = [ln.split() for ln in lines if ln[:1] in "123" and len(ln.split()) == 5]
    assert [r[0] for r in rows] == ["1", "2", "3"]
    assert all(float(r[1]) < 0.5 for r in rows)  # per-follower mean cruise slot error, m
    sep = next(ln for ln in lines if ln.startswith("minimum separation"))
    assert float(sep.split()[2]) >= 1.5
    logs = list(tmp_path.glob("sim-tiny-expert-seed2-*.mcap"))
    assert len(logs) == 1 and f"log: {logs[0]}" in out.stdout
    data = read_log(logs[0])
    assert data.info["seed"] == "2" and data.info["source"] == "sim"
    assert out.stderr == ""


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["{tmp}/nope.yaml"], "no such file"),
        (["{tmp}/bad.yaml"], "swarm.followers"),
        (["{repo}/missions/tiny.yaml", "--log", "{tmp}"], "is a directory"),
        (["{repo}/missions/tiny.yaml", "--max-sim-s", "-1", "--no-log"], "--max-sim-s must be > 0"),
    ],
)
def test_sim_bad_input_is_a_clear_error(args: list[str], expected: str, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "bad.yaml").write_text("name: x\nswarm: {followers: 0}\n")
    argv = ["sim", *(a.format(tmp=tmp_path, repo=REPO) for a in args)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err
