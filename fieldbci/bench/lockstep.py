"""Lockstep: same seed, same trial (spread of repeats against spread across seeds), and a busy machine.

`repeat`: `--runs` trials of one seed and one trial of each of `--seeds`, all in lockstep;
per metric the spread (max - min) of the repeats and across the seeds, and their ratio
(issue 13 asks for at most 0.1; the aim is 0). `--no-lockstep` flies the same without it,
for the figure before.

`busy`: the same seed at `--busy-speed` (default 20) with one CPU-burning process per core
for the whole trial, and at `--idle-speed` (default 2) with the machine left alone; both
must complete with no vehicle out of the trial and no failsafe, and the scores should match
(lockstep: a busy machine gives a slower run, not a different one). Prints the speed each
achieved. Figures on a machine shared with other jobs are noisy in wall time (not in score).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from fieldbci.commands.args import speed_arg
from fieldbci.errors import FieldbciError

METRICS = ("normalized_reward", "mean_position_error_m", "mean_position_error_cruise_m", "completion_time_s",
           "min_separation_m", "energy_per_vehicle_j")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("what", choices=("repeat", "busy", "both"), nargs="?", default="both")
    p.add_argument("--mission", default="missions/tiny.yaml")
    p.add_argument("--policy", default="expert", help="expert, expert-telemetry or a checkpoint")
    p.add_argument("--seed", type=int, default=0, help="the repeated seed (default 0)")
    p.add_argument("--runs", type=int, default=5, help="repeats of --seed (default 5)")
    p.add_argument("--seeds", default="0,1,2,3,4", help="seeds flown once each for the spread across seeds")
    p.add_argument("--speed", type=speed_arg, default=5.0, help="speed of the repeat trials (default 5; max allowed)")
    p.add_argument("--busy-speed", type=speed_arg, default=20.0, help="speed asked on the busy machine (default 20)")
    p.add_argument("--idle-speed", type=speed_arg, default=2.0, help="speed of the idle reference (default 2)")
    p.add_argument("--burners", type=int, default=0, help="CPU-burning processes (default 0: one per core)")
    p.add_argument("--no-lockstep", dest="lockstep", action="store_false", help="fly on the wall clock instead")
    p.add_argument("--out-dir", default="flightlogs/bench-lockstep", help="where the MCAP logs go")
    p.add_argument("--json", metavar="PATH", default=None, help="write all figures as JSON")


def _seeds(text: str) -> list[int]:
    try:
        return [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise FieldbciError(f"--seeds: comma-separated integers, got {text!r}") from None


def fly_once(mission: Any, policy: str, seed: int, speed: float, log_path: Path, lockstep: bool) -> dict[str, Any]:
    """One trial; its score, speed and what went wrong (failures, failsafe events)."""
    from fieldbci.telemetry.reader import read_log
    from fieldbci.trial.trial import Trial

    async def go() -> Any:
        async with Trial(mission, policy=policy, speed=speed, seed=seed, base_port=0, log_path=log_path,
                         lockstep=lockstep) as trial:
            return await trial.run()

    result = asyncio.run(go())
    events = read_log(log_path).topic("/events").messages
    failsafes = [e.get("message", "") for e in events if "failsafe" in str(e.get("kind", ""))]
    score = result.score or {}
    return {"seed": seed, "speed_asked": speed, "speed_achieved": result.realtime_factor, "lockstep": lockstep,
            "completed": result.completed, "failures": [f"{f.k}: {f.kind}: {f.message}" for f in result.failures],
            "failsafes": failsafes, "sim_s": result.sim_s, "wall_s": result.wall_s,
            "clock_slips": result.clock_slips, "missed_ticks": result.missed_ticks,
            **{m: score.get(m) for m in METRICS}}


def spread(rows: list[dict[str, Any]], metric: str) -> float:
    vals = [float(r[metric]) for r in rows if r.get(metric) is not None]
    return max(vals) - min(vals) if vals else math.nan


@contextlib.contextmanager
def burning(n: int) -> Iterator[list[subprocess.Popen[bytes]]]:
    """`n` processes, each spinning one core at 100 % until the block ends."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True:\n    pass"]) for _ in range(n)]
    try:
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def _line(r: dict[str, Any]) -> str:
    return (f"seed {r['seed']}  {r['speed_achieved']:5.2f}x (asked {r['speed_asked']:g})  completed {r['completed']}  "
            f"failures {len(r['failures'])}  failsafes {len(r['failsafes'])}  "
            + "  ".join(f"{m} {r[m]}" for m in METRICS))


def run_repeat(args: argparse.Namespace, mission: Any, out: Path) -> dict[str, Any]:
    repeats = [fly_once(mission, args.policy, args.seed, args.speed, out / f"repeat-{i}.mcap", args.lockstep)
               for i in range(args.runs)]
    for r in repeats:
        print("repeat ", _line(r), flush=True)
    across = [fly_once(mission, args.policy, s, args.speed, out / f"seed-{s}.mcap", args.lockstep)
              for s in _seeds(args.seeds)]
    for r in across:
        print("seed   ", _line(r), flush=True)
    table = {}
    for m in METRICS:
        same, seeds = spread(repeats, m), spread(across, m)
        table[m] = {"same_seed_spread": same, "across_seeds_spread": seeds,
                    "ratio": same / seeds if seeds > 0 else (0.0 if same == 0 else math.inf)}
        print(f"{m:30s} same seed {same:.6g}  across seeds {seeds:.6g}  ratio {table[m]['ratio']:.3g}")
    return {"repeats": repeats, "across_seeds": across, "spreads": table}


def run_busy(args: argparse.Namespace, mission: Any, out: Path) -> dict[str, Any]:
    idle = fly_once(mission, args.policy, args.seed, args.idle_speed, out / "idle.mcap", args.lockstep)
    print("idle   ", _line(idle), flush=True)
    n = args.burners or (os.cpu_count() or 1)
    with burning(n):
        busy = fly_once(mission, args.policy, args.seed, args.busy_speed, out / "busy.mcap", args.lockstep)
    print(f"busy ({n} burners) ", _line(busy), flush=True)
    same = {m: (busy[m] == idle[m]) for m in METRICS}
    ok = busy["completed"] and not busy["failures"] and not busy["failsafes"]
    print(f"busy trial at {args.busy_speed:g}x asked: achieved {busy['speed_achieved']:.2f}x; completed, no vehicle "
          f"out, no failsafe: {ok}; scores equal to the idle {args.idle_speed:g}x trial: {same}")
    return {"idle": idle, "busy": busy, "burners": n, "ok": ok, "equal": same}


def run(args: argparse.Namespace) -> int:
    from fieldbci.mission import load_mission

    mission = load_mission(args.mission)
    out = Path(args.out_dir) if args.out_dir else Path(tempfile.mkdtemp(prefix="bench-lockstep-"))
    out.mkdir(parents=True, exist_ok=True)
    figures: dict[str, Any] = {"mission": args.mission, "policy": args.policy, "lockstep": args.lockstep}
    if args.what in ("repeat", "both"):
        figures["repeat"] = run_repeat(args, mission, out)
    if args.what in ("busy", "both"):
        figures["busy"] = run_busy(args, mission, out)
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2, default=str))
    return 0
