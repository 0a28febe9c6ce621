"""`fieldbci sitl` as a real subprocess: URLs printed, heartbeats on UDP, clean stop on SIGINT/SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from fieldbci.cli import main

REPO = Path(__file__).resolve().parents[2]


def _start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "fieldbci", "sitl", *args], cwd=REPO, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _read_banner(p: subprocess.Popen[str], n_vehicles: int) -> list[str]:
    assert p.stdout is not None
    lines = [p.stdout.readline() for _ in range(n_vehicles + 1)]
    assert lines[-1].startswith("serving"), lines
    return lines


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sitl_subprocess_serves_and_stops(sig: signal.Signals, base_port: int) -> None:
    port = base_port
    """Both signals end it cleanly; the SIGINT run also checks that taken ports fail cleanly."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port + 2}", source_system=250, dialect="common")
    p = _start("missions/tiny.yaml", "--speed", "5", "--base-port", str(port))
    try:
        lines = _read_banner(p, 4)
        assert [ln.split(": ", 1)[1].split()[0] for ln in lines[:4]] == [
            f"udpin://127.0.0.1:{port + k}" for k in range(4)]
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
        assert hb is not None and hb.get_srcSystem() == 3 and hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        if sig == signal.SIGINT:  # a second server on the same ports fails cleanly
            q = _start("missions/tiny.yaml", "--base-port", str(port))
            _, q_err = q.communicate(timeout=30)
            assert q.returncode == 2 and "cannot bind" in q_err and "Traceback" not in q_err
        # One more heartbeat (1 Hz of wall time): the world has run a while.
        assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None
        p.send_signal(sig)
        _, err = p.communicate(timeout=15)
    finally:
        if p.poll() is None:
            p.kill()
        conn.close()
    assert p.returncode == 0, err
    assert "stopped:" in err and "Traceback" not in err
    ratio = float(err.split("(")[1].split("x)")[0])
    assert 0.0 < ratio <= 5.1  # never faster than asked (CPU load from other processes makes it slower)


@pytest.mark.parametrize(("args", "needle"), [
    (["missions/nope.yaml"], "nope.yaml"),
    (["missions/tiny.yaml", "--speed", "50"], "--speed"),
    (["missions/tiny.yaml", "--base-port", "80"], "base port"),
])
def test_sitl_bad_input_is_a_clear_error(args: list[str], needle: str, capsys: pytest.CaptureFixture[str],
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REPO)
    assert main(["sitl", *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err, err
