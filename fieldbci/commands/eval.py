"""`fieldbci eval MISSION --policy CKPT`: fly headless episodes on JSBSim, log to MCAP, score them."""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
from pathlib import Path
from typing import Any

from fieldbci.errors import FieldbciError
from fieldbci.mission import load_mission


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("eval", help="evaluate a policy checkpoint on JSBSim (headless), logged and scored")
    p.add_argument("mission", metavar="MISSION", help="mission YAML file, a directory of missions or a family "
                   "file (--n missions drawn with --seed): one table row per flight, mean with 95%% CI")
    p.add_argument("--policy", required=True, metavar="CKPT", help="checkpoint from `fieldbci train`")
    p.add_argument("--runs", type=int, default=None,
                   help="independent runs per mission (default 5 for one mission, 1 over a directory or family)")
    p.add_argument("--n", type=int, default=None, metavar="N", help="family only: how many missions (default 10)")
    p.add_argument("--workers", type=int, default=1, metavar="W",
                   help="directory or family: fly W missions at a time, one process each (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first run; run k uses seed + k")
    p.add_argument("--log-dir", metavar="DIR", default=None, help="where the MCAP logs go (default flightlogs/eval-<time>)")
    p.add_argument("--max-sim-s", type=float, default=None, help="stop a run after this much sim time")
    p.add_argument("--json", metavar="PATH", default=None, help="also write the scores as JSON")
    p.add_argument("--allow-other-mission", action="store_true",
                   help="fly a checkpoint on a mission outside what it can fly (another swarm size, an unknown slot,"
                        " or, for a checkpoint without a trained envelope, any mission but its own)")
    p.set_defaults(func=run)


def evaluate_checkpoint(
    mission_path: str, policy_path: str, *, runs: int, seed: int, log_dir: Path,
    max_sim_s: float | None = None, allow_other_mission: bool = False,
) -> dict[str, Any]:
    """Fly `runs` headless trials with the checkpoint's policy; returns `score_logs` output
    plus the log paths (`"logs"`) and wall times (`"wall_s"`)."""
    mission = load_mission(mission_path)
    if runs < 1:
        raise FieldbciError(f"--runs must be >= 1, got {runs}")
    from fieldbci.learning.envelope import check_policy_for_mission
    from fieldbci.learning.policy import load_policy

    policy = load_policy(policy_path)
    # Inside the trained envelope: no flag; outside a range: a warning; another swarm size or
    # an unknown slot: refused (naming --allow-other-mission).
    for warning in check_policy_for_mission(policy.header, mission, allow_other_mission=allow_other_mission,
                                            source=f"checkpoint {policy_path}"):
        print(f"warning: checkpoint {policy_path}: {warning}", file=sys.stderr)
    # Imported here: the JSBSim stack is heavy and not needed to reject a bad checkpoint.
    from fieldbci.headless.runner import run_headless
    from fieldbci.scoring import score_logs
    from fieldbci.telemetry import FlightLog

    log_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    walls: list[float] = []
    for k in range(runs):
        s = seed + k
        path = log_dir / f"{mission.name}-{policy.algo}-seed{s}.mcap"
        log = FlightLog.create(
            path, mission=mission, seed=s, speed=0.0, source="eval", policy_algo=policy.algo,
            policy_sha256=policy.sha256,
        )
        t0 = time.perf_counter()
        try:
            run_headless(mission, follower_policy=policy, seed=s, log=log, max_sim_s=max_sim_s)
        finally:
            log.close()
        walls.append(time.perf_counter() - t0)
        paths.append(path)
    scores = score_logs(paths)
    scores["logs"] = [str(p) for p in paths]
    scores["wall_s"] = walls
    return scores


def run_many(args: argparse.Namespace) -> int:
    """A directory or family: every mission flown with the checkpoint, one row per flight.

    The checkpoint's mission hash is not checked (these are other missions by design); its
    follower count must match every mission's, checked before anything flies.
    """
    from fieldbci.commands.batch import resolve, run_batch
    from fieldbci.learning.policy import load_policy

    runs = 1 if args.runs is None else args.runs
    if runs < 1:
        raise FieldbciError(f"--runs must be >= 1, got {runs}")
    if args.max_sim_s is not None and not args.max_sim_s > 0:
        raise FieldbciError(f"--max-sim-s must be > 0, got {args.max_sim_s}")
    policy = load_policy(args.policy, mission_sha256=None)
    mset = resolve(args.mission, n=args.n, seed=args.seed)
    n_trained = policy.header.get("n_followers")
    if n_trained is not None:
        wrong = [m.name for m in mset.missions if m.n_followers != int(n_trained)]
        if wrong:
            raise FieldbciError(f"checkpoint {args.policy}: trained for {n_trained} followers; "
                                f"{len(wrong)} missions have another count: {', '.join(wrong[:5])}")
    log_dir = Path(args.log_dir) if args.log_dir else Path("flightlogs") / (
        f"eval-{mset.label}-" + _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ"))
    n_flights = runs * len(mset.missions)
    heading = (f"{args.mission}: {len(mset.missions)} missions x {runs} runs, policy {args.policy} ({policy.algo}), "
               f"seeds {args.seed}..{args.seed + n_flights - 1}, {min(args.workers, n_flights)} workers")
    return run_batch(mset, follower=str(args.policy), seed=args.seed, runs=runs, workers=args.workers,
                     log_dir=log_dir, max_sim_s=args.max_sim_s, json_path=args.json, source_kind="eval",
                     heading=heading)


def run(args: argparse.Namespace) -> int:
    from fieldbci.commands.batch import input_kind
    from fieldbci.scoring.aggregate import comparison_table

    if input_kind(args.mission) != "mission":
        return run_many(args)
    if args.n is not None:
        raise FieldbciError("--n is for a family file, not one mission")
    if args.workers != 1:
        raise FieldbciError("--workers is for a directory or a family; one mission's runs fly in this process")

    log_dir = Path(args.log_dir) if args.log_dir else Path("flightlogs") / (
        "eval-" + _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    )
    scores = evaluate_checkpoint(
        args.mission, args.policy, runs=5 if args.runs is None else args.runs, seed=args.seed, log_dir=log_dir,
        max_sim_s=args.max_sim_s, allow_other_mission=args.allow_other_mission,
    )
    print(comparison_table(scores))
    print(f"{len(scores['logs'])} logs in {log_dir}, {sum(scores['wall_s']):.1f} s wall")
    if args.json:
        Path(args.json).write_text(json.dumps(scores, indent=2, default=str))
    return 0
