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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fieldbci.commands import args as args_
from fieldbci.core.units import ns_to_s
from fieldbci.errors import FieldbciError
from fieldbci.telemetry.live import DEFAULT_ADDRESS, parse_address


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("fly", help="fly a mission as a field trial (shim vehicles + MAVSDK controllers)")
    add_fly_arguments(p)
    p.set_defaults(func=run)


def add_fly_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", metavar="MISSION", help="mission YAML file")
    p.add_argument("--policy", default="expert",
                   help="follower policy: a checkpoint (.pt) from `fieldbci train`, 'expert' (privileged, "
                        "ground truth) or 'expert-telemetry' (default: expert)")
    p.add_argument("--speed", type=args_.speed_arg, default=5.0,
                   help="sim time per wall time, 0.1..20, an upper bound in lockstep; max: as fast as the "
                        "machine allows (lockstep only) (default 5)")
    p.add_argument("--no-lockstep", dest="lockstep", action="store_false",
                   help="let the world run on the wall clock instead of waiting for the controllers "
                        "(the behaviour before lockstep: a busy machine changes the trial)")
    p.add_argument("--seed", type=int, default=0, help="seed of the vehicles' sensors and the radio (default 0)")
    p.add_argument("--log", metavar="PATH", help="MCAP log path (default: flightlogs/fly-<mission>-<time>.mcap)")
    p.add_argument("--base-port", type=int, default=14540, help="UDP port of vehicle 0; vehicle k on +k (default 14540; 0: free ports chosen at start)")
    p.add_argument("--allow-other-mission", action="store_true",
                   help="fly a checkpoint trained on another mission (same swarm size)")
    p.add_argument("--vehicles", choices=("process", "thread"), default="process",
                   help="run the shim vehicles in a child process (default) or a thread of this one")
    p.add_argument("--json", action="store_true", help="print the result and score as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no live progress line")
    p.add_argument("--live", nargs="?", const=DEFAULT_ADDRESS, type=_live_arg, metavar="HOST:PORT",
                   help="stream the trial's topics to the Foxglove app over its WebSocket protocol while it flies "
                        f"(docs/live.md); without a value {DEFAULT_ADDRESS}; port 0: chosen by the OS")


def _live_arg(text: str) -> str:
    """argparse type of --live: checked now (exit 2 before anything starts), kept as written."""
    try:
        parse_address(text, flag="")
    except FieldbciError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix(": ")) from None
    return text


@dataclass(frozen=True)
class FlyOptions:
    """What `fieldbci fly` flies and how it reports (the CLI flags of the same names)."""

    mission: str
    policy: str = "expert"
    speed: float = 5.0
    seed: int = 0
    log: str | None = None  # None: flightlogs/fly-<mission>-<time>.mcap
    base_port: int = 14540  # 0: free ports chosen at start
    allow_other_mission: bool = False
    vehicles: str = "process"
    json: bool = False
    quiet: bool = False
    lockstep: bool = True  # the world waits for the controllers (docs/lockstep.md)
    live: str | None = None  # "HOST:PORT": a Foxglove WebSocket server for the app (docs/live.md)


async def fly(opts: FlyOptions) -> int:
    """Fly one trial, print its progress, result and score; the exit code (0 completed, 1 not, 130 SIGINT)."""
    from fieldbci.api import Trial, load_mission
    from fieldbci.trial.report import score_table
    from fieldbci.trial.trial import default_log_path

    mission = load_mission(opts.mission)
    log_path = Path(opts.log) if opts.log else default_log_path(mission)
    tty = sys.stderr.isatty()

    def progress(p: Any) -> None:
        if opts.quiet:
            return
        if tty:
            print("\r" + p.line() + "\033[K", end="", file=sys.stderr, flush=True)
        else:
            print(p.line(), file=sys.stderr, flush=True)

    trial = Trial(mission, policy=opts.policy, speed=opts.speed, seed=opts.seed, log_path=log_path,
                  base_port=opts.base_port, progress=progress, allow_other_mission=opts.allow_other_mission,
                  vehicles=opts.vehicles, progress_period_s=0.5 if tty else 1.0,
                  notify=_notify, lockstep=opts.lockstep, live=opts.live)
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
            if trial.live is not None:  # the bound port (the OS's choice for port 0) for the app to connect to
                print(f"fieldbci fly: live: Foxglove WebSocket server on {trial.live.url}", file=sys.stderr, flush=True)
            result = await trial.run()
    finally:
        loop.remove_signal_handler(signal.SIGINT)
        loop.remove_signal_handler(signal.SIGTERM)
    if tty and not opts.quiet:
        print(file=sys.stderr)
    if opts.json:
        print(json.dumps({"result": result.summary(), "score": result.score}, indent=2, default=str))
    else:
        for f in result.failures:
            print(f"vehicle {f.k}: {f.kind}: {f.message} (at sim {ns_to_s(f.t_ns):.1f} s)")
        mode = "lockstep" if opts.lockstep else "wall clock"
        print(f"flew {result.sim_s:.1f} s of sim time in {result.wall_s:.1f} s "
              f"({result.realtime_factor:.1f}x achieved, {mode}); landed: {[k for k, v in result.landed.items() if v]}")
        if result.score is not None:
            print(score_table(result.score))
        print(f"log: {result.log_path}")
    if result.vehicles_died:
        return 1
    if result.aborted and _SIGNALLED:
        return 128 + _SIGNALLED[0]
    return 0 if result.completed else 1


def options_from_args(args: argparse.Namespace) -> FlyOptions:
    return FlyOptions(mission=args.mission, policy=args.policy, speed=args.speed, seed=args.seed, log=args.log,
                      base_port=args.base_port, allow_other_mission=args.allow_other_mission,
                      vehicles=args.vehicles, json=args.json, quiet=args.quiet, lockstep=args.lockstep,
                      live=args.live)


_SIGNALLED: list[int] = []  # signals received during this process's trial, first first


def _notify(message: str) -> None:
    """What the trial reports as it happens (a dead vehicle process), on its own line."""
    print(f"\nfieldbci fly: {message}", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    # The same range and words as `sitl`.
    args_.check_speed(args.speed, allow_max=args.lockstep, max_needs="lockstep (drop --no-lockstep)")
    args_.check_base_port(args.base_port)
    try:
        return asyncio.run(fly(options_from_args(args)))
    except asyncio.CancelledError:
        print("fieldbci fly: stopped", file=sys.stderr)
        return 128 + (_SIGNALLED[0] if _SIGNALLED else signal.SIGINT)
    except OSError as exc:
        raise FieldbciError(f"fly: {exc}") from None
