"""The shim vehicles in a child process: `python -m fieldbci.trial.vehicle_process`.

Why a process: the vehicles' physics (JSBSim at 400 Hz per vehicle) and the controllers'
event loop then run on two cores instead of sharing one interpreter lock, so the trial
keeps the clock at higher speeds and the controllers' timing is not at the mercy of the
physics thread.

Protocol (no pickle; frames are `type:u8 length:u32 payload`):
- parent -> child, stdin: first one frame 'M' with the mission YAML, then JSON lines of
  commands: {"cmd": "silence", "k": 2} and {"cmd": "stop"}. End of stdin (the parent died
  or closed it) also stops the vehicles: the child can never outlive its trial.
- child -> parent, stdout: 'R' ready (JSON: urls), 'S' state after each physics chunk
  (fixed binary layout of the SwarmState arrays, see `pack_state`), 'E' event (JSON),
  'X' exit (JSON: the server's summary), then the child exits.
"""

from __future__ import annotations

import argparse
import json
import logging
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
    out_lock = threading.Lock()

    def on_step(state: Any) -> None:
        write_frame(stdout, b"S", pack_state(state), out_lock)

    def on_event(k: int, kind: str, message: str) -> None:
        write_frame(stdout, b"E", json.dumps({"k": k, "kind": kind, "message": message}).encode(), out_lock)

    server = SitlServer(mission, speed=args.speed, base_port=args.base_port, bind=args.bind, seed=args.seed,
                        on_step=on_step, on_event=on_event)
    try:
        server.start_in_thread()
    except Exception as exc:
        write_frame(stdout, b"X", json.dumps({"error": str(exc)}).encode(), out_lock)
        return 2
    write_frame(stdout, b"R", json.dumps({"urls": server.urls()}).encode(), out_lock)
    try:
        for line in stdin:  # commands until "stop" or end of input
            try:
                cmd = json.loads(line)
            except ValueError:
                continue
            if cmd.get("cmd") == "silence":
                server.silence(int(cmd["k"]))
            elif cmd.get("cmd") == "stop":
                break
    finally:
        server.stop()
        server.join(10.0)
        write_frame(stdout, b"X", json.dumps(server.summary()).encode(), out_lock)
    return 0


if __name__ == "__main__":
    sys.exit(main())
