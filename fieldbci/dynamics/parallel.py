"""The JSBSim swarm split over worker processes: the same API as `JSBSimSwarm`.

Each worker owns a contiguous block of vehicles: their FDMs, their rows of the flight
controller and of the gust process. The parent keeps a mirror `FlightController` for
the whole swarm, so `swarm.controller.set_velocity(k, ...)`, `mode(k)` and friends work
unchanged: at every `step(n)` the parent sends each worker its rows of the mirror, the
workers fly `n` frames concurrently and send back their controller rows and the raw
state, which the parent copies into the mirror. One round trip per `step` call: call it
with several frames at a time (the headless runner steps 4 to 8 frames per call).

Workers are plain subprocesses (`python -m fieldbci.dynamics.parallel`) speaking a tiny
length-prefixed binary protocol of float64 arrays over their stdin/stdout: no pickle, and
no `if __name__ == "__main__"` needed in the caller's script.

Worth it only with a free core per worker: on a loaded machine the serial swarm is faster.
"""

from __future__ import annotations

import contextlib
import struct
import subprocess
import sys
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.rates import PHYSICS_DT_NS, PHYSICS_HZ
from fieldbci.core.units import ns_to_s
from fieldbci.dynamics.controller import RATE_LOOP_HZ, FlightController
from fieldbci.dynamics.jsbsim_vehicle import N_CONTROL_STATE, N_STATE
from fieldbci.dynamics.state import SwarmState
from fieldbci.dynamics.swarm import JSBSimSwarm, geodetic_linearisation, raw_to_si
from fieldbci.mission.loader import Mission, parse_mission
from fieldbci.mission.slots import ground_offsets_ned_m as default_ground_offsets

START_TIMEOUT_S = 60.0

# The controller rows travel as one (m, CTL_WIDTH) float64 matrix: (field, width) pairs.
_CTL_LAYOUT: tuple[tuple[str, int], ...] = (
    ("modes", 1), ("pos_sp", 3), ("vel_sp", 3), ("vel_ff", 3), ("yaw_sp", 1), ("yaw_hold", 1),
    ("vel_int", 3), ("touchdown_s", 1), ("motor_cmd", 4), ("_last_yaw", 1), ("att_sp", 3),
    ("up_accel", 1), ("_idle", 1), ("_off", 1),
)
CTL_WIDTH = sum(w for _, w in _CTL_LAYOUT)
_DTYPES = {"modes": np.int64, "yaw_hold": np.bool_, "_idle": np.bool_, "_off": np.bool_}


def pack_controller_rows(rows: dict[str, NDArray[Any]]) -> NDArray[np.float64]:
    cols = [np.asarray(rows[name], dtype=np.float64).reshape(-1, w) for name, w in _CTL_LAYOUT]
    return np.hstack(cols)


def unpack_controller_rows(mat: NDArray[np.float64]) -> dict[str, NDArray[Any]]:
    out: dict[str, NDArray[Any]] = {}
    c = 0
    for name, w in _CTL_LAYOUT:
        block = mat[:, c:c + w] if w > 1 else mat[:, c]
        out[name] = block.astype(_DTYPES.get(name, np.float64))
        c += w
    return out


def _write_msg(stream: IO[bytes], payload: bytes) -> None:
    stream.write(struct.pack("<Q", len(payload)))
    stream.write(payload)
    stream.flush()


def _read_msg(stream: IO[bytes]) -> bytes:
    head = stream.read(8)
    if len(head) < 8:
        raise EOFError("JSBSim worker closed its pipe")
    (size,) = struct.unpack("<Q", head)
    data = stream.read(size)
    if len(data) < size:
        raise EOFError("JSBSim worker closed its pipe mid-message")
    return data


def _worker_main(argv: list[str]) -> int:
    """Worker entry: argv = [seed, first_vehicle, end_vehicle]; mission YAML, its source
    name and the (n, 3) ground offsets arrive as the first three messages on stdin."""
    seed, a, b = (int(x) for x in argv)
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    yaml_text = _read_msg(inp).decode("utf-8")
    source = _read_msg(inp).decode("utf-8")
    offsets = np.frombuffer(_read_msg(inp), dtype=np.float64).reshape(-1, 3)
    mission = parse_mission(yaml_text, source)
    swarm = JSBSimSwarm(mission, seed=seed, ground_offsets_ned_m=offsets, _rows=(a, b))
    whole = slice(0, swarm.n_vehicles)
    m = swarm.n_vehicles
    _write_msg(out, b"ready")
    while True:
        try:
            msg = _read_msg(inp)
        except EOFError:
            return 0
        head = np.frombuffer(msg[:16], dtype=np.int64)
        n_steps, dirty = int(head[0]), bool(head[1])
        if n_steps < 0:
            return 0
        ctl = np.frombuffer(msg[16:], dtype=np.float64).reshape(m, CTL_WIDTH)
        swarm.controller.import_rows(whole, unpack_controller_rows(ctl), dirty=dirty)
        swarm.step(n_steps)
        st = swarm.state()
        reply = np.hstack([swarm._raw, st.propulsion_power_w[:, None],
                           pack_controller_rows(swarm.controller.export_rows(whole))])
        _write_msg(out, np.ascontiguousarray(reply).tobytes())


