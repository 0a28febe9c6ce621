"""`SitlServer`: every vehicle of a mission in one process, one loop, one clock.

The loop, each tick: drain every vehicle's socket (bounded per socket, so no vehicle stalls
the others), run the wall-time jobs (heartbeats at 1 Hz, offboard and GCS-loss failsafes,
mission-transfer retries), then, if simulation time is behind `speed` x wall time, advance
the physics by one chunk (CHUNK_STEPS frames at 400 Hz) and run the vehicles' navigation,
sim-time failsafes and telemetry streams. Otherwise it sleeps in `select` until a datagram
arrives or the next chunk is due. If the physics cannot keep up, the clock slips (counted in
`stats.clock_slips`) rather than bursting to catch up.

Lockstep (`grant(t_ns)`, or `lockstep=True` to start held at t = 0): a client that paces the
world grants it sim time; the loop then never steps a chunk that starts at or after the
granted time, whatever the wall clock says, and `speed` is only an upper bound (`math.inf`:
as fast as the machine allows). Heartbeats, command acknowledgements and every other
wall-time job go on while the world waits. While a grant is in force, the offboard-loss and
preflight-disarm timers count sim time and every tick ends with an ATTITUDE (see
`Vehicle.sim_tick`). `grant(None)` hands the world back to the wall clock. A ground station
that knows nothing of lockstep sees a vehicle as before: without a grant nothing changes.
`lockstep_port` opens the UDP side channel of `shim.lockstep_link` for a client in another
process (`fieldbci sitl --lockstep-port P`).

Hooks for a trial logger in the same process, called from the loop's thread:
`on_step(state)` with the `SwarmState` after each chunk, `on_event(k, kind, message)`.
A vehicle the world wrecked (it hit the ground hard: `JSBSimSwarm.wrecked`) is reported once
as a `crashed` event, before the `on_step` of the chunk it happened in.
"""

from __future__ import annotations

import contextlib
import logging
import math
import selectors
import socket
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from fieldbci.core.rates import CONTROL_DT_NS, MAX_SPEED, MIN_SPEED
from fieldbci.core.seeds import run_seeds
from fieldbci.core.units import NS_PER_S, ns_to_s
from fieldbci.dynamics.swarm import JSBSimSwarm
from fieldbci.errors import FieldbciError
from fieldbci.mission import Mission
from fieldbci.shim.faults import ShimFaults
from fieldbci.shim.lockstep_link import LockstepLink
from fieldbci.shim.records import ServerHooks, ServerStats, ShimEvent
from fieldbci.shim.sensors import NavEstimate
from fieldbci.shim.transport import LOCAL_PORT_OFFSET, UdpEndpoint, free_udp_ports
from fieldbci.shim.vehicle import Vehicle

log = logging.getLogger(__name__)

CHUNK_STEPS = 10  # 25 ms of sim time per navigation/telemetry tick (streams up to 40 Hz)
HEARTBEAT_WALL_S = 1.0
WALL_JOBS_EVERY_S = 0.02
MAX_LAG_WALL_S = 0.5  # further behind than this, the clock slips instead of catching up
LATE_SETPOINT_WALL_S = 1.0  # lockstep: step on without an announced setpoint after this long (lost datagram)


