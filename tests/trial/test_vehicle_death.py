"""`fieldbci fly` when its vehicles' process dies, and when it is told to stop.

Real processes on real UDP ports the OS had free. SIGKILL of the vehicles' child mid-cruise:
the trial says so within 1 s of wall time, exits non-zero within 10 s, leaves no process of
its session behind, no MAVSDK send-failure flood and no traceback; `score` on its log says
incomplete and why. SIGTERM lands the swarm and exits 143 (128 + 15). Bad flags: one message.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from port_helpers import free_base_port  # tests/port_helpers.py

from fieldbci.telemetry import read_log

ROOT = Path(__file__).resolve().parents[2]
FIELDBCI = [sys.executable, "-m", "fieldbci"]
N_VEHICLES = 4  # tiny.yaml


def session_processes(sid: int) -> list[tuple[int, str]]:
    """Every live process of session `sid` (the trial was started as its session leader)."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) ": state ppid pgrp session
        if int(fields[3]) == sid and fields[0] != "Z":
            found.append((int(d.name), cmd))
    return found


def session_after_exit(sid: int, timeout_s: float = 10.0) -> list[tuple[int, str]]:
    """The session's processes once each has had up to `timeout_s` to finish exiting
    (pidfd: readable when the process has terminated; no polling)."""
    deadline = time.monotonic() + timeout_s
    for pid, _ in session_processes(sid):
        try:
            fd = os.pidfd_open(pid)
        except ProcessLookupError:
            continue
        try:
            select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
        finally:
            os.close(fd)
    return session_processes(sid)


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


def children(pid: int) -> list[int]:
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(OSError):
            out += [int(x) for x in (task / "children").read_text().split()]
    return out


