"""The shim vehicles in a child process: `python -m fieldbci.trial.vehicle_process`.

Why a process: the vehicles' physics (JSBSim at 400 Hz per vehicle) and the controllers'
event loop then run on two cores instead of sharing one interpreter lock, so the trial
keeps the clock at higher speeds and the controllers' timing is not at the mercy of the
physics thread.

Protocol (no pickle; frames are `type:u8 length:u32 payload`):
- parent -> child, stdin: first one frame 'M' with the mission YAML, then JSON lines of
  commands: {"cmd": "silence", "k": 2}, {"cmd": "fault", "index": 0, "start": true}
  (mission fault 0 starts before the next physics chunk, see `shim.faults`), {"cmd": "grant", "t_ns": 1250000000, "setpoints": [3, 5]}
  (lockstep: the world may run to that sim time, -1 holds it, once vehicle k has received
  setpoints[k] setpoint changes; see `SitlServer.grant`) and {"cmd": "stop"}. End of stdin (the parent died
  or closed it) also stops the vehicles: the child can never outlive its trial.
- child -> parent, stdout: 'R' ready (JSON: urls), 'S' state after each physics chunk
  (fixed binary layout of the SwarmState arrays, see `pack_state`), 'E' event (JSON),
  'X' exit (JSON: the server's summary), then the child exits.
  A parent that vanished (killed) shows as a broken stdout pipe: the child then stops its
  vehicles quietly, without a traceback per frame.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import struct
import sys
import threading
from dataclasses import dataclass
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

HEADER = struct.Struct("<BI")
STATE_FIELDS: tuple[tuple[str, int], ...] = (
    ("pos_ned_m", 3), ("vel_ned_mps", 3), ("rpy_rad", 3), ("rates_frd_radps", 3), ("accel_frd_mps2", 3),
    ("motor_cmd", 4), ("propulsion_power_w", 1), ("on_ground", 1), ("geodetic", 3),
)
FLOATS_PER_VEHICLE = sum(w for _, w in STATE_FIELDS)


@dataclass(frozen=True)
class RemoteState:
    """A SwarmState rebuilt in the parent (same attribute names and shapes)."""

    t_ns: int
    pos_ned_m: NDArray[np.float64]
    vel_ned_mps: NDArray[np.float64]
    rpy_rad: NDArray[np.float64]
    rates_frd_radps: NDArray[np.float64]
    accel_frd_mps2: NDArray[np.float64]
    motor_cmd: NDArray[np.float64]
    propulsion_power_w: NDArray[np.float64]
    on_ground: NDArray[np.bool_]
    geodetic: NDArray[np.float64]

    @property
    def n_vehicles(self) -> int:
        return int(self.pos_ned_m.shape[0])


def pack_state(state: Any) -> bytes:
    n = int(np.asarray(state.pos_ned_m).shape[0])
    cols = [np.asarray(getattr(state, name), dtype=np.float64).reshape(n, w) for name, w in STATE_FIELDS]
    return struct.pack("<qI", int(state.t_ns), n) + np.hstack(cols).tobytes()


def unpack_state(payload: bytes) -> RemoteState:
    t_ns, n = struct.unpack_from("<qI", payload)
    flat = np.frombuffer(payload, dtype=np.float64, offset=12).reshape(n, FLOATS_PER_VEHICLE)
    out: dict[str, Any] = {}
    i = 0
    for name, w in STATE_FIELDS:
        block = flat[:, i:i + w].copy()
        i += w
        out[name] = block[:, 0] if w == 1 else block
    out["on_ground"] = out["on_ground"] > 0.5
    return RemoteState(t_ns=int(t_ns), **out)


def write_frame(stream: IO[bytes], kind: bytes, payload: bytes, lock: threading.Lock) -> None:
    with lock:
        stream.write(HEADER.pack(kind[0], len(payload)) + payload)
        stream.flush()


def read_frame(stream: IO[bytes]) -> tuple[bytes, bytes] | None:
    head = stream.read(HEADER.size)
    if len(head) < HEADER.size:
        return None
    kind, length = HEADER.unpack(head)
    payload = stream.read(length)
    if len(payload) < length:
        return None
    return bytes([kind]), payload


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--speed", type=float, required=True)
    p.add_argument("--base-port", type=int, required=True)
    p.add_argument("--bind", default="127.0.0.1")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lockstep", action="store_true", help="start held at t = 0; run only as far as granted")
    args = p.parse_args(argv)
    # Ctrl-C in a terminal reaches the whole process group: the trial, not its vehicles,
    # decides what happens (it lands them first, then closes our stdin).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.basicConfig(level=logging.WARNING, format="vehicles: %(levelname)s %(name)s: %(message)s")

    from fieldbci.mission import parse_mission
    from fieldbci.shim import SitlServer

    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    first = read_frame(stdin)
    if first is None or first[0] != b"M":
        return 2
    mission = parse_mission(first[1].decode())
    out = _Output(stdout)

    def on_step(state: Any) -> None:
        if not out.send(b"S", pack_state(state)):
            server.stop()  # nobody reads the states any more: the trial is gone

    def on_event(k: int, kind: str, message: str) -> None:
        out.send(b"E", json.dumps({"k": k, "kind": kind, "message": message}).encode())

    server = SitlServer(mission, speed=args.speed, base_port=args.base_port, bind=args.bind, seed=args.seed,
                        on_step=on_step, on_event=on_event, lockstep=args.lockstep)
    try:
        server.start_in_thread()
    except Exception as exc:
        out.send(b"X", json.dumps({"error": str(exc)}).encode())
        return 2
    out.send(b"R", json.dumps({"urls": server.urls()}).encode())
    try:
        for line in stdin:  # commands until "stop" or end of input
            try:
                cmd = json.loads(line)
            except ValueError:
                continue
            if cmd.get("cmd") == "grant":
                server.grant(int(cmd["t_ns"]), cmd.get("setpoints"))
            elif cmd.get("cmd") == "gcs_port":  # the trial's listening port was taken
                server.set_gcs_port(int(cmd["k"]), int(cmd["port"]))
            elif cmd.get("cmd") == "silence":
                server.silence(int(cmd["k"]))
            elif cmd.get("cmd") == "fault":  # before the grant that lets the world past it
                server.fault(int(cmd["index"]), bool(cmd["start"]))
            elif cmd.get("cmd") == "stop":
                break
    finally:
        server.stop()
        server.join(10.0)
        out.send(b"X", json.dumps(server.summary()).encode())
    return 0


class _Output:
    """The child's stdout frames; after the first broken pipe every send is a no-op."""

    def __init__(self, stream: IO[bytes]) -> None:
        self.stream = stream
        self.lock = threading.Lock()
        self.broken = False

    def send(self, kind: bytes, payload: bytes) -> bool:
        if self.broken:
            return False
        try:
            write_frame(self.stream, kind, payload, self.lock)
            return True
        except (BrokenPipeError, ValueError, OSError):
            self.broken = True
            # Point fd 1 at /dev/null so the interpreter's final flush cannot raise either.
            with contextlib.suppress(OSError):
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, self.stream.fileno())
                os.close(devnull)
            return False


if __name__ == "__main__":
    sys.exit(main())
