"""Full SITL trial: wall time at the fastest speed that keeps the clock, CPU share, policy latency.

For each asked speed a whole mission is flown through the real stack (shim vehicles, MAVSDK
over UDP, controllers, radio, MCAP log). The clock is kept when the sim/wall ratio over the
trial is within `--tolerance` of the asked speed. CPU: the vehicles' loop thread in its child
process (the shim's own `time.thread_time` account) and the trial process (controllers,
MAVSDK's threads, the radio, the log writer), each as a share of one core over the trial, and per sim second split into parts (`cpu_s_per_sim_s`: physics, event loop, log writer,
MAVSDK's threads): on a busy machine compare those, not the speeds. Policy latency: each follower's `act()` call.
Figures taken while other jobs share the machine are noisy: say so when reporting them.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mission", default="missions/spiral_8.yaml")
    p.add_argument("--speeds", default="2,5,10", help="comma-separated speeds to try, ascending (default 2,5,10)")
    p.add_argument("--policy", default="expert", help="expert or a checkpoint")
    p.add_argument("--tolerance", type=float, default=0.05, help="clock kept within this fraction (default 0.05)")
    p.add_argument("--base-port", type=int, default=16000)
    p.add_argument("--stop-on-miss", action="store_true", help="stop at the first speed that misses the clock")
    p.add_argument("--latency-steps", type=int, default=2000, help="act() calls for the latency probe")
    p.add_argument("--json", action="store_true")


async def _fly_once(mission: Any, policy: str, speed: float, base_port: int, log_dir: Path) -> dict[str, Any]:
    from fieldbci.trial.trial import Trial

    trial = Trial(mission, policy=policy, speed=speed, base_port=base_port,
                  log_path=log_dir / f"bench-{speed:g}.mcap", score=True)
    async with trial:
        result = await trial.run()
    shim_cpu = result.vehicles_cpu_s
    # The vehicles run in a child process (the trial's default): this process's CPU time is
    # the controllers' (event loop, MAVSDK's threads, the radio, the log writer).
    rest_cpu = result.cpu_s
    score = result.score or {}
    parts = result.cpu_parts_s
    sim = result.sim_s if result.sim_s > 0 else float("nan")
    loop, writer = parts.get("event_loop", 0.0), parts.get("flight_log_writer", 0.0)
    physics = parts.get("vehicles_physics", 0.0)
    # CPU seconds per sim second: the figure that compares runs on a busy machine (wall-time
    # speeds there depend on the other jobs). The controllers' remainder is MAVSDK's own
    # threads (C++: UDP, parsing, its callbacks into Python), the setpoint threads and the
    # vehicles' reader thread.
    per_sim = {
        "vehicles": shim_cpu / sim,
        "vehicles_physics": physics / sim,
        "vehicles_mavlink_and_loop": (shim_cpu - physics) / sim,
        "controllers": rest_cpu / sim,
        "controllers_event_loop": loop / sim,
        "controllers_flight_log_writer": writer / sim,
        "controllers_mavsdk_and_other_threads": (rest_cpu - loop - writer) / sim,
    }
    return {
        "speed_asked": speed,
        "speed_actual": result.realtime_factor,
        "sim_s": result.sim_s,
        "wall_s": result.wall_s,
        "completed": result.completed,
        "failures": [f.k for f in result.failures],
        "cpu_process_s": result.cpu_s,
        "cpu_vehicles_thread_s": shim_cpu,
        "cpu_controllers_process_s": rest_cpu,
        "controllers_cpu_share_of_one_core": rest_cpu / result.wall_s if result.wall_s > 0 else None,
        "vehicles_cpu_share_of_one_core": shim_cpu / result.wall_s if result.wall_s > 0 else None,
        "cpu_s_per_sim_s": per_sim,
        "policy_latency_ms": result.latency_summary_ms(),
        "normalized_reward": score.get("normalized_reward"),
        "normalized_reward_master_cmd": score.get("normalized_reward_master_cmd"),
        "mean_position_error_cruise_m": score.get("mean_position_error_cruise_m"),
        "separation_violations": score.get("separation_violations"),
    }


def _latency_probe(mission: Any, policy: str, n_steps: int) -> dict[str, float]:
    """act() latency of one follower's copy (reset(1), one view per call), 1 torch thread."""
    import torch

    from fieldbci.controllers.policies import ExpertPolicy
    from fieldbci.core.records import FollowerView, MasterBroadcast
    from fieldbci.trial.trial import resolve_policy

    pol = resolve_policy(policy)
    if isinstance(pol, ExpertPolicy):
        return {}
    torch.set_num_threads(1)
    pol.reset(1)
    off = mission.slot_offsets_frd_m()[0]
    b = MasterBroadcast(0, (0.0, 0.0, -20.0), (5.0, 0.0, 0.0), 0.0, (5.0, 0.0, 0.0), 0)
    lat = []
    for i in range(n_steps):
        v = FollowerView(i * 50_000_000, 0, (0.1, 3.0, -20.0), (5.0, 0.0, 0.0), 0.0,
                         (float(off[0]), float(off[1]), float(off[2])), b, 0.05 * (i % 5), (5.0, 0.0, 0.0))
        t0 = time.perf_counter()
        pol.act([v])
        lat.append(time.perf_counter() - t0)
    a = np.asarray(lat[min(100, n_steps // 10):]) * 1e3
    return {"mean_ms": float(a.mean()), "p50_ms": float(np.percentile(a, 50)),
            "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max()), "n": math.floor(a.size)}


def run(args: argparse.Namespace) -> int:
    from fieldbci.mission import load_mission

    mission = load_mission(args.mission)
    from fieldbci.commands.args import speed_arg

    speeds = [speed_arg(s) for s in args.speeds.split(",") if s.strip()]  # "max": as fast as it goes (lockstep)
    runs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="fieldbci-bench-trial-") as tmp:
        for i, speed in enumerate(speeds):
            port = 0 if args.base_port == 0 else args.base_port + 100 * i  # 0: the OS chooses
            r = asyncio.run(_fly_once(mission, args.policy, speed, port, Path(tmp)))
            # At max there is no clock to keep: the figure is the speed it reached.
            r["keeps_clock"] = None if speed == math.inf else abs(r["speed_actual"] / speed - 1.0) <= args.tolerance
            runs.append(r)
            if not args.json:
                print(f"speed {speed:5.1f}x: actual {r['speed_actual']:5.2f}x  sim {r['sim_s']:6.1f} s  "
                      f"wall {r['wall_s']:6.1f} s  keeps clock {r['keeps_clock']}  "
                      f"CPU vehicles {r['vehicles_cpu_share_of_one_core']:.0%} / controllers "
                      f"{r['controllers_cpu_share_of_one_core']:.0%} of a core  "
                      f"reward {r['normalized_reward']}  completed {r['completed']}", flush=True)
                c = r["cpu_s_per_sim_s"]
                print(f"    CPU s per sim s: vehicles {c['vehicles']:.3f} (physics {c['vehicles_physics']:.3f}, "
                      f"MAVLink and loop {c['vehicles_mavlink_and_loop']:.3f}), controllers {c['controllers']:.3f} "
                      f"(event loop {c['controllers_event_loop']:.3f}, log writer "
                      f"{c['controllers_flight_log_writer']:.3f}, MAVSDK and other threads "
                      f"{c['controllers_mavsdk_and_other_threads']:.3f})", flush=True)
            if args.stop_on_miss and not r["keeps_clock"]:
                break
    kept = [r for r in runs if r["keeps_clock"] and r["completed"]]
    best = max(kept, key=lambda r: r["speed_asked"]) if kept else None
    latency = _latency_probe(mission, args.policy, args.latency_steps)
    out = {"mission": mission.name, "policy": args.policy, "runs": runs,
           "fastest_speed_keeping_clock": None if best is None else best["speed_asked"],
           "wall_s_at_fastest": None if best is None else best["wall_s"],
           "policy_act_latency_probe": latency}
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        if best is None:
            print("no speed kept the clock")
        else:
            print(f"fastest speed keeping the clock: {best['speed_asked']:g}x: full {mission.name} trial in "
                  f"{best['wall_s']:.1f} s wall ({best['sim_s']:.1f} s sim)")
        if latency:
            print(f"policy act() latency (1 follower, 1 thread): mean {latency['mean_ms']:.3f} ms, "
                  f"p99 {latency['p99_ms']:.3f} ms")
    return 0