class Fly:
    """`fieldbci fly` in its own session; stderr lines timestamped as they arrive."""

    def __init__(self, tmp_path: Path, *extra: str) -> None:
        self.log = tmp_path / "trial.mcap"
        self.proc = subprocess.Popen(
            [*FIELDBCI, "fly", "missions/tiny.yaml", "--speed", "5", "--vehicles", "process",
             "--log", str(self.log), "--base-port", str(free_base_port(N_VEHICLES)), *extra],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        )
        self.lines: list[tuple[float, str]] = []
        self._changed = threading.Condition()
        self._eof = False  # stderr closed: no more lines will come
        self.out = ""
        threading.Thread(target=self._read_err, daemon=True).start()
        threading.Thread(target=self._read_out, daemon=True).start()

    def _read_err(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            with self._changed:
                self.lines.append((time.monotonic(), line))
                self._changed.notify_all()
        with self._changed:
            self._eof = True
            self._changed.notify_all()

    def _read_out(self) -> None:
        assert self.proc.stdout is not None
        self.out = self.proc.stdout.read()

    def wait_line(self, predicate: Callable[[str], bool], timeout_s: float) -> float:
        """Wall time (monotonic) the first stderr line matching `predicate` arrived."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while True:
                for t, line in self.lines:
                    if predicate(line):
                        return t
                left = deadline - time.monotonic()
                if left <= 0 or self._eof:
                    raise AssertionError("no such line on stderr:\n" + self.stderr)
                self._changed.wait(left)

    @property
    def stderr(self) -> str:
        return "".join(line for _, line in self.lines)

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(30)


@pytest.fixture
def fly_factory(tmp_path: Path) -> Iterator[Callable[..., Fly]]:
    started: list[Fly] = []

    def make(*extra: str) -> Fly:
        f = Fly(tmp_path, *extra)
        started.append(f)
        return f

    yield make
    for f in started:
        f.close()


def test_sigkill_of_the_vehicles_process_is_reported_and_scored_incomplete(fly_factory: Callable[..., Fly]) -> None:
    fly = fly_factory()
    fly.wait_line(lambda line: line.startswith("cruise"), 180.0)
    (child,) = children(fly.proc.pid)
    assert "fieldbci.trial.vehicle_process" in Path(f"/proc/{child}/cmdline").read_bytes().decode(errors="replace")
    os.kill(child, signal.SIGKILL)
    t_kill = time.monotonic()
    t_said = fly.wait_line(lambda line: "vehicle process died: signal 9" in line, 10.0)
    rc = fly.proc.wait(10.0)  # raises TimeoutExpired past the 10 s bound
    t_exit = time.monotonic()
    report_s, exit_s = t_said - t_kill, t_exit - t_kill
    print(f"\nSIGKILL of the vehicles' process: reported after {report_s * 1e3:.0f} ms, "
          f"trial exited {rc} after {exit_s:.2f} s")
    assert report_s < 1.0, fly.stderr
    assert exit_s < 10.0 and rc == 1, (rc, fly.stderr)
    # Nothing of the trial's session is left: neither the trial nor any child of it.
    assert session_after_exit(fly.proc.pid, 0.0) == []
    err = fly.stderr
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    # MAVSDK's "Sending message failed" (one per refused datagram) at most once plus a count.
    assert sum("Sending message failed" in line for line in err.splitlines()) <= 2, err
    assert "controller_failed" not in fly.out + err  # not a controller's fault: named for what it was
    assert "vehicle 0: vehicle_lost: vehicle process died: signal 9 (SIGKILL)" in fly.out

    data = read_log(fly.log)
    assert not data.truncated and data.closed_cleanly  # the trial closed its log
    events = data.topic("/events").messages
    assert any(e["kind"] == "vehicle_process_died" and "signal 9" in e["message"] for e in events)
    assert events[-1]["kind"] == "trial_end" and events[-1]["message"].startswith("vehicle process died: signal 9")

    r = subprocess.run([*FIELDBCI, "score", str(fly.log), "--json"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["complete"] is False
    kinds = [x["kind"] for x in s["incomplete_reasons"]]
    assert kinds[0] == "vehicle_process_died" and "mission_not_finished" in kinds, kinds
    assert s["incomplete_reasons"][0]["message"] == "vehicle process died: signal 9 (SIGKILL)"
    assert s["normalized_reward"] is None and s["mean_position_error_m"] is None
    assert all(row["failed"] for row in s["per_vehicle"])
    r = subprocess.run([*FIELDBCI, "score", str(fly.log)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert "complete: false" in r.stdout and "vehicle process died: signal 9" in r.stdout


def test_sigterm_lands_and_exits_143(fly_factory: Callable[..., Fly]) -> None:
    fly = fly_factory()
    fly.wait_line(lambda line: line.startswith("cruise"), 180.0)
    os.kill(fly.proc.pid, signal.SIGTERM)  # as `kill PID` or a service manager sends it
    t_term = time.monotonic()
    fly.wait_line(lambda line: "interrupted (SIGTERM): landing the swarm" in line, 10.0)
    rc = fly.proc.wait(120.0)
    print(f"\nSIGTERM: exit {rc} after {time.monotonic() - t_term:.1f} s (landing included)")
    assert rc == 143, fly.stderr
    assert session_after_exit(fly.proc.pid, 0.0) == []
    assert "Traceback" not in fly.stderr and "BrokenPipeError" not in fly.stderr, fly.stderr
    assert "landed: [0, 1, 2, 3]" in fly.out, fly.out
    data = read_log(fly.log)
    assert data.closed_cleanly
    (abort,) = [e for e in data.topic("/events").messages if e["kind"] == "abort"]
    assert abort["message"] == "interrupted (SIGTERM)"


def test_sigkill_of_the_trial_leaves_a_quiet_child_that_stops(fly_factory: Callable[..., Fly]) -> None:
    """The trial killed outright: its vehicles' child finds its pipes broken and stops, with
    no BrokenPipeError traceback (it shares the trial's stderr: its end closes that stream)."""
    fly = fly_factory()
    fly.wait_line(lambda line: line.startswith("cruise"), 180.0)
    (child,) = children(fly.proc.pid)
    fly.proc.kill()
    fly.proc.wait(10.0)
    t_kill = time.monotonic()
    with fly._changed:  # noqa: SLF001 - the reader's own condition: stderr's end = the child's exit
        assert fly._changed.wait_for(lambda: fly._eof, 20.0), "the vehicles' process outlived its trial"
    print(f"\nSIGKILL of the trial: its vehicles' process gone after {time.monotonic() - t_kill:.2f} s")
    # Gone, or a zombie waiting for whoever adopted it (a container's init may reap late).
    assert session_after_exit(fly.proc.pid) == [] and not alive(child)
    assert "Traceback" not in fly.stderr and "BrokenPipe" not in fly.stderr, fly.stderr
    data = read_log(fly.log)
    assert data.truncated and len(data.vehicle(0, "truth")) > 0


@pytest.mark.parametrize("command", ["fly", "sitl"])
def test_speed_and_base_port_mean_the_same_everywhere(command: str) -> None:
    cases = {
        ("--speed", "50"): "error: --speed: must be within 0.1..20 x real time, got 50",
        ("--speed", "0.05"): "error: --speed: must be within 0.1..20 x real time, got 0.05",
        ("--base-port", "80"): "error: --base-port: base port 80 is below 1024 (ports below 1024 need root)",
        ("--base-port", "70000"): "error: --base-port: base port 70000 is not a port",
    }
    for args, needle in cases.items():
        r = subprocess.run([*FIELDBCI, command, "missions/tiny.yaml", *args], cwd=ROOT, capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        assert needle in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
        assert "leaves no room" not in r.stderr
