"""`fieldbci sim MISSION`: a headless in-process flight of the whole swarm on JSBSim."""

from __future__ import annotations

import argparse
import datetime as dt
from pathlib import Path
from typing import Any

from fieldbci.errors import FieldbciError
from fieldbci.mission import load_mission

FOLLOWERS = ("expert", "expert-telemetry", "hover")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "sim", help="fly a mission headless on JSBSim (expert or hover followers), log it, print the errors",
        description="Fly MISSION headless in this process on JSBSim: takeoff, assembly, the guided "
        "spiral with hovers, landing. Prints each vehicle's tracking error and the minimum separation.",
    )
    p.add_argument("mission", metavar="MISSION", help="mission YAML file, a directory of missions (every *.yaml "
                   "flown, one table row each, mean with 95%% CI) or a family file (--n missions drawn with --seed)")
    p.add_argument("--seed", type=int, default=0, help="RNG seed (radio, sensors, gusts); default 0. Over a "
                   "directory or family: flight k uses seed + k, and a family's missions are drawn with seed")
    p.add_argument("--n", type=int, default=None, metavar="N", help="family only: how many missions (default 10)")
    p.add_argument("--json", metavar="PATH", default=None, help="directory or family: write the table as JSON")
    p.add_argument("--followers", choices=FOLLOWERS, default="expert",
                   help="expert: privileged reference; expert-telemetry: expert on noisy GPS; "
                   "hover: holds position (a deliberately bad follower)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--log", metavar="PATH", help="write the MCAP flight log here")
    where.add_argument("--log-dir", metavar="DIR", help="write a timestamped MCAP log in DIR (default flightlogs/)")
    where.add_argument("--no-log", action="store_true", help="do not write a flight log")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="one mission: split its JSBSim vehicles over N processes (same flight; faster with N "
                   "free cores); a directory or family: fly N missions at a time, one process each")
    p.add_argument("--max-sim-s", type=float, default=None, metavar="S", help="stop after S seconds of sim time")
    p.set_defaults(func=run)


def _log_path(args: argparse.Namespace, mission_name: str) -> Path | None:
    if args.no_log:
        return None
    if args.log:
        return Path(args.log)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path(args.log_dir or "flightlogs") / f"sim-{mission_name}-{args.followers}-seed{args.seed}-{stamp}.mcap"


def run_many(args: argparse.Namespace) -> int:
    from fieldbci.commands.batch import resolve, run_batch

    if args.log:
        raise FieldbciError("--log names one file; over a directory or family use --log-dir DIR (or --no-log)")
    if args.max_sim_s is not None and not args.max_sim_s > 0:
        raise FieldbciError(f"--max-sim-s must be > 0, got {args.max_sim_s}")
    mset = resolve(args.mission, n=args.n, seed=args.seed)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    log_dir = None if args.no_log else Path(args.log_dir or "flightlogs") / f"sim-{mset.label}-{args.followers}-{stamp}"
    heading = f"{args.mission}: {len(mset.missions)} missions, followers {args.followers}, seeds {args.seed}.."
    heading += f"{args.seed + len(mset.missions) - 1}, {min(args.workers, len(mset.missions))} workers"
    return run_batch(mset, follower=args.followers, seed=args.seed, runs=1, workers=args.workers, log_dir=log_dir,
                     max_sim_s=args.max_sim_s, json_path=args.json, source_kind="sim", heading=heading)


def run(args: argparse.Namespace) -> int:
    from fieldbci.commands.batch import input_kind

    if input_kind(args.mission) != "mission":
        return run_many(args)
    if args.n is not None or args.json is not None:
        raise FieldbciError("--n and --json are for a directory or a family file, not one mission")
    mission = load_mission(args.mission)
    if args.max_sim_s is not None and not args.max_sim_s > 0:
        raise FieldbciError(f"--max-sim-s must be > 0, got {args.max_sim_s}")
    if not 1 <= args.workers <= mission.n_vehicles:
        raise FieldbciError(f"--workers must be 1..{mission.n_vehicles} (the mission's vehicles), got {args.workers}")
    path = _log_path(args, mission.name)
    if path is not None and path.exists() and path.is_dir():
        raise FieldbciError(f"--log {path}: is a directory; give a file name (or use --log-dir)")
    from fieldbci.headless.runner import run_headless

    flog = None
    if path is not None:
        from fieldbci.telemetry import FlightLog

        flog = FlightLog.create(path, mission=mission, seed=args.seed, speed=0.0, source="sim",
                                policy_algo=args.followers, policy_sha256="")
    try:
        result = run_headless(mission, follower_policy=args.followers, seed=args.seed, log=flog,
                              max_sim_s=args.max_sim_s, workers=args.workers)
    finally:
        if flog is not None:
            flog.close()
    print(f"{mission.source}: {mission.name}, {mission.n_followers} followers ({args.followers}), seed {args.seed}")
    for line in result.summary_lines():
        print(line)
    if path is not None:
        print(f"log: {path}")
    return 0 if result.completed else 1
