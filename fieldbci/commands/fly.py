"""`fieldbci fly MISSION`: a field trial through the full SITL stack, live, then its score.

Ctrl-C lands the swarm, closes the log and exits 130 (SIGTERM the same, exit 143, the
shell's 128 + signal); a second signal stops at once. A vehicle process that dies mid-trial
is reported as it happens and the trial exits 1.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import sys
from pathlib import Path
from typing import Any

from fieldbci.commands import args as args_
from fieldbci.errors import FieldbciError


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("fly", help="fly a mission as a field trial (shim vehicles + MAVSDK controllers)")
    add_fly_arguments(p)
    p.set_defaults(func=run)


def add_fly_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", metavar="MISSION", help="mission YAML file")
    p.add_argument("--policy", default="expert",
                   help="follower policy: a checkpoint (.pt) from `fieldbci train`, 'expert' (privileged, "
                        "ground truth) or 'expert-telemetry' (default: expert)")
    p.add_argument("--speed", type=float, default=5.0, help="sim time per wall time, 0.1..20 (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the vehicles' sensors and the radio (default 0)")
    p.add_argument("--log", metavar="PATH", help="MCAP log path (default: flightlogs/fly-<mission>-<time>.mcap)")
    p.add_argument("--base-port", type=int, default=14540, help="UDP port of vehicle 0; vehicle k on +k (default 14540)")
    p.add_argument("--allow-other-mission", action="store_true",
                   help="fly a checkpoint trained on another mission (same swarm size)")
    p.add_argument("--vehicles", choices=("process", "thread"), default="process",
                   help="run the shim vehicles in a child process (default) or a thread of this one")
    p.add_argument("--json", action="store_true", help="print the result and score as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no live progress line")


async def fly(args: argparse.Namespace) -> int:
    from fieldbci.api import Trial, load_mission
    from fieldbci.trial.report import score_table
    from fieldbci.trial.trial import default_log_path

    mission = load_mission(args.mission)
    log_path = Path(args.log) if args.log else default_log_path(mission)
    tty = sys.stderr.isatty()

    def progress(p: Any) -> None:
        if args.quiet:
            return
        if tty:
            print("\r" + p.line() + "\033[K", end="", file=sys.stderr, flush=True)
        else:
            print(p.line(), file=sys.stderr, flush=True)

    trial = Trial(mission, policy=args.policy, speed=args.speed, seed=args.seed, log_path=log_path,
                  base_port=args.base_port, progress=progress,
                  allow_other_mission=getattr(args, "allow_other_mission", False),
                  vehicles=getattr(args, "vehicles", "process"), progress_period_s=0.5 if tty else 1.0,
                  notify=_notify)
    loop = asyncio.get_running_loop()
    main_task = asyncio.current_task()
    interrupts = 0
    _SIGNALLED.clear()

    def on_signal(signum: int) -> None:
        nonlocal interrupts
        interrupts += 1
        _SIGNALLED.append(signum)
        if interrupts == 1:
            name = signal.Signals(signum).name
            print(f"\nfieldbci fly: interrupted ({name}): landing the swarm (again to stop at once)",
                  file=sys.stderr, flush=True)
            trial.abort(f"interrupted ({name})")
        elif main_task is not None:
            main_task.cancel()

    loop.add_signal_handler(signal.SIGINT, on_signal, signal.SIGINT)
    loop.add_signal_handler(signal.SIGTERM, on_signal, signal.SIGTERM)
    try:
        async with trial:
            result = await trial.run()
    finally:
        loop.remove_signal_handler(signal.SIGINT)
        loop.remove_signal_handler(signal.SIGTERM)
    if tty and not args.quiet:
        print(file=sys.stderr)
    if args.json:
        print(json.dumps({"result": result.summary(), "score": result.score}, indent=2, default=str))
    else:
        for f in result.failures:
            print(f"vehicle {f.k}: {f.kind}: {f.message} (at sim {f.t_ns / 1e9:.1f} s)")
        print(f"flew {result.sim_s:.1f} s of sim time in {result.wall_s:.1f} s "
              f"({result.realtime_factor:.1f}x); landed: {[k for k, v in result.landed.items() if v]}")
        if result.score is not None:
            print(score_table(result.score))
        print(f"log: {result.log_path}")
    if result.vehicles_died:
        return 1
    if result.aborted and _SIGNALLED:
        return 128 + _SIGNALLED[0]
    return 0 if result.completed else 1


_SIGNALLED: list[int] = []  # signals received during this process's trial, first first


def _notify(message: str) -> None:
    """What the trial reports as it happens (a dead vehicle process), on its own line."""
    print(f"\nfieldbci fly: {message}", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    args_.check_speed(args.speed)  # the same range and words as `sitl`
    args_.check_base_port(args.base_port)
    try:
        return asyncio.run(fly(args))
    except asyncio.CancelledError:
        print("fieldbci fly: stopped", file=sys.stderr)
        return 128 + (_SIGNALLED[0] if _SIGNALLED else signal.SIGINT)
    except OSError as exc:
        raise FieldbciError(f"fly: {exc}") from None
