"""Sim-to-SITL gap: one checkpoint flown headless and through the full SITL stack, over seeds.

For every seed the same checkpoint flies the mission twice with `fieldbci.trial.compare`:
headless on JSBSim in-process (`fieldbci eval`'s path) and through shim vehicles, MAVSDK over
UDP and the async controllers (`fieldbci fly`'s path); both MCAP logs are scored the same
way. One flight is one draw of GPS error, radio fading and timing, so the gap is reported
between the means over the seeds (with 95% CIs), and per seed.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from fieldbci.commands import args as args_
from fieldbci.errors import FieldbciError

REPO_MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mission", default=str(REPO_MISSIONS / "spiral_5.yaml"))
    p.add_argument("--policy", default=str(REPO_MISSIONS / "policies" / "bci_spiral5.pt"),
                   help="checkpoint (or expert)")
    p.add_argument("--seeds", default="0,1,2,3,4", help="comma-separated seeds, one pair of flights each")
    p.add_argument("--speed", type=args_.speed_arg, default=5.0,
                   help="SITL speed (sim time per wall time), 0.1..20, an upper bound in lockstep; max: as fast "
                        "as the machine allows (the SITL side flies in lockstep)")
    p.add_argument("--base-port", type=int, default=16100)
    p.add_argument("--out-dir", default="flightlogs/bench-gap", help="where the MCAP logs go")
    p.add_argument("--json", metavar="PATH", default=None, help="write all figures as JSON")


def _seeds(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise FieldbciError(f"--seeds must be comma-separated integers, got {text!r}") from None
    if not seeds:
        raise FieldbciError("--seeds is empty")
    return seeds


def run(args: argparse.Namespace) -> int:
    from fieldbci.mission import load_mission
    from fieldbci.scoring.aggregate import mean_ci95
    from fieldbci.trial.compare import METRICS, compare_sim_to_sitl, relative_gap
    from fieldbci.trial.trial import resolve_policy

    seeds = _seeds(args.seeds)
    args_.check_speed(args.speed, allow_max=True)  # as `fieldbci fly --speed`
    mission = load_mission(args.mission)
    policy = resolve_policy(args.policy)
    out = Path(args.out_dir)
    per_seed: list[dict[str, Any]] = []
    for seed in seeds:
        r = compare_sim_to_sitl(mission, policy, seed=seed, out_dir=out / f"seed{seed}", speed=args.speed,
                                base_port=args.base_port)
        per_seed.append({"seed": seed, **r})
        h, s = r["headless"], r["sitl"]
        print(f"seed {seed:<3} " + "  ".join(
            f"{m} {_f(h[m])} / {_f(s[m])}" for m in METRICS) + "   (headless / SITL)", flush=True)
    summary: dict[str, Any] = {}
    for m in METRICS:
        hm = mean_ci95([p["headless"][m] for p in per_seed])
        sm = mean_ci95([p["sitl"][m] for p in per_seed])
        summary[m] = {"headless": hm, "sitl": sm, "relative_gap_of_means": relative_gap(sm["mean"], hm["mean"])}
    print(f"\n{mission.name}, policy {per_seed[0].get('policy_algo')}, {len(seeds)} seeds, SITL at "
          + ("max speed (lockstep)" if math.isinf(args.speed) else f"{args.speed:g}x"))
    print(f"{'metric':<32} {'headless':>18} {'SITL':>18} {'gap':>7}")
    for m, v in summary.items():
        gap = v["relative_gap_of_means"]
        print(f"{m:<32} {_ci(v['headless']):>18} {_ci(v['sitl']):>18} {'-' if gap is None else f'{100 * gap:.1f}%':>7}")
    if args.json:
        Path(args.json).write_text(json.dumps({"mission": mission.name, "policy": args.policy, "speed": args.speed,
                                               "seeds": seeds, "per_seed": per_seed, "summary": summary}, indent=2))
    return 0


def _f(x: Any) -> str:
    return "-" if x is None else f"{float(x):.3f}"


def _ci(v: dict[str, Any]) -> str:
    if v["mean"] is None:
        return "-"
    return f"{v['mean']:.3f}" + (f" +- {v['ci95']:.3f}" if v["ci95"] is not None else "")
