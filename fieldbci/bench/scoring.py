"""Flight-log write overhead per message and the time to read and score 9-vehicle logs.

Writing: the producer-side CPU cost of each `FlightLog` call (what the 400 Hz world and the
controllers pay, thread CPU time so waits for the GIL do not count) and the writer thread's
CPU per message. Scoring: synthetic 9-vehicle logs
(spiral_8) at the default rates (truth 50 Hz, setpoints and policy 20 Hz, radio 10 Hz x 8
links, location 5 Hz, scene 2 Hz) of 2.5, 5 and 10 minutes, read and scored; the goal is
under 2 s for 10 minutes, linear in log size. Wall and CPU time are both reported: on a
shared machine the CPU time is the steadier figure.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from fieldbci.mission import load_mission
from fieldbci.scoring.trial import score_data
from fieldbci.telemetry import FlightLog, read_log
from fieldbci.telemetry.synthetic import SyntheticConfig, write_synthetic_trial

REPO = Path(__file__).resolve().parents[2]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--minutes", default="2.5,5,10", help="log lengths to score, comma separated (default 2.5,5,10)")
    p.add_argument("--write-ticks", type=int, default=3000, help="50 Hz ticks for the write benchmark (default 3000)")
    p.add_argument("--mission", default=str(REPO / "missions" / "spiral_8.yaml"), help="mission (default spiral_8: 9 vehicles)")
    p.add_argument("--keep", metavar="DIR", help="keep the generated logs in DIR")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")


def bench_write(mission_path: str, ticks: int, out_dir: Path) -> dict[str, Any]:
    mission = load_mission(mission_path)
    n = mission.n_vehicles
    rng = np.random.default_rng(0)
    states = [
        SimpleNamespace(
            pos_ned_m=rng.normal(size=(n, 3)), vel_ned_mps=rng.normal(size=(n, 3)), rpy_rad=rng.normal(size=(n, 3)),
            rates_frd_radps=rng.normal(size=(n, 3)), motor_cmd=rng.uniform(size=(n, 4)),
            propulsion_power_w=rng.uniform(100, 200, n), on_ground=np.zeros(n, dtype=bool),
            geodetic=rng.normal(size=(n, 3)) + [47.0, 8.0, 500.0],
        )
        for _ in range(16)
    ]
    vel = rng.normal(size=3)
    path = out_dir / "write_bench.mcap"
    t_open = time.perf_counter()
    log = FlightLog.create(path, mission=mission, seed=0, source="bench")
    truth_s = setpoint_s = policy_s = radio_s = 0.0
    n_truth = n_sp = n_pol = n_radio = 0
    for i in range(ticks):
        t = i * 20_000_000
        st = states[i % len(states)]
        c0 = time.thread_time()
        for k in range(n):
            log.truth(t, k, st)
        c1 = time.thread_time()
        truth_s += c1 - c0
        n_truth += n
        if i % 5 in (0, 2):  # 20 Hz
            c0 = time.thread_time()
            for k in range(n):
                log.setpoint(t, k, vel, yaw_rad=0.1)
            c1 = time.thread_time()
            for k in range(n):
                log.policy(t, k, vel, obs_age_s=0.05, belief_norm=1.0, compute_cycles=4.096e6)
            c2 = time.thread_time()
            setpoint_s += c1 - c0
            policy_s += c2 - c1
            n_sp += n
            n_pol += n
        if i % 5 == 0:  # 10 Hz
            c0 = time.thread_time()
            for r in range(1, n):
                log.radio(t, 0, r, distance_m=3.0, sinr_db=12.0, delivered=True, delay_s=6e-4, bits=2048, energy_j=5e-5)
            radio_s += time.thread_time() - c0
            n_radio += n - 1
    t_produced = time.perf_counter()
    log.close()
    t_closed = time.perf_counter()
    written = log.messages_written
    return {
        "producer_us_per_message": {
            "truth": 1e6 * truth_s / n_truth, "setpoint": 1e6 * setpoint_s / n_sp,
            "policy": 1e6 * policy_s / n_pol, "radio": 1e6 * radio_s / n_radio,
        },
        "messages_written": written,
        "sim_s": ticks / 50,
        "writer_us_per_message": 1e6 * (t_closed - t_open) / written,
        "writer_cpu_us_per_message": 1e6 * log.writer_cpu_s / written,
        "drain_after_producer_s": t_closed - t_produced,
        "bytes": path.stat().st_size,
    }


def bench_score(mission_path: str, minutes: list[float], out_dir: Path) -> list[dict[str, Any]]:
    mission = load_mission(mission_path)
    rows = []
    for m in minutes:
        path = out_dir / f"synthetic_{m:g}min.mcap"
        t0 = time.perf_counter()
        n_msgs = write_synthetic_trial(path, mission, SyntheticConfig(duration_s=60.0 * m))
        gen_s = time.perf_counter() - t0
        w0, c0 = time.perf_counter(), time.process_time()
        data = read_log(path)
        w1, c1 = time.perf_counter(), time.process_time()
        scores, _ = score_data(data)
        w2, c2 = time.perf_counter(), time.process_time()
        rows.append({
            "minutes": m, "messages": n_msgs, "bytes": path.stat().st_size, "generate_s": gen_s,
            "read_wall_s": w1 - w0, "score_wall_s": w2 - w1, "total_wall_s": w2 - w0,
            "read_cpu_s": c1 - c0, "total_cpu_s": c2 - c0, "cpu_s_per_minute": (c2 - c0) / m,
            # A log of a fixed length ends mid-mission, so the scorer calls it incomplete and
            # keeps its figures under `flown`: the bench reports those, and says so.
            "complete": bool(scores.get("complete", True)),
            "normalized_reward": (scores["normalized_reward"] if scores.get("complete", True)
                                  else scores["flown"]["normalized_reward"]),
        })
    return rows


def run(args: argparse.Namespace) -> int:
    minutes = [float(x) for x in str(args.minutes).split(",") if x.strip()]
    with tempfile.TemporaryDirectory(prefix="fieldbci-bench-") as tmp:
        out = Path(args.keep) if args.keep else Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        write = bench_write(args.mission, args.write_ticks, out)
        score = bench_score(args.mission, minutes, out)
    if args.json:
        print(json.dumps({"write": write, "score": score}, indent=1))
        return 0
    pu = write["producer_us_per_message"]
    print(f"write ({write['messages_written']} messages, {write['sim_s']:.0f} s sim, 9 vehicles):")
    print("  producer CPU per call: " + ", ".join(f"{k} {v:.1f} us" for k, v in pu.items()))
    print(f"  writer thread: {write['writer_cpu_us_per_message']:.1f} us CPU per message (JSON + zstd + MCAP); "
          f"wall {write['writer_us_per_message']:.1f} us per message from open to close, "
          f"{write['drain_after_producer_s']:.2f} s to drain after the producer stopped, {write['bytes'] / 1e6:.1f} MB")
    print("score (read + score, synthetic 9-vehicle logs at default rates):")
    for r in score:
        print(f"  {r['minutes']:>5g} min  {r['messages']:>8} msgs  {r['bytes'] / 1e6:6.1f} MB  "
              f"wall {r['total_wall_s']:.2f} s (read {r['read_wall_s']:.2f} + score {r['score_wall_s']:.2f})  "
              f"cpu {r['total_cpu_s']:.2f} s = {r['cpu_s_per_minute']:.3f} s/min")
    print("goal: 10 min under 2 s, linear in log size")
    return 0
