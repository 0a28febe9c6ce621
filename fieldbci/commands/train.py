"""`fieldbci train MISSION --algo ALGO --out CKPT`: train a follower policy in the formation env."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from typing import Any

from fieldbci.errors import FieldbciError
from fieldbci.learning.env import EnvConfig

ALGOS = ("bci", "magail", "ilpo", "bc", "bc_rnn")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("train", help="train a follower policy (bci, magail, ilpo, bc, bc_rnn)")
    p.add_argument("mission", metavar="MISSION",
                   help="mission YAML, a directory of mission YAMLs, or a mission family file (one swarm size);"
                        " over several missions every episode draws one")
    p.add_argument("--family-missions", type=int, default=50, metavar="N",
                   help="missions to draw from a family file (default 50)")
    p.add_argument("--family-seed", type=int, default=0, metavar="S", help="seed of those draws (default 0)")
    p.add_argument("--algo", required=True, choices=ALGOS)
    p.add_argument("--steps", type=int, default=200_000, help="environment steps budget (default 200000)")
    p.add_argument("--seed", type=int, default=0)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--demos", metavar="PATH", help="demonstrations .npz (from `fieldbci demos`)")
    src.add_argument("--demo-episodes", type=int, default=50, help="record this many expert episodes (default 50)")
    p.add_argument("--demo-noise", type=float, default=0.0,
                   help="std (m/s) of DART noise on the expert's executed action when recording demos: Gauss-Markov, 1 s correlation time (labels clean)")
    p.add_argument("--envs", type=int, default=EnvConfig.n_envs, help="parallel training environments")
    p.add_argument("--horizon", type=int, default=EnvConfig.horizon_steps, help="control steps per episode")
    p.add_argument("--extra-loss", type=float, default=0.0,
                   help="extra independent broadcast loss probability, on top of the mission's radio.extra_loss (docs/radio.md)")
    p.add_argument("--obs", choices=("engineered", "raw", "plan", "plan_cmd"), default="engineered",
                   help="observation layout, stored in the checkpoint (raw: the broadcast as delivered, no dead-reckoning, command or phase; plan: the master predicted along the mission's flight plan; plan_cmd: its command and phase predicted too)")
    p.add_argument("--expert", choices=("truth", "telemetry"), default="truth",
                   help="what the demonstrating expert flies by: the world's truth (default) or the vehicles' own position estimates, as expert-telemetry")
    p.add_argument("--blackout-rate", type=float, default=0.0, metavar="HZ",
                   help="per link, the rate (1/s) of training blackouts: the follower hears nothing for 1 to 6 s (default 0)")
    p.add_argument("--far-start", type=float, default=0.0, metavar="FRACTION",
                   help="fraction of followers that start an episode far off their slot (recovery starts; default 0)")
    p.add_argument("--far-start-max-m", type=float, default=EnvConfig.far_start_max_m, metavar="M",
                   help=f"largest distance of such a start from the slot (m, default {EnvConfig.far_start_max_m:g})")
    p.add_argument("--config", metavar="JSON", default="{}", help='algorithm overrides, e.g. \'{"lr": 3e-4}\'')
    p.add_argument("--eval-every", type=int, default=5, help="evaluate every N iterations (0: only at the end)")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--out", required=True, metavar="CKPT", help="checkpoint path to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # torch loads here, not when the CLI's parser is built: every other command starts faster.
    from fieldbci.learning.demos import Demos
    from fieldbci.learning.envelope import describe
    from fieldbci.learning.mission_set import load_training_missions, set_sha256
    from fieldbci.learning.train import ProgressBar, TrainOptions, train_and_save

    missions = load_training_missions(args.mission, n_family=args.family_missions, family_seed=args.family_seed)
    mission = missions[0]
    try:
        algo_config = json.loads(args.config)
    except ValueError as exc:
        raise FieldbciError(f"--config is not JSON: {exc}") from None
    if not isinstance(algo_config, dict):
        raise FieldbciError("--config must be a JSON object")
    for name, val in (("--envs", args.envs), ("--horizon", args.horizon), ("--demo-episodes", args.demo_episodes)):
        if val < 1:
            raise FieldbciError(f"{name} must be >= 1, got {val}")
    if not 0.0 <= args.extra_loss <= 1.0:
        raise FieldbciError(f"--extra-loss must be in [0, 1], got {args.extra_loss}")
    if not args.blackout_rate >= 0.0:
        raise FieldbciError(f"--blackout-rate must be >= 0, got {args.blackout_rate}")
    if not 0.0 <= args.far_start <= 1.0:
        raise FieldbciError(f"--far-start must be in [0, 1], got {args.far_start}")
    if not args.far_start_max_m >= 0.0:
        raise FieldbciError(f"--far-start-max-m must be >= 0, got {args.far_start_max_m}")
    demos = Demos.load(args.demos, mission=mission if len(missions) == 1 else None) if args.demos else None
    if demos is not None and demos.mission_sha256 != set_sha256(missions):
        raise FieldbciError(f"--demos {args.demos}: recorded on {demos.meta.get('mission_name', '?')}, not on {args.mission}")
    opts = TrainOptions(
        algo=args.algo, total_env_steps=args.steps, seed=args.seed,
        env=EnvConfig(n_envs=args.envs, horizon_steps=args.horizon, extra_loss_prob=args.extra_loss, obs=args.obs,
                    far_start_fraction=args.far_start, far_start_max_m=args.far_start_max_m,
                    expert_source=args.expert, blackout_rate_hz=args.blackout_rate),
        demo_episodes=args.demo_episodes, demo_noise_mps=args.demo_noise, algo_config=algo_config, eval_every_iters=args.eval_every,
        threads=args.threads,
    )
    bar = ProgressBar(args.steps)
    command = "fieldbci " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    res = train_and_save(missions if len(missions) > 1 else mission, opts, args.out, demos=demos, progress=bar, command=command)
    bar.close()
    fin = res.header["figures"]["final_eval"]
    print(
        f"{args.out}: {args.algo} on {res.header['mission_name']}, {int(res.history[-1]['env_steps']) if res.history else 0} env steps"
        f" in {res.wall_s:.1f} s; eval normalized reward {fin['normalized_reward']:.3f},"
        f" slot error {fin['slot_error_m']:.2f} m"
    )
    print("trained envelope: " + "\n".join(describe(res.header["envelope"])))
    return 0
