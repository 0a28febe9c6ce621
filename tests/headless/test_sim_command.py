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
    assert out.stderr == ""
    # The log holds the whole trial: truth at 50 Hz, every link transmission, every phase.
    data = read_log(logs[0])
    assert data.info["seed"] == "2" and data.info["source"] == "sim"
    sim_s = float(next(ln for ln in lines if ln.startswith("completion")).split("sim ")[1].split()[0])
    assert len(data.vehicle(2, "truth")) == pytest.approx(sim_s * 50, abs=3)
    phases = [m["phase"] for m in data.topic("/mission").messages]
    assert phases == ["takeoff", "assemble", "cruise_start", "hover_start", "hover_settled", "hover_end",
                      "hover_start", "hover_settled", "hover_end", "cruise_end", "land", "landed"]
    link = next(ln for ln in lines if ln.startswith("link:")).split()
    radio = data.topic("/radio").messages
    assert len(radio) == int(link[1])
    assert 100.0 * sum(m["delivered"] for m in radio) / len(radio) == pytest.approx(float(link[3].rstrip("%")), abs=0.06)
    assert len(data.vehicle(0, "policy")) == len(data.vehicle(3, "policy")) > 100
    assert len(data.vehicle(1, "setpoint")) > len(data.vehicle(1, "policy"))  # assembly and landing too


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
