"""`fieldbci demos MISSION --episodes N --out PATH`: record the privileged expert's demonstrations."""

from __future__ import annotations

import argparse
import time
from typing import Any

from fieldbci.learning.demos import generate_demos
from fieldbci.learning.env import EnvConfig
from fieldbci.mission import load_mission


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("demos", help="record expert demonstrations (observation, expert action) to .npz")
    p.add_argument("mission", metavar="MISSION", help="mission YAML file")
    p.add_argument("--episodes", type=int, default=50, help="episodes to record (default 50)")
    p.add_argument("--horizon", type=int, default=EnvConfig.horizon_steps, help="control steps per episode")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--extra-loss", type=float, default=0.0,
                   help="extra independent broadcast loss probability, on top of the mission's radio.extra_loss (docs/radio.md)")
    p.add_argument("--noise", type=float, default=0.0,
                   help="std (m/s) of DART noise on the executed action, Gauss-Markov with a 1 s correlation time; labels stay clean")
    p.add_argument("--obs", choices=("engineered", "raw"), default="engineered", help="observation layout to record")
    p.add_argument("--out", required=True, help="output .npz path")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fieldbci.errors import FieldbciError

    mission = load_mission(args.mission)
    if args.horizon < 1:
        raise FieldbciError(f"--horizon must be >= 1, got {args.horizon}")
    if not 0.0 <= args.extra_loss <= 1.0:
        raise FieldbciError(f"--extra-loss must be in [0, 1], got {args.extra_loss}")
    t0 = time.perf_counter()
    cfg = EnvConfig(horizon_steps=args.horizon, extra_loss_prob=args.extra_loss, obs=args.obs)
    demos = generate_demos(mission, args.episodes, env_config=cfg, seed=args.seed, noise_std_mps=args.noise)
    path = demos.save(args.out)
    print(
        f"{path}: {demos.n_sequences} sequences ({args.episodes} episodes x {mission.n_followers} followers)"
        f" x {demos.horizon_steps} steps, expert imitation hit {demos.meta['expert_imitation_hit']:.3f},"
        f" slot error {demos.meta['expert_slot_error_m']:.2f} m, {time.perf_counter() - t0:.1f} s"
    )
    return 0
