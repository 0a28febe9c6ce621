"""`fieldbci train MISSION --algo ALGO --out CKPT`: train a follower policy in the formation env."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from typing import Any

from fieldbci.commands.env_options import add_env_options, env_config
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
    add_env_options(p)
    p.add_argument("--config", metavar="JSON", default="{}", help='algorithm overrides, e.g. \'{"lr": 3e-4}\'')
    p.add_argument("--eval-every", type=int, default=5, help="evaluate every N iterations (0: only at the end)")
    p.add_argument("--init", metavar="CKPT",
                   help="start from this checkpoint's actor (same algorithm, --obs and swarm size; no warm start of its own),"
                        " e.g. every ablation of BCI from one warm start")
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
    demos = Demos.load(args.demos, mission=mission if len(missions) == 1 else None) if args.demos else None
    if demos is not None and demos.mission_sha256 != set_sha256(missions):
        raise FieldbciError(f"--demos {args.demos}: recorded on {demos.meta.get('mission_name', '?')}, not on {args.mission}")
    opts = TrainOptions(
        algo=args.algo, total_env_steps=args.steps, seed=args.seed,
        env=env_config(args, n_envs=args.envs, horizon_steps=args.horizon, obs=args.obs),
        demo_episodes=args.demo_episodes, demo_noise_mps=args.demo_noise, algo_config=algo_config, eval_every_iters=args.eval_every,
        threads=args.threads, init_from=args.init,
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
