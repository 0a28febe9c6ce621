"""`fieldbci fly` as a real subprocess: SIGINT mid-cruise lands the swarm, closes the log
complete and exits 130, leaving no process and no bound port behind. Bad input: exit 2."""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from fieldbci.telemetry import read_log

ROOT = Path(__file__).resolve().parents[2]
FIELDBCI = [sys.executable, "-m", "fieldbci"]


def _processes_mentioning(text: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmd:
            pids.append(int(d.name))
    return pids


def _wait_gone(text: str, timeout_s: float) -> list[int]:
    """Wait (bounded) until no process mentions `text`; the pids still there at the deadline."""
    deadline = time.monotonic() + timeout_s
    for pid in _processes_mentioning(text):
        try:
            fd = os.pidfd_open(pid)
        except ProcessLookupError:
            continue
        try:
            select.select([fd], [], [], max(deadline - time.monotonic(), 0.0))  # readable once it exited
        finally:
            os.close(fd)
    return _processes_mentioning(text)


def test_sigint_mid_trial_lands_and_closes_the_log(tmp_path: Path, base_port: int) -> None:
    log_path = tmp_path / "interrupted.mcap"
    proc = subprocess.Popen(
        [*FIELDBCI, "fly", "missions/tiny.yaml", "--speed", "5", "--log", str(log_path),
         "--base-port", str(base_port)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,  # its own process group, as a shell job has
    )
    lines: list[str] = []
    cruising = threading.Event()

    def read_stderr() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            # The second cruise progress line (a wall second after the first): well inside the spiral.
            if sum(ln.startswith("cruise") for ln in lines) >= 2:
                cruising.set()

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    try:
        assert cruising.wait(90.0), "no cruise progress lines:\n" + "".join(lines)
        # Ctrl-C at a terminal: SIGINT to the whole group (the trial and its vehicles' process).
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=120)  # stderr belongs to the reader thread; stdout is short
        assert proc.stdout is not None
        out = proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(5.0)
    assert proc.returncode == 130, (proc.returncode, out, "".join(lines))
    assert "landing the swarm" in "".join(lines)

    data = read_log(log_path)
    assert not data.truncated
    assert data.info.get("source") == "fly"
    phases = [m["phase"] for m in data.topic("/mission").messages]
    assert "cruise_start" in phases and "cruise_end" not in phases  # interrupted mid-mission
    assert phases[-2:] == ["land", "landed"]
    kinds = [m["kind"] for m in data.topic("/events").messages]
    assert "abort" in kinds
    for k in range(4):
        assert data.vehicle(k, "truth").messages[-1]["on_ground"], f"uav{k} still flying"
    assert "log:" in out

    # Nothing left behind: no process of this trial (the fly process nor its vehicles'
    # child, both started with this base port), every vehicle port free again.
    assert _processes_mentioning(f"--base-port {base_port}") == []
    for port in [base_port + 40 + k for k in range(4)] + [base_port + k for k in range(4)]:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", port))


def test_sigkilled_trial_leaves_no_vehicle_process(tmp_path: Path, base_port: int) -> None:
    """Even a trial killed outright (no landing possible) takes its vehicles' process with it:
    the child stops when its stdin closes. The log is readable up to the cut."""
    log_path = tmp_path / "killed.mcap"
    port = base_port
    proc = subprocess.Popen(
        [*FIELDBCI, "fly", "missions/tiny.yaml", "--speed", "5", "--log", str(log_path), "--base-port", str(port)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    try:
        assert proc.stderr is not None
        for line in proc.stderr:
            if line.startswith("assemble"):
                break
        else:
            raise AssertionError("the trial never reached the assembly")
        assert len(_processes_mentioning(f"--base-port {port}")) == 2  # the trial and its vehicles
        proc.kill()
        proc.wait(10)
        assert _wait_gone(f"--base-port {port}", 20.0) == []
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    data = read_log(log_path)
    assert data.truncated
    assert len(data.vehicle(0, "truth")) > 0


def test_fly_bad_input_is_a_clear_error(tmp_path: Path, base_port: int) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nswarm: {followers: 0}\n")
    r = subprocess.run([*FIELDBCI, "fly", str(bad)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "swarm.followers" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([*FIELDBCI, "fly", "missions/tiny.yaml", "--speed", "500"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "speed" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([*FIELDBCI, "fly", "missions/tiny.yaml", "--policy", str(tmp_path / "none.pt")],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "none.pt" in r.stderr and "Traceback" not in r.stderr
    # A port already taken (another trial, another GCS): named, exit 2, no traceback.
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", base_port + 1))
        r = subprocess.run([*FIELDBCI, "fly", "missions/tiny.yaml", "--base-port", str(base_port),
                            "--log", str(tmp_path / "taken.mcap")], cwd=ROOT, capture_output=True, text=True,
                           timeout=120)
    assert r.returncode == 2, r.stderr
    assert f"127.0.0.1:{base_port + 1}" in r.stderr and "Traceback" not in r.stderr
