"""`fieldbci demo`: what `make demo` runs: spiral_5 through the full SITL stack, scored, plotted.

Flies `missions/spiral_5.yaml` with the shipped 5-follower BCI checkpoint `missions/policies/bci_5.pt`
(trained on the `spiral_5` mission family)
(or, if this checkout has none, says so and flies the privileged expert), then prints the
score and where the log and the plots are.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from pathlib import Path
from typing import Any

from fieldbci.commands.fly import FlyOptions, fly


def _missions_dir() -> Path:
    """`missions/` of the working directory (docker, a checkout), else of the source tree."""
    here = Path.cwd() / "missions"
    return here if (here / "spiral_5.yaml").is_file() else Path(__file__).resolve().parents[2] / "missions"


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("demo", help="fly the embedded default: spiral_5 with the shipped BCI policy")
    p.add_argument("--speed", type=float, default=5.0, help="sim time per wall time (default 5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", metavar="DIR", default="flightlogs", help="where the log and plots go (default flightlogs)")
    p.add_argument("--base-port", type=int, default=14540, help="UDP port of vehicle 0 (default 14540; 0: the OS chooses)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    missions = _missions_dir()
    demo_mission = missions / "spiral_5.yaml"
    demo_policy = missions / "policies" / "bci_5.pt"
    if demo_policy.is_file():
        policy = str(demo_policy)
        print(f"demo: flying {demo_mission} with the shipped BCI policy {demo_policy}")
    else:
        policy = "expert"
        print(f"demo: no shipped checkpoint at {demo_policy}: flying {demo_mission} with the "
              "privileged expert instead")
    out = Path(args.out)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    log_path = out / f"demo-spiral5-{stamp}.mcap"
    opts = FlyOptions(mission=str(demo_mission), policy=policy, speed=args.speed, seed=args.seed,
                      log=str(log_path), base_port=args.base_port)
    try:
        rc = asyncio.run(fly(opts))
    except asyncio.CancelledError:
        return 130
    if log_path.is_file() and rc in (0, 1):
        from fieldbci.scoring.plots import plot_trial
        from fieldbci.scoring.trial import score_data
        from fieldbci.telemetry import read_log

        data = read_log(log_path)
        scores, series = score_data(data, with_series=True)
        plot_dir = out / f"demo-spiral5-{stamp}-plots"
        if series is not None and data.mission is not None:
            written = plot_trial(series, data.mission, scores, plot_dir)
            print(f"plots: {plot_dir}/ ({len(written)} PNG files)")
        print(f"open the log in Foxglove, or: fieldbci log info {log_path}")
    sys.stdout.flush()
    return rc
