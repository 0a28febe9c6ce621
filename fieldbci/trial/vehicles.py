"""The shim vehicles of a trial: `fieldbci.shim.SitlServer`, in a child process or a thread.

Either way the server's per-step hook feeds the trial's `TruthRecorder` (which logs
/uav{k}/truth into the trial's MCAP file) and its events reach the trial's /events.
- `SitlVehiclesProcess` (default): the server in `python -m fieldbci.trial.vehicle_process`,
  states streamed back over a pipe; the physics gets its own core and interpreter lock.
  The child stops when its stdin closes, so it cannot outlive the trial. Its stdout is the
  trial's sentinel: end of that stream while the trial still runs means the child died
  (killed, crashed), and `on_exit` reports it at once with the exit status.
- `SitlVehicles`: the server on a thread of this process (simplest; shares one lock).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from typing import Any, Protocol

from fieldbci.errors import FieldbciError
from fieldbci.mission.loader import Mission
from fieldbci.trial.vehicle_process import read_frame, unpack_state, write_frame

log = logging.getLogger(__name__)

JOIN_TIMEOUT_S = 10.0
READY_TIMEOUT_S = 60.0  # importing JSBSim and building the swarm in a fresh interpreter


class Vehicles(Protocol):
    def urls(self) -> list[str]: ...
    def start(self) -> None: ...
    def stop(self) -> None: ...
    def silence(self, k: int) -> None: ...
    def set_gcs_port(self, k: int, port: int) -> None: ...
    def fault(self, index: int, start: bool) -> None: ...
    def grant(self, t_ns: int, setpoints: list[int]) -> None: ...
    @property
    def cpu_s(self) -> float: ...
    @property
    def physics_cpu_s(self) -> float: ...
    @property
    def clock_slips(self) -> int: ...
    @property
    def late_setpoints(self) -> int: ...


class SitlVehicles:
    """Start/stop the mission's vehicles; `silence(k)` makes vehicle k stop answering."""

    def __init__(self, mission: Mission, *, speed: float, base_port: int, bind: str, seed: int,
                 on_step: Callable[[Any], None], on_event: Callable[[int, str, str], None],
                 lockstep: bool = False) -> None:
        from fieldbci.shim import SitlServer

        self.server = SitlServer(mission, speed=speed, base_port=base_port, bind=bind, seed=seed,
                                 on_step=on_step, on_event=on_event, lockstep=lockstep)
        self._started = False
        self._stopped = False

    def urls(self) -> list[str]:
        return list(self.server.urls())

    def start(self) -> None:
        self.server.start_in_thread()
        self._started = True

    def stop(self) -> None:
        """Stop the loop and wait for its thread (idempotent)."""
        if self._started and not self._stopped:
            self._stopped = True
            self.server.stop()
            self.server.join(JOIN_TIMEOUT_S)

    @property
    def cpu_s(self) -> float:
        """CPU time of the vehicles' thread (physics, MAVLink), known once stopped."""
        return float(self.server.stats.cpu_s)

    @property
    def physics_cpu_s(self) -> float:
        """The part of `cpu_s` inside the swarm's step (JSBSim and its flight controller)."""
        return float(self.server.stats.physics_s)

    @property
    def clock_slips(self) -> int:
        return int(self.server.stats.clock_slips)

    @property
    def late_setpoints(self) -> int:
        return int(self.server.stats.late_setpoints)

    def silence(self, k: int) -> None:
        self.server.silence(k)

    def set_gcs_port(self, k: int, port: int) -> None:
        self.server.set_gcs_port(k, port)

    def fault(self, index: int, start: bool) -> None:
        """Mission fault `index` starts (or ends) before the world's next chunk."""
        self.server.fault(index, start)

    def grant(self, t_ns: int, setpoints: list[int]) -> None:
        """Lockstep: the world may run to sim time `t_ns` once the setpoints announced arrived."""
        self.server.grant(t_ns, setpoints)


def describe_exit(returncode: int | None) -> str:
    """A child's exit as a user reads it: "signal 9 (SIGKILL)", "exit status 1"."""
    if returncode is None:
        return "still running"
    if returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            return f"signal {-returncode}"
        return f"signal {-returncode} ({name})"
    return f"exit status {returncode}"


