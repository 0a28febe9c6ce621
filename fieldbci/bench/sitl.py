"""SITL shim: CPU share at speed 1 and the highest speed that keeps the clock with 9 vehicles flying offboard.

For each speed, `fieldbci sitl MISSION --speed X` runs as its own process (physics and shim
together, as in a trial); this process connects one MAVSDK instance to every vehicle, arms
them, takes them off, and flies all of them offboard with a fresh velocity setpoint per
vehicle every 50 ms of wall time. Over a window of offboard flight it reads the server's
status lines: sim/wall ratio, CPU seconds of the server process, and the part spent inside
the physics step. A speed "keeps the clock" when sim/wall is within 5% of the speed asked.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

REPO = Path(__file__).resolve().parents[2]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mission", default=str(REPO / "missions" / "spiral_8.yaml"), help="mission YAML (default spiral_8)")
    p.add_argument("--speeds", default="1,2,3,4,5,6,8,10", help="comma-separated speeds to try, ascending")
    p.add_argument("--window", type=float, default=8.0, help="wall seconds of offboard flight measured per speed")
    p.add_argument("--base-port", type=int, default=19000, help="first base port (each speed uses its own; 0: free ports chosen at start)")


@dataclass
class Status:
    sim_s: float
    wall_s: float
    cpu_s: float
    physics_s: float
    slips: int


@dataclass
class Result:
    speed: float
    ratio: float
    cpu_share: float
    physics_share: float
    slips: int

    @property
    def keeps_clock(self) -> bool:
        return self.ratio >= 0.95 * self.speed


class _StatusReader:
    def __init__(self, stream: IO[str]) -> None:
        self.latest: Status | None = None
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._run, args=(stream,), daemon=True)
        self._t.start()

    def _run(self, stream: IO[str]) -> None:
        for line in stream:
            if line.startswith("status "):
                kv = dict(part.split("=") for part in line.split()[1:])
                self.latest = Status(float(kv["sim_s"]), float(kv["wall_s"]), float(kv["cpu_s"]),
                                     float(kv["physics_s"]), int(kv["slips"]))
            else:
                self.lines.append(line)


async def _fly_and_measure(urls: list[str], reader: _StatusReader, window_s: float, speed: float) -> Status:
    from mavsdk.asyncio import Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.component_type import ComponentType
    from mavsdk.plugins.offboard import VelocityNedYaw

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        for url in urls:
            await sdk.add_any_connection(url)
        systems: dict[int, Any] = {}
        async with asyncio.timeout(30.0):
            while len(systems) < len(urls):
                for s in await sdk.get_systems():
                    if await s.has_autopilot():
                        systems[await s.get_system_id()] = s
                await asyncio.sleep(0.05)
        ordered = [systems[k] for k in sorted(systems)]

        async def up(s: Any) -> None:
            await ParamAsync(s).set_param_float("MIS_TAKEOFF_ALT", 5.0)
            tel = TelemetryAsync(s)
            async with asyncio.timeout(30.0):
                while not (await tel.health()).is_armable:  # noqa: ASYNC110 - MAVSDK getter, no event
                    await asyncio.sleep(0.1)
            await ActionAsync(s).arm()
            await ActionAsync(s).takeoff()
            async with asyncio.timeout(20.0 + 20.0 / speed):
                while (await tel.position()).relative_altitude_m < 4.5:  # noqa: ASYNC110
                    await asyncio.sleep(0.1)
            off = OffboardAsync(s)
            await off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            await off.start()

        await asyncio.gather(*(up(s) for s in ordered))
        offs = [OffboardAsync(s) for s in ordered]
        t0 = time.monotonic()
        start = reader.latest
        while time.monotonic() - t0 < window_s:
            phase = (time.monotonic() - t0) * 0.5
            # Slow circles, 1 m/s: every vehicle gets a fresh setpoint every 50 ms of wall time.
            await asyncio.gather(*(o.set_velocity_ned(VelocityNedYaw(math.cos(phase + k), math.sin(phase + k), 0.0, 0.0))
                                   for k, o in enumerate(offs)))
            await asyncio.sleep(0.05)
        end = reader.latest
        assert start is not None and end is not None
        return Status(end.sim_s - start.sim_s, end.wall_s - start.wall_s, end.cpu_s - start.cpu_s,
                      end.physics_s - start.physics_s, end.slips - start.slips)
    finally:
        sdk.destroy()


def _banner_urls(stdout: Any, n: int) -> list[str]:
    """The n URLs of `fieldbci sitl`'s banner lines (`uavK (role, sysid S): URL  (...)`)."""
    urls = []
    for _ in range(n):
        line = stdout.readline()
        if ": " not in line:
            raise OSError(f"fieldbci sitl printed no URL (got {line!r})")
        urls.append(line.split(": ", 1)[1].split()[0])
    return urls


