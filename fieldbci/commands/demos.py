"""`fieldbci demos MISSION|DIR|FAMILY --episodes N --out PATH`: record the privileged expert's
demonstrations, on one mission or spread round-robin over a training pool (a directory of
missions, or missions drawn from a family file) exactly as `fieldbci train` would read it, so
the file fits `fieldbci train SAME_POOL --demos PATH`."""

from __future__ import annotations

import argparse
import time
from typing import Any

from fieldbci.commands.env_options import add_env_options, env_config
from fieldbci.learning.env import EnvConfig
from fieldbci.learning.mission_set import DEFAULT_FAMILY_MISSIONS


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("demos", help="record expert demonstrations (observation, expert action) to .npz")
    p.add_argument("mission", metavar="MISSION",
                   help="mission YAML, a directory of mission YAMLs, or a mission family file (as fieldbci train)")
    p.add_argument("--family-missions", type=int, default=DEFAULT_FAMILY_MISSIONS, metavar="N",
                   help=f"missions to draw from a family file (default {DEFAULT_FAMILY_MISSIONS})")
    p.add_argument("--family-seed", type=int, default=0, metavar="S", help="seed of those draws (default 0)")
    p.add_argument("--episodes", type=int, default=50, help="episodes to record (default 50)")
    p.add_argument("--horizon", type=int, default=EnvConfig.horizon_steps, help="control steps per episode")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--extra-loss", type=float, default=0.0,
                   help="extra independent broadcast loss probability, on top of the mission's radio.extra_loss (docs/radio.md)")
    p.add_argument("--noise", type=float, default=0.0,
                   help="std (m/s) of DART noise on the executed action, Gauss-Markov with a 1 s correlation time; labels stay clean")
    p.add_argument("--obs", choices=("engineered", "raw", "plan", "plan_cmd"), default="engineered", help="observation layout to record")
    add_env_options(p)
    p.add_argument("--out", required=True, help="output .npz path")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fieldbci.errors import FieldbciError
    from fieldbci.learning.mission_set import load_training_missions, record_set_demos

    missions = load_training_missions(args.mission, n_family=args.family_missions, family_seed=args.family_seed)
    if args.horizon < 1:
        raise FieldbciError(f"--horizon must be >= 1, got {args.horizon}")
    t0 = time.perf_counter()
    cfg = env_config(args, horizon_steps=args.horizon, obs=args.obs)
    demos = record_set_demos(missions, args.episodes, env_config=cfg, seed=args.seed, noise_std_mps=args.noise)
    path = demos.save(args.out)
    over = "" if len(missions) == 1 else f" over {len(missions)} missions"
    print(
        f"{path}: {demos.n_sequences} sequences ({args.episodes} episodes x {missions[0].n_followers} followers{over})"
        f" x {demos.horizon_steps} steps, expert imitation hit {demos.meta['expert_imitation_hit']:.3f},"
        f" slot error {demos.meta['expert_slot_error_m']:.2f} m, {time.perf_counter() - t0:.1f} s"
    )
    return 0
