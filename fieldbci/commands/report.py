"""`fieldbci report training CKPT...`: training curves of checkpoints from their headers."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("report", help="reports from checkpoints (training curves)")
    sub = p.add_subparsers(dest="report_command", metavar="WHAT", required=True)
    t = sub.add_parser("training", help="normalized reward (and discriminator accuracy) over training",
                       description="Plot the training history that each checkpoint's header holds: the "
                       "normalized reward of the periodic evaluations over environment steps and, for "
                       "adversarial algorithms, the discriminator accuracy; one line per checkpoint.")
    t.add_argument("checkpoints", nargs="+", metavar="CKPT", help="checkpoints from `fieldbci train`")
    t.add_argument("--out", metavar="DIR", default="docs/figures/training", help="where the figures go")
    t.set_defaults(func=run_training)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def run_training(args: argparse.Namespace) -> int:
    from fieldbci.scoring.training import plot_training, read_curve

    curves = [read_curve(c) for c in args.checkpoints]
    for c in curves:
        final = "-" if c.final_reward is None else f"{c.final_reward:.4f}"
        wall = "-" if c.train_wall_s is None else f"{c.train_wall_s:.0f} s"
        print(f"{c.label}: {c.n_followers} followers, {len(c.eval_steps)} evaluations, final reward {final}, "
              f"trained in {wall}")
    for p in plot_training(curves, Path(args.out)):
        print(p)
    return 0
