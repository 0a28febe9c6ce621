"""JSBSim swarm real-time factor at 400 Hz with the controller; surrogate vehicle-steps/s.

JSBSim: the 9 vehicles of spiral_8 take off to 10 m, then fly changing velocity setpoints
(sent at 20 Hz, as the trials do) while the clock runs; the figure is sim seconds per wall
second (goal >= 20x), with the split between JSBSim itself, reading the state and the
flight controller. Surrogate: B vehicles at 400 Hz under velocity commands (goal > 1M
vehicle-steps/s at 4096). Wall and CPU time are both reported: on a shared machine the
CPU time is the steadier figure.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from fieldbci.dynamics.parallel import ParallelJSBSimSwarm
from fieldbci.dynamics.surrogate import Surrogate
from fieldbci.dynamics.swarm import JSBSimSwarm
from fieldbci.mission import load_mission

REPO = Path(__file__).resolve().parents[2]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mission", default=str(REPO / "missions" / "spiral_8.yaml"),
                   help="mission whose vehicles fly (default spiral_8: 9 vehicles)")
    p.add_argument("--sim-s", type=float, default=30.0, help="sim seconds of JSBSim flight to time (default 30)")
    p.add_argument("--sizes", default="256,4096", help="surrogate batch sizes, comma separated (default 256,4096)")
    p.add_argument("--surrogate-steps", type=int, default=800, help="400 Hz steps per surrogate size (default 800)")
    p.add_argument("--workers", type=int, default=2,
                   help="also time the swarm split over this many processes (default 2; 1: serial only)")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")


def _velocity_pattern(t_s: float, k: int) -> list[float]:
    """A changing 6-9 m/s setpoint per vehicle: exercises tilt, yaw and the mixer."""
    a = 0.3 * t_s + 0.7 * k
    return [8.0 * np.cos(a), 8.0 * np.sin(a), 0.5 * np.sin(0.5 * t_s)]


def _fly_timed(swarm: JSBSimSwarm | ParallelJSBSimSwarm, sim_s: float) -> tuple[float, float, float, bool]:
    """Take off (untimed), then fly the velocity pattern for `sim_s`: (sim, wall, CPU, ok)."""
    ctl = swarm.controller
    n = swarm.n_vehicles
    start = swarm.state().pos_ned_m
    for k in range(n):
        ctl.arm(k)
        ctl.set_position(k, [start[k, 0], start[k, 1], -10.0])
    swarm.step(400 * 6)
    control_periods = int(round(sim_s * 20))
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for i in range(control_periods):
        t = i * 0.05
        for k in range(n):
            ctl.set_velocity(k, _velocity_pattern(t, k), yaw_rad=0.2 * t)
        swarm.step(20)
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    return control_periods * 0.05, wall, cpu, bool(np.all(swarm.state().pos_ned_m[:, 2] < -2.0))


def bench_parallel(mission_path: str, sim_s: float, workers: int) -> dict[str, Any]:
    mission = load_mission(mission_path)
    t_build = time.perf_counter()
    with ParallelJSBSimSwarm(mission, seed=0, workers=workers) as swarm:
        build_s = time.perf_counter() - t_build
        sim, wall, cpu, ok = _fly_timed(swarm, sim_s)
    return {"workers": workers, "sim_s": sim, "wall_s": wall, "parent_cpu_s": cpu,
            "real_time_factor": sim / wall, "build_s": build_s, "still_flying": ok}


def bench_jsbsim(mission_path: str, sim_s: float) -> dict[str, Any]:
    mission = load_mission(mission_path)
    t_build = time.perf_counter()
    swarm = JSBSimSwarm(mission, seed=0)
    build_s = time.perf_counter() - t_build
    ctl = swarm.controller
    n = swarm.n_vehicles
    sim, wall, cpu, ok = _fly_timed(swarm, sim_s)
    # The split, measured in isolation on the same swarm, in CPU time (steadier when shared).
    reps = 2000
    t0 = time.process_time()
    for _ in range(reps):
        for v in swarm.vehicles:
            v.run()
    run_us = (time.process_time() - t0) / reps * 1e6
    t0 = time.process_time()
    for _ in range(reps):
        swarm._read()
    read_us = (time.process_time() - t0) / reps * 1e6
    t0 = time.process_time()
    for _ in range(reps):
        ctl.compute(swarm._pos, swarm._vel, swarm._rpy, swarm._rates, swarm._wow)
    ctl_us = (time.process_time() - t0) / reps * 1e6
    every = swarm.control_every
    return {
        "vehicles": n,
        "sim_s": sim,
        "wall_s": wall,
        "cpu_s": cpu,
        "real_time_factor": sim / wall,
        "real_time_factor_cpu": sim / cpu,
        "step_us": wall / (sim * 400) * 1e6,
        "step_cpu_us": cpu / (sim * 400) * 1e6,
        "jsbsim_run_cpu_us_per_step": run_us,
        "read_state_cpu_us_per_call": read_us,
        "controller_cpu_us_per_call": ctl_us,
        "controller_every_steps": every,
        "build_s": build_s,
        "still_flying": ok,
    }


def bench_surrogate(n: int, steps: int) -> dict[str, Any]:
    sur = Surrogate(n)
    rng = np.random.default_rng(0)
    cmd = rng.normal(0.0, 4.0, (n, 3))
    sur.step(20, vel_cmd_ned_mps=cmd)  # warm-up
    wall0, cpu0 = time.perf_counter(), time.process_time()
    done = 0
    while done < steps:
        cmd += rng.normal(0.0, 0.3, (n, 3))
        sur.step(20, vel_cmd_ned_mps=cmd)
        done += 20
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    return {"vehicles": n, "steps": done, "wall_s": wall, "cpu_s": cpu,
            "vehicle_steps_per_s": n * done / wall, "vehicle_steps_per_cpu_s": n * done / cpu}


def run(args: argparse.Namespace) -> int:
    sizes = [int(s) for s in str(args.sizes).split(",") if s.strip()]
    js = bench_jsbsim(args.mission, float(args.sim_s))
    par = bench_parallel(args.mission, float(args.sim_s), int(args.workers)) if args.workers > 1 else None
    sur = [bench_surrogate(n, int(args.surrogate_steps)) for n in sizes]
    if args.json:
        print(json.dumps({"jsbsim": js, "parallel": par, "surrogate": sur}, indent=2))
        return 0
    print(f"JSBSim swarm, {js['vehicles']} vehicles at 400 Hz with the flight controller:")
    print(f"  {js['sim_s']:.0f} s sim in {js['wall_s']:.2f} s wall ({js['cpu_s']:.2f} s CPU): "
          f"{js['real_time_factor']:.1f}x real time ({js['real_time_factor_cpu']:.1f}x per CPU second); goal >= 20x")
    e = js["controller_every_steps"]
    print(f"  per 2.5 ms step {js['step_us']:.0f} us wall, {js['step_cpu_us']:.0f} us CPU, of which JSBSim's run() "
          f"{js['jsbsim_run_cpu_us_per_step']:.0f} us; every {e} steps: state read "
          f"{js['read_state_cpu_us_per_call']:.0f} us, controller {js['controller_cpu_us_per_call']:.0f} us (CPU)")
    print(f"  (building the {js['vehicles']} FDMs took {js['build_s']:.2f} s; still flying: {js['still_flying']})")
    if par is not None:
        print(f"  split over {par['workers']} worker processes: {par['sim_s']:.0f} s sim in {par['wall_s']:.2f} s wall: "
              f"{par['real_time_factor']:.1f}x real time (needs {par['workers']} free cores to pay off)")
    print("Surrogate (numpy), 400 Hz with the same controller:")
    for s in sur:
        print(f"  {s['vehicles']:>6} vehicles: {s['vehicle_steps_per_s'] / 1e6:.2f} M vehicle-steps/s "
              f"({s['vehicle_steps_per_cpu_s'] / 1e6:.2f} M per CPU second)")
    print("  goal > 1 M vehicle-steps/s at 4096")
    return 0