class SitlServer:
    """Serve all vehicles of `mission` over MAVLink/UDP (see the module docstring).

    `swarm_factory(mission, seed)` builds the world; by default the JSBSim swarm.
    """

    def __init__(self, mission: Mission, *, speed: float = 1.0, base_port: int = 14540,
                 bind: str = "127.0.0.1", seed: int = 0, gcs_host: str = "127.0.0.1",
                 on_step: Callable[[Any], None] | None = None,
                 on_event: Callable[[int, str, str], None] | None = None,
                 swarm_factory: Callable[[Mission, int], Any] | None = None,
                 chunk_steps: int = CHUNK_STEPS, lockstep: bool = False,
                 lockstep_port: int | None = None) -> None:
        if not (MIN_SPEED <= speed <= MAX_SPEED or speed == math.inf):
            raise FieldbciError(f"speed must be within [{MIN_SPEED:g}, {MAX_SPEED:g}], got {speed:g}")
        if base_port != 0 and not 1024 <= base_port <= 65535 - LOCAL_PORT_OFFSET - mission.n_vehicles:
            raise FieldbciError(f"base port {base_port} out of range [1024, {65535 - LOCAL_PORT_OFFSET - mission.n_vehicles}]"
                                " (or 0: free ports chosen at start)")
        self.mission = mission
        self.speed = float(speed)
        self.base_port = base_port
        self.bind = bind
        self.seed = seed
        self.gcs_host = gcs_host
        self.chunk_steps = chunk_steps
        self._hooks = ServerHooks(on_step, on_event)
        self._swarm_factory = swarm_factory
        self._stop = threading.Event()
        self._started = False
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self.swarm: Any = None
        self.vehicles: list[Vehicle] = []
        self._wrecks_reported: set[int] = set()
        self.endpoints: list[UdpEndpoint] = []
        n = mission.n_vehicles
        # Base port 0: the vehicles' ports are the OS's choice (port-0 binds), the ground stations'
        # drawn by `free_udp_ports` outside the OS's port-0 range; known once `start` has run.
        self._gcs_ports = [0] * n if base_port == 0 else [base_port + k for k in range(n)]
        self._vehicle_ports = [0] * n if base_port == 0 else [base_port + LOCAL_PORT_OFFSET + k for k in range(n)]
        self.stats = ServerStats()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        # Lockstep: the loop steps a chunk starting at t only if t < the granted time (None: free).
        self._grant_ns: int | None = 0 if lockstep else None
        self._engaged = False  # the vehicles' clock mode as last set (see _set_engaged)
        self._expect_setpoints: list[int] | None = None
        self._expect_since_s = 0.0
        # Announced setpoint changes per vehicle given up as lost (waited LATE_SETPOINT_WALL_S for).
        self._setpoints_lost: dict[int, int] = {}
        self._nav_next_ns = 0  # sim time of the next control period's estimate-error step (_step_nav)
        self._lockstep_port = lockstep_port  # the UDP side channel (shim.lockstep_link); None: none
        self.lockstep_link: LockstepLink | None = None
        self.faults = ShimFaults(mission, seed)  # the mission's scripted faults (shim.faults)

    # --- addresses ------------------------------------------------------------------------
    def gcs_port(self, k: int) -> int:
        """Where vehicle k sends (the ground station listens): base_port + k."""
        return self._gcs_ports[k]

    def vehicle_port(self, k: int) -> int:
        """Where vehicle k listens: base_port + 40 + k."""
        return self._vehicle_ports[k]

    def urls(self) -> list[str]:
        """The MAVSDK connection URL of each vehicle (0 = master); with base port 0, known after `start`."""
        if 0 in self._gcs_ports:
            raise FieldbciError("base port 0: the ports are chosen when the server starts")
        return [f"udpin://{self.gcs_host}:{self.gcs_port(k)}" for k in range(self.mission.n_vehicles)]

    def now_ns(self) -> int:
        """Sim time (ns) of the world: with `speed`, a `controllers.clock.SimClock` to wait on."""
        return 0 if self.swarm is None else int(self.swarm.t_ns)

    def grant(self, t_ns: int | None, setpoints: Sequence[int] | None = None) -> None:
        """Lockstep: the world may run until sim time `t_ns` (None: back to the wall clock).

        `setpoints[k]`: how many setpoint changes the client has sent vehicle k so far
        (`offboard.setpoint_key`); the world steps on only once they have all arrived (or
        after LATE_SETPOINT_WALL_S, counted in `stats.late_setpoints`). Safe from any thread;
        the loop wakes at once.
        """
        self._expect_setpoints = None if setpoints is None else [int(c) for c in setpoints]
        self._expect_since_s = time.monotonic()
        self._grant_ns = None if t_ns is None else int(t_ns)
        with contextlib.suppress(OSError):
            self._wake_w.send(b"g")

    @property
    def lockstep(self) -> bool:
        """Whether a lockstep grant is in force (the world waits for its client)."""
        return self._grant_ns is not None

    @property
    def events(self) -> list[ShimEvent]:
        with self._lock:
            return list(self._hooks.events)

    # --- lifecycle ------------------------------------------------------------------------
    def start(self) -> None:
        """Build the world and bind every vehicle's socket (raises FieldbciError if a port is taken)."""
        if self._started:
            return
        seeds = run_seeds(self.seed)  # the headless runner's streams for this seed: gusts, estimate errors
        if self._swarm_factory is not None:
            self.swarm = self._swarm_factory(self.mission, self.seed)
        else:
            self.swarm = JSBSimSwarm(self.mission, seed=seeds.world)
        st = self.swarm.state()
        try:
            if self.base_port == 0:
                self._gcs_ports = free_udp_ports(self.gcs_host, self.mission.n_vehicles)
            for k in range(self.mission.n_vehicles):
                ep = UdpEndpoint(self.bind, self._vehicle_ports[k], (self.gcs_host, self.gcs_port(k)))
                self.endpoints.append(ep)
                self._vehicle_ports[k] = ep.local_port
        except OSError as exc:
            failed = self._vehicle_ports[min(len(self.endpoints), self.mission.n_vehicles - 1)]
            for ep in self.endpoints:
                ep.close()
            self.endpoints = []
            raise FieldbciError(f"cannot bind {self.bind}:{failed}: {exc}") from exc
        if self._lockstep_port is not None:
            try:
                self.lockstep_link = LockstepLink(self.bind, self._lockstep_port)
            except OSError as exc:
                for ep in self.endpoints:
                    ep.close()
                self.endpoints = []
                raise FieldbciError(f"cannot bind the lockstep port {self.bind}:{self._lockstep_port}: {exc}") from exc
        sensors = self.mission.sensors
        self.nav_estimate = NavEstimate(self.mission.n_vehicles, sensors, np.random.default_rng(seeds.sensor),
                                        fix_rng=np.random.default_rng(seeds.fix))
        self.faults.bind(self.nav_estimate)
        for k in range(self.mission.n_vehicles):
            ep = self.endpoints[k]
            v = Vehicle(self.mission, k, self.swarm.controller, st.pos_ned_m[k].copy(),
                        send=ep.send, emit=self._emitter(k), rng=np.random.default_rng([self.seed, k]),
                        est=self.nav_estimate)
            self.vehicles.append(v)
            self._refresh(v, st, k, 0.0)
        self._started = True

    def _emitter(self, k: int) -> Callable[[str, str], None]:
        def emit(kind: str, message: str) -> None:
            ev = ShimEvent(int(self.swarm.t_ns), time.monotonic(), k, kind, message)
            with self._lock:
                self._hooks.events.append(ev)
            log.info("uav%d %s: %s", k, kind, message)
            if self._hooks.on_event is not None:
                self._hooks.on_event(k, kind, message)

        return emit

    def stop(self) -> None:
        """Ask the loop to end (safe from any thread or a signal handler)."""
        self._stop.set()
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def start_in_thread(self) -> threading.Thread:
        """`start()`, then `serve_forever()` in a daemon thread; `stop()` + `join()` to end."""
        self.start()
        self._thread = threading.Thread(target=self.serve_forever, name="fieldbci-sitl", daemon=True)
        self._thread.start()
        return self._thread

    def join(self, timeout_s: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout_s)

    def __enter__(self) -> SitlServer:
        self.start_in_thread()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
        self.join(10.0)

    def fault(self, index: int, start: bool) -> None:
        """Mission fault `index` starts (or ends) before the next chunk (safe from any thread)."""
        self.faults.queue(index, start)

    def set_gcs_port(self, k: int, port: int) -> None:
        """Vehicle k sends to `port` from now on: the ground station found its port taken and
        listens on another (base port 0 only; the ports of a fixed base are the user's)."""
        if self.base_port != 0:
            raise FieldbciError(f"base port {self.base_port}: the ground-station ports are fixed")
        self._gcs_ports[k] = int(port)
        self.endpoints[k].remote = (self.gcs_host, int(port))  # one tuple store: the loop reads it whole

    def silence(self, k: int, silent: bool = True) -> None:
        """Make vehicle k stop answering (its radio died); physics and autopilot go on."""
        self.vehicles[k].silence(silent)

    # --- the loop -------------------------------------------------------------------------
    def serve_forever(self) -> None:
        self.start()
        sel = selectors.DefaultSelector()
        for ep in self.endpoints:
            sel.register(ep.sock, selectors.EVENT_READ)
        sel.register(self._wake_r, selectors.EVENT_READ)
        if self.lockstep_link is not None:
            sel.register(self.lockstep_link.sock, selectors.EVENT_READ)
        dt_ns = int(self.swarm.dt_ns)
        chunk_ns = dt_ns * self.chunk_steps
        wall0 = time.monotonic()
        cpu0 = time.thread_time()
        sim0 = int(self.swarm.t_ns)
        wall_start, sim_start = wall0, sim0
        next_wall_jobs = 0.0
        self._was_held = False
        next_hb = [wall0 + i * HEARTBEAT_WALL_S / max(len(self.vehicles), 1) for i in range(len(self.vehicles))]
        try:
            while not self._stop.is_set():
                # The grant is read before the sockets are drained: what a lockstep client sent
                # before granting (its setpoints) is then applied before the world moves on.
                now = time.monotonic()
                self._poll_lockstep_link(now)
                grant = self._grant_ns
                self.stats.wall_s = now - wall_start
                self._drain(now)
                if now >= next_wall_jobs:
                    if next_wall_jobs > 0.0:
                        gap = now - (next_wall_jobs - WALL_JOBS_EVERY_S)
                        self.stats.max_wall_jobs_gap_s = max(self.stats.max_wall_jobs_gap_s, gap)
                    next_wall_jobs = now + WALL_JOBS_EVERY_S
                    self._wall_jobs(now, next_hb)
                if (grant is not None) != self._engaged:
                    self._set_engaged(grant is not None)
                t_now = int(self.swarm.t_ns)
                held = grant is not None and (t_now >= grant or not self._setpoints_in(now))
                if self.speed == math.inf:
                    behind_ns = chunk_ns
                else:
                    target_ns = sim0 + int((now - wall0) * self.speed * NS_PER_S)
                    behind_ns = target_ns - t_now
                if behind_ns >= chunk_ns and not held:
                    if self.speed != math.inf and behind_ns > MAX_LAG_WALL_S * self.speed * NS_PER_S:
                        # Re-anchor: the world runs slower than asked for a moment (in lockstep,
                        # because its clients held it: that is no slip).
                        if grant is None and not self._was_held:
                            self.stats.clock_slips += 1
                        sim0 = t_now
                        wall0 = now
                    self._was_held = False
                    self._step_chunk(now)
                    continue
                self._flush()
                if held:
                    self._was_held = True
                    timeout = WALL_JOBS_EVERY_S
                    t_wait = time.monotonic()
                else:
                    timeout = (chunk_ns - behind_ns) / (self.speed * NS_PER_S)
                for key, _ in sel.select(max(timeout, 0.0)):
                    if key.fileobj is self._wake_r:
                        with contextlib.suppress(OSError):
                            self._wake_r.recv(64)
                if held:
                    self.stats.lockstep_wait_s += time.monotonic() - t_wait
                self.stats.cpu_s = time.thread_time() - cpu0
        finally:
            self._flush()
            self.stats.wall_s = time.monotonic() - wall_start
            self.stats.sim_s = ns_to_s(int(self.swarm.t_ns) - sim_start)
            self.stats.cpu_s = time.thread_time() - cpu0
            sel.close()
            self._close()

    def _setpoints_in(self, now: float) -> bool:
        """Every setpoint change the lockstep client announced has arrived (or waited long enough).

        The counts are totals since the start: a change given up as lost is written off for
        good, or the world would wait LATE_SETPOINT_WALL_S for it again at every later grant
        (a lost datagram must cost one wait, not slow the rest of the trial to 1 s per grant).
        """
        expect = self._expect_setpoints
        if expect is None:
            return True
        missing = self._missing_setpoints(expect)
        if not missing:
            return True
        if now - self._expect_since_s > LATE_SETPOINT_WALL_S:
            self.stats.late_setpoints += sum(missing.values())
            for k, n in missing.items():
                self._setpoints_lost[k] = self._setpoints_lost.get(k, 0) + n
            log.warning("lockstep: announced setpoint changes missing after %.1f s (wall), written off as "
                        "lost, stepping on: %s", LATE_SETPOINT_WALL_S,
                        ", ".join(f"vehicle {k}: {n}" for k, n in sorted(missing.items())))
            self._expect_setpoints = None
            return True
        return False

    def _missing_setpoints(self, expect: Sequence[int]) -> dict[int, int]:
        """Vehicle -> announced changes not received (nor written off); a silenced vehicle drops
        what it receives: nothing to wait for."""
        out: dict[int, int] = {}
        for k, (v, c) in enumerate(zip(self.vehicles, expect, strict=False)):
            n = c - v.state.setpoint_changes - self._setpoints_lost.get(k, 0)
            if n > 0 and not v.state.silenced:
                out[k] = n
        return out

    def _poll_lockstep_link(self, now: float) -> None:
        link = self.lockstep_link
        if link is None:
            return
        for g in link.poll(now):
            self._grant_ns = g
        if link.timed_out(now):
            self._grant_ns = None
            for k in range(len(self.vehicles)):
                self.vehicles[k].out.event("lockstep", "lockstep client silent: back to the wall clock")

    def _close(self) -> None:
        if self.lockstep_link is not None:
            self.lockstep_link.close()
        for ep in self.endpoints:
            ep.close()
        for s in (self._wake_r, self._wake_w):
            s.close()

    def _flush(self) -> None:
        for ep in self.endpoints:
            ep.flush()

    def _drain(self, now: float) -> None:
        for v, ep in zip(self.vehicles, self.endpoints, strict=True):
            for data in ep.receive(now):
                if v.state.silenced:
                    continue
                for msg in v.codec.decode(data):
                    v.handle(msg, now)

    def _wall_jobs(self, now: float, next_hb: list[float]) -> None:
        for i, v in enumerate(self.vehicles):
            v.state.now_wall_s = now
            try:
                if now >= next_hb[i]:
                    next_hb[i] = max(next_hb[i] + HEARTBEAT_WALL_S, now - HEARTBEAT_WALL_S / 2)
                    v.out.heartbeat()
                    self.endpoints[i].forget_stale(now)
                v.wall_tick(now)
            except Exception:
                log.exception("vehicle %d: wall-time job error", i)
                v.out.event_limited("error", "wall-time job error")

    def _refresh(self, v: Vehicle, st: Any, k: int, dt_s: float) -> None:
        v.state.update_from_world(int(st.t_ns), st.pos_ned_m[k], st.vel_ned_mps[k], st.rpy_rad[k], st.rates_frd_radps[k],
                       st.accel_frd_mps2[k], bool(st.on_ground[k]), float(st.propulsion_power_w[k]), dt_s)

    def _step_nav(self, chunk_start_ns: int) -> None:
        """The estimate errors advance once per 50 ms control period, at its start, as the
        headless runner's do: the same seed then gives the same error process in both."""
        while self._nav_next_ns <= chunk_start_ns:
            self.nav_estimate.step(ns_to_s(CONTROL_DT_NS))
            self._nav_next_ns += CONTROL_DT_NS

    def _step_chunk(self, now: float) -> None:
        t0 = time.thread_time()
        chunk_start_ns = int(self.swarm.t_ns)
        self.faults.apply_pending(self.swarm, self.vehicles)
        self.swarm.step(self.chunk_steps)
        self.stats.physics_s += time.thread_time() - t0
        self._report_wrecks()
        st = self.swarm.state()
        dt_s = ns_to_s(self.chunk_steps * self.swarm.dt_ns)
        self._step_nav(chunk_start_ns)
        self.faults.step(dt_s)
        for k, v in enumerate(self.vehicles):
            v.state.now_wall_s = now
            self._refresh(v, st, k, dt_s)
            try:
                v.sim_tick(marker=self._engaged)
            except Exception:  # keep the other vehicles flying whatever happens to one
                log.exception("vehicle %d: navigation error", k)
                v.out.event_limited("error", "navigation error")
        self.stats.chunks += 1
        self.stats.sim_s += dt_s
        # The tick's datagrams leave before the hook reports the tick: a lockstep client that
        # learns of sim time t can count on the vehicles' telemetry of t being on its way.
        # (Also before the granted time: the ground stations then parse this tick while the
        # next one is computed; one datagram for both ticks saves sendto calls but puts all
        # of that parsing after the world's turn, on the lockstep's critical path.)
        self._flush()
        if self.lockstep_link is not None:
            self.lockstep_link.tick(int(st.t_ns))
        if self._hooks.on_step is not None:
            self._hooks.on_step(st)

    def _report_wrecks(self) -> None:
        """Each vehicle the world wrecked in this chunk, once, as a `crashed` event: its motors
        are dead and it lies where it hit, which nothing in its MAVLink stream says (a field crew
        sees it; a trial learns it from the world). Before the chunk's `on_step`, so a trial sees
        the crash no later than the sim time it happened at."""
        wrecked = getattr(self.swarm, "wrecked", None)  # a test's world may have none
        if wrecked is None or not wrecked.any():
            return
        for k in (int(i) for i in np.flatnonzero(wrecked)):
            if k not in self._wrecks_reported:
                self._wrecks_reported.add(k)
                speed = float(self.swarm.wreck_speed_mps[k])
                self._emitter(k)("crashed", f"flown into the ground at {speed:.1f} m/s")

    def _set_engaged(self, engaged: bool) -> None:
        self._engaged = engaged
        for v in self.vehicles:
            v.state.sim_clock_failsafes = engaged
            # Restart the timers on the clock they now run on (no failsafe from the switch).
            v.state.setpoint_t_ns = v.state.t_ns if v.state.setpoint is not None else None
            v.state.armed_t_ns = v.state.t_ns

    def summary(self) -> dict[str, float]:
        s = self.stats
        s.datagrams_in = sum(ep.datagrams_in for ep in self.endpoints)
        s.datagrams_out = sum(ep.datagrams_out for ep in self.endpoints)
        s.frames_out = sum(ep.frames_out for ep in self.endpoints)
        s.bad_frames = sum(v.codec.bad_frames for v in self.vehicles)
        return {"sim_s": s.sim_s, "wall_s": s.wall_s, "sim_wall_ratio": s.sim_wall_ratio, "cpu_s": s.cpu_s,
                "physics_s": s.physics_s,
                "clock_slips": s.clock_slips, "datagrams_in": s.datagrams_in, "datagrams_out": s.datagrams_out,
                "frames_out": s.frames_out,
                "bad_frames": s.bad_frames, "lockstep_wait_s": s.lockstep_wait_s,
                "late_setpoints": s.late_setpoints}
