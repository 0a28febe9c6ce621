"""The training-environment options `fieldbci demos` and `fieldbci train` share (the POMDP's
recovery starts, blackouts and expert), registered and validated in one place."""

from __future__ import annotations

import argparse
from typing import Any

from fieldbci.errors import FieldbciError
from fieldbci.learning.env_config import EnvConfig


def add_env_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--expert", choices=("truth", "telemetry"), default="truth",
                   help="what the demonstrating expert flies by: the world's truth (default) or the vehicles' own position estimates, as expert-telemetry")
    p.add_argument("--blackout-rate", type=float, default=0.0, metavar="HZ",
                   help="per link, the rate (1/s) of training blackouts: the follower hears nothing for 1 to 6 s (default 0)")
    p.add_argument("--start-blackout", type=float, default=0.0, metavar="FRACTION",
                   help="fraction of followers whose link goes deaf for 1 to 6 s right after the first broadcast of an episode, "
                        "which starts with the master leaving from rest as at a mission's go (default 0)")
    p.add_argument("--far-start", type=float, default=0.0, metavar="FRACTION",
                   help="fraction of followers that start an episode far off their slot (recovery starts; default 0)")
    p.add_argument("--far-start-max-m", type=float, default=EnvConfig.far_start_max_m, metavar="M",
                   help=f"largest distance of such a start from the slot (m, default {EnvConfig.far_start_max_m:g})")


def env_config(args: argparse.Namespace, **fields: Any) -> EnvConfig:
    """The `EnvConfig` of these options plus `fields`; a bad value is a FieldbciError naming the flag."""
    if not 0.0 <= args.extra_loss <= 1.0:
        raise FieldbciError(f"--extra-loss must be in [0, 1], got {args.extra_loss}")
    if not args.blackout_rate >= 0.0:
        raise FieldbciError(f"--blackout-rate must be >= 0, got {args.blackout_rate}")
    if not 0.0 <= args.start_blackout <= 1.0:
        raise FieldbciError(f"--start-blackout must be in [0, 1], got {args.start_blackout}")
    if not 0.0 <= args.far_start <= 1.0:
        raise FieldbciError(f"--far-start must be in [0, 1], got {args.far_start}")
    if not args.far_start_max_m >= 0.0:
        raise FieldbciError(f"--far-start-max-m must be >= 0, got {args.far_start_max_m}")
    return EnvConfig(extra_loss_prob=args.extra_loss, far_start_fraction=args.far_start,
                     far_start_max_m=args.far_start_max_m, expert_source=args.expert,
                     blackout_rate_hz=args.blackout_rate, start_blackout_fraction=args.start_blackout, **fields)