def _one_speed(mission: str, speed: float, base_port: int, window_s: float) -> Result:
    from fieldbci.mission import load_mission

    n = load_mission(mission).n_vehicles
    p = subprocess.Popen([sys.executable, "-m", "fieldbci", "sitl", mission, "--speed", f"{speed:g}",
                          "--base-port", str(base_port), "--status-every", "0.5"],
                         cwd=REPO, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert p.stderr is not None and p.stdout is not None
        reader = _StatusReader(p.stderr)
        # The banner names each vehicle's URL (with base port 0 the ports were chosen at start).
        urls = _banner_urls(p.stdout, n)
        st = asyncio.run(_fly_and_measure(urls, reader, window_s, speed))
    finally:
        p.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(10)
        if p.poll() is None:
            p.kill()
    return Result(speed, st.sim_s / st.wall_s, st.cpu_s / st.wall_s, st.physics_s / st.wall_s, st.slips)


def run(args: argparse.Namespace) -> int:
    speeds = [float(s) for s in args.speeds.split(",")]
    print(f"bench sitl: {args.mission}, MAVSDK flying every vehicle offboard, {args.window:g} s window per speed")
    print(f"{'speed':>6} {'sim/wall':>9} {'cpu share':>10} {'physics':>8} {'shim':>6} {'cpu/sim s':>10} "
          f"{'slips':>6}  clock")
    best = 0.0
    cpu_per_sim: list[float] = []
    for i, speed in enumerate(speeds):
        try:
            r = _one_speed(args.mission, speed, 0 if args.base_port == 0 else args.base_port + 100 * i, args.window)
        except (TimeoutError, AssertionError, OSError) as exc:
            print(f"{speed:6g}  run failed: {type(exc).__name__} {exc}", flush=True)
            break
        ok = r.keeps_clock
        per_sim = r.cpu_share / r.ratio if r.ratio > 0 else float("nan")
        cpu_per_sim.append(per_sim)
        print(f"{r.speed:6g} {r.ratio:9.2f} {r.cpu_share:10.1%} {r.physics_share:8.1%} "
              f"{r.cpu_share - r.physics_share:6.1%} {per_sim:10.3f} {r.slips:6d}  {'kept' if ok else 'LOST'}",
              flush=True)
        if ok:
            best = speed
        elif best > 0:
            break
    print(f"highest speed keeping the clock within 5%: {best:g}x "
          "(cpu share = CPU seconds of the sitl process per wall second, of one core)")
    if cpu_per_sim:
        # The load-independent figure: one process can run at most 1 / (CPU s per sim s) on a free
        # core. Per-wall-second costs (heartbeats, the client's 20 Hz streams) weigh less at speed,
        # so the figure of the fastest run is the one that bounds the speed.
        last = cpu_per_sim[-1]
        print(f"CPU seconds per simulated second: {cpu_per_sim[0]:.3f} at {speeds[0]:g}x, {last:.3f} at "
              f"{speeds[len(cpu_per_sim) - 1]:g}x -> at most {1.0 / last:.1f}x on one otherwise idle core "
              "(other processes share these 2 cores: figures are noisy)")
    return 0