class ParallelJSBSimSwarm:
    """`JSBSimSwarm` over `workers` processes (vehicles split in contiguous blocks)."""

    def __init__(self, mission: Mission, *, seed: int = 0, ground_offsets_ned_m: NDArray[np.float64] | None = None,
                 workers: int = 2) -> None:
        n = mission.n_vehicles
        if not 1 <= workers <= n:
            raise ValueError(f"workers must be 1..{n}, got {workers}")
        self.mission = mission
        self.n_vehicles = n
        self.dt_ns = PHYSICS_DT_NS
        self.dt_s = ns_to_s(self.dt_ns)
        self.t_ns = 0
        self.home = mission.home
        offsets = (default_ground_offsets(n, mission.swarm.slot_spacing_m)
                   if ground_offsets_ned_m is None else np.asarray(ground_offsets_ned_m, dtype=np.float64))
        if offsets.shape != (n, 3):
            raise ValueError(f"ground_offsets_ned_m must be ({n}, 3), got {offsets.shape}")
        self.ground_offsets_ned_m = offsets
        self.control_every = PHYSICS_HZ // RATE_LOOP_HZ
        self.controller = FlightController(n, dt_s=self.dt_s * self.control_every, ground_down_m=offsets[:, 2])
        self._geo0, self._geo_scale = geodetic_linearisation(mission.home)
        bounds = np.linspace(0, n, workers + 1).round().astype(int)
        self._blocks = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        self._procs: list[subprocess.Popen[bytes]] = []
        for blk in self._blocks:
            proc = subprocess.Popen(
                [sys.executable, "-m", "fieldbci.dynamics.parallel", str(seed), str(blk.start), str(blk.stop)],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            )
            assert proc.stdin is not None
            _write_msg(proc.stdin, mission.yaml_text.encode("utf-8"))
            _write_msg(proc.stdin, mission.source.encode("utf-8"))
            _write_msg(proc.stdin, np.ascontiguousarray(offsets, dtype=np.float64).tobytes())
            self._procs.append(proc)
        for proc in self._procs:
            assert proc.stdout is not None
            try:
                ok = _read_msg(proc.stdout) == b"ready"
            except EOFError:
                ok = False
            if not ok:
                self.close()
                raise RuntimeError("a JSBSim worker process did not start (see its stderr)")
        self._raw = np.zeros((n, N_STATE))
        self._power = np.zeros(n)
        # The first step fetches the resting state; until then the state is read once now.
        self._exchange(0)

    def _exchange(self, n_steps: int) -> None:
        ctl = self.controller
        head = np.array([n_steps, int(ctl._dirty)], dtype=np.int64).tobytes()
        for proc, blk in zip(self._procs, self._blocks, strict=True):
            assert proc.stdin is not None
            _write_msg(proc.stdin, head + pack_controller_rows(ctl.export_rows(blk)).tobytes())
        for proc, blk in zip(self._procs, self._blocks, strict=True):
            assert proc.stdout is not None
            m = blk.stop - blk.start
            reply = np.frombuffer(_read_msg(proc.stdout), dtype=np.float64).reshape(m, N_STATE + 1 + CTL_WIDTH)
            self._raw[blk] = reply[:, :N_STATE]
            self._power[blk] = reply[:, N_STATE]
            ctl.import_rows(blk, unpack_controller_rows(reply[:, N_STATE + 1:]), dirty=False)
        ctl._dirty = False
        self.t_ns += n_steps * self.dt_ns

    def step(self, n_steps: int = 1) -> None:
        """Advance `n_steps` 2.5 ms frames in every worker at once."""
        self._exchange(n_steps)

    def state(self) -> SwarmState:
        pos, vel, rpy, rates, wow = raw_to_si(self._raw, self._geo0, self._geo_scale)
        r = self._raw
        return SwarmState(
            t_ns=self.t_ns, pos_ned_m=pos, vel_ned_mps=vel, rpy_rad=rpy, rates_frd_radps=rates.copy(),
            accel_frd_mps2=r[:, N_CONTROL_STATE:].copy(), motor_cmd=self.controller.motor_cmd.copy(),
            propulsion_power_w=self._power.copy(), on_ground=wow, geodetic=r[:, 0:3].copy(),
        )

    def close(self) -> None:
        """Stop the workers (they also exit when the parent's pipe closes)."""
        bye = np.array([-1, 0], dtype=np.int64).tobytes()
        for proc in self._procs:
            with contextlib.suppress(BrokenPipeError, OSError, ValueError):
                assert proc.stdin is not None
                _write_msg(proc.stdin, bye)
                proc.stdin.close()
        for proc in self._procs:
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
        self._procs = []

    def __enter__(self) -> ParallelJSBSimSwarm:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


if __name__ == "__main__":
    sys.exit(_worker_main(sys.argv[1:]))