class SitlVehiclesProcess:
    """The same as `SitlVehicles`, with the server in a child process (see module docstring).

    `on_exit(returncode)` runs on the reader thread when the child ends without having been
    asked to stop (Popen's returncode: negative = killed by that signal)."""

    def __init__(self, mission: Mission, *, speed: float, base_port: int, bind: str, seed: int,
                 on_step: Callable[[Any], None], on_event: Callable[[int, str, str], None],
                 on_exit: Callable[[int], None] | None = None, lockstep: bool = False) -> None:
        self.mission = mission
        self.on_exit = on_exit
        self.args = ["--speed", repr(float(speed)), "--base-port", str(base_port), "--bind", bind,
                     "--seed", str(seed), *(["--lockstep"] if lockstep else [])]
        self.on_step = on_step
        self.on_event = on_event
        self.proc: subprocess.Popen[bytes] | None = None
        self._reader: threading.Thread | None = None
        self._ready = threading.Event()
        self._urls: list[str] = []
        self._summary: dict[str, Any] = {}
        self._error = ""
        self._lock = threading.Lock()
        self._stopped = False
        self.returncode: int | None = None  # set once the child has exited
        self.died = False  # it exited without being asked to (killed, crashed)

    def urls(self) -> list[str]:
        return list(self._urls)

    def start(self) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "fieldbci.trial.vehicle_process", *self.args],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env,
        )
        assert self.proc.stdin is not None
        write_frame(self.proc.stdin, b"M", self.mission.yaml_text.encode(), self._lock)
        self._reader = threading.Thread(target=self._read, name="fieldbci-vehicles-reader", daemon=True)
        self._reader.start()
        if not self._ready.wait(READY_TIMEOUT_S) or not self._urls:
            self.stop()
            raise FieldbciError(f"vehicles: the shim process did not start: {self._error or 'no answer'}")

    def _read(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        stream = self.proc.stdout
        while True:
            frame = read_frame(stream)
            if frame is None:
                break
            kind, payload = frame
            try:
                if kind == b"S":
                    self.on_step(unpack_state(payload))
                elif kind == b"E":
                    ev = json.loads(payload)
                    self.on_event(int(ev["k"]), str(ev["kind"]), str(ev["message"]))
                elif kind == b"R":
                    self._urls = list(json.loads(payload)["urls"])
                    self._ready.set()
                elif kind == b"X":
                    info = json.loads(payload)
                    self._error = str(info.get("error", ""))
                    self._summary = info
            except Exception:  # a hook failing must not stop the stream of states
                log.exception("vehicles: handling a %r frame", kind)
        # End of the stream: the child closed its stdout, which it only does by exiting.
        try:
            self.returncode = self.proc.wait(JOIN_TIMEOUT_S)
        except subprocess.TimeoutExpired:  # stdout closed but alive: not ours to judge further
            self.returncode = None
        self.died = self.returncode is not None and not self._stopped
        self._ready.set()
        if self.died and self.on_exit is not None and self.returncode is not None:
            self.on_exit(self.returncode)

    def _command(self, cmd: dict[str, Any]) -> None:
        if self.proc is None or self.proc.stdin is None or self.proc.stdin.closed:
            return
        try:
            with self._lock:
                self.proc.stdin.write((json.dumps(cmd) + "\n").encode())
                self.proc.stdin.flush()
        except (BrokenPipeError, ValueError, OSError):
            pass

    def stop(self) -> None:
        """Stop the vehicles, wait for the child and its last frames (idempotent)."""
        if self.proc is None or self._stopped:
            return
        if self.proc.poll() is not None:  # already dead: nothing to ask, only reap
            self.returncode = self.proc.returncode
            with contextlib.suppress(OSError):
                assert self.proc.stdin is not None
                self.proc.stdin.close()  # a broken pipe: closing it must not raise either
            if self._reader is not None:
                self._reader.join(5.0)
            self._stopped = True
            return
        self._stopped = True
        self._command({"cmd": "stop"})
        try:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(JOIN_TIMEOUT_S + 5.0)
        except subprocess.TimeoutExpired:
            log.warning("vehicles: the shim process did not stop; killing it")
            self.proc.kill()
            self.proc.wait()
        if self._reader is not None:
            self._reader.join(5.0)

    def silence(self, k: int) -> None:
        self._command({"cmd": "silence", "k": int(k)})

    def set_gcs_port(self, k: int, port: int) -> None:
        self._command({"cmd": "gcs_port", "k": int(k), "port": int(port)})

    def fault(self, index: int, start: bool) -> None:
        self._command({"cmd": "fault", "index": int(index), "start": bool(start)})

    def grant(self, t_ns: int, setpoints: list[int]) -> None:
        """Lockstep: the world may run to sim time `t_ns` (one line on the child's stdin)."""
        self._command({"cmd": "grant", "t_ns": int(t_ns), "setpoints": setpoints})

    @property
    def cpu_s(self) -> float:
        return float(self._summary.get("cpu_s", 0.0))

    @property
    def physics_cpu_s(self) -> float:
        return float(self._summary.get("physics_s", 0.0))

    @property
    def clock_slips(self) -> int:
        return int(self._summary.get("clock_slips", 0))

    @property
    def late_setpoints(self) -> int:
        return int(self._summary.get("late_setpoints", 0))
