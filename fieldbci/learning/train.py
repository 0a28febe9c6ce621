"""The shared training driver: env + demonstrations + trainer + periodic evaluation + checkpoint.

Every algorithm is trained through `train_policy`, so they share the same environment
configuration, demonstrations, seeds, budget accounting and evaluation; the CLI
(`fieldbci train`) and the learning benchmark both call it.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TextIO

import torch
from torch import nn

from fieldbci.errors import FieldbciError
from fieldbci.learning.algos import TRAINERS
from fieldbci.learning.checkpoint import save_checkpoint
from fieldbci.learning.config import parse_config
from fieldbci.learning.demos import Demos, generate_demos
from fieldbci.learning.env import EnvConfig, FormationEnv
from fieldbci.learning.envelope import build_envelope
from fieldbci.learning.init_from import init_actor_from, read_init
from fieldbci.learning.mission_set import MissionSetEnv, record_set_demos, set_sha256
from fieldbci.learning.obs import OBS_VERSION, obs_layout
from fieldbci.learning.policy import evaluate_actor
from fieldbci.mission.loader import Mission

log = logging.getLogger(__name__)

OBSERVATION_ONLY_ALGOS = ("ilpo",)
"""Learners that imitate the expert's observed behaviour, not its action labels."""
EVAL_SEED_OFFSET = 100_003  # evaluation envs never share the training envs' random stream


@dataclass(frozen=True)
class TrainOptions:
    """What to train, on what budget, with which environment."""

    algo: str
    """Key of `fieldbci.learning.algos.TRAINERS` (bc, bc_rnn, bci, magail, ilpo)."""
    total_env_steps: int = 200_000
    """Environment transitions (E per env.step, each covering all followers)."""
    seed: int = 0
    """Seed of the trainer, the training envs and (offset) the evaluation envs."""
    env: EnvConfig = field(default_factory=EnvConfig)
    """Training environment (its seed is replaced by `seed`)."""
    demo_episodes: int = 50
    """Expert episodes to record when no demonstrations are given."""
    demo_noise_mps: float = 0.0
    """Std of noise on the expert's executed action while recording (labels stay clean,
    DART-style); 0.5-1.0 m/s halves BC's slot error on spiral_5 in the env."""
    algo_config: dict[str, Any] = field(default_factory=dict)
    """Overrides of the algorithm's config dataclass."""
    eval_every_iters: int = 5
    """Evaluate in separate envs every this many iterations (and at the end); 0: only at the end."""
    eval_envs: int = 16
    """Environments of the evaluation rollout."""
    threads: int = 1
    """torch threads (the team shares 2 cores)."""
    init_from: str | None = None
    """A checkpoint whose actor the training starts from (`fieldbci.learning.init_from`);
    None: from scratch (with the algorithm's own warm start)."""


@dataclass
class TrainResult:
    actor: nn.Module
    header: dict[str, Any]
    history: list[dict[str, float]]
    evals: list[dict[str, float]]
    wall_s: float


def evaluate(actor: nn.Module, mission: Mission | list[Mission], env_cfg: EnvConfig, seed: int,
             n_envs: int) -> dict[str, float]:
    """Deterministic rollout of one horizon in fresh envs seeded apart from training (over a
    mission set: sub-batches on missions drawn from it with the evaluation seed). Recovery
    starts and blackouts are training devices, not the task: evaluation starts every follower
    near its slot, on the missions' own radio (with the training's extra loss)."""
    cfg = EnvConfig(**{**asdict(env_cfg), "n_envs": n_envs, "seed": seed + EVAL_SEED_OFFSET, "far_start_fraction": 0.0,
                       "blackout_rate_hz": 0.0, "start_blackout_fraction": 0.0})
    env = _make_env(mission, cfg)
    return evaluate_actor(actor, env, cfg.horizon_steps)  # type: ignore[arg-type]


def _as_list(mission: Mission | list[Mission]) -> list[Mission]:
    return list(mission) if isinstance(mission, list) else [mission]


def _make_env(mission: Mission | list[Mission], cfg: EnvConfig) -> FormationEnv | MissionSetEnv:
    missions = _as_list(mission)
    return FormationEnv(missions[0], cfg) if len(missions) == 1 else MissionSetEnv(missions, cfg)


def record_demos(mission: Mission | list[Mission], opts: TrainOptions) -> Demos:
    """The demonstrations `train_policy` records when none are given: `opts.demo_episodes`
    expert episodes in the training env's configuration (one env per batch, seeded from
    `opts.seed`). `fieldbci bench learning` records the same, so its checkpoints can be remade
    with `fieldbci train`."""
    env_cfg = EnvConfig(**{**asdict(opts.env), "seed": opts.seed, "n_envs": 1})
    missions = _as_list(mission)
    if len(missions) == 1:
        return generate_demos(missions[0], opts.demo_episodes, seed=opts.seed + 7,
                              noise_std_mps=demo_noise_for(opts), env_config=env_cfg)
    return record_set_demos(missions, opts.demo_episodes, env_config=env_cfg, seed=opts.seed + 7,
                            noise_std_mps=demo_noise_for(opts))


def demo_noise_for(opts: TrainOptions) -> float:
    """DART noise of the demonstrations `opts.algo` learns from. ILPO learns from what an
    observer of the expert sees, so it gets the clean expert's flight whatever
    `demo_noise_mps` says (the DART-noised expert's executed behaviour scores 0.44 hit)."""
    return 0.0 if opts.algo in OBSERVATION_ONLY_ALGOS else opts.demo_noise_mps


def train_policy(
    mission: Mission | list[Mission], opts: TrainOptions, *, demos: Demos | None = None,
    progress: Callable[[dict[str, float]], None] | None = None, command: str = "",
) -> TrainResult:
    """Train `opts.algo` on `mission` (or over a list of missions of one swarm size, a new
    draw for every episode); returns the actor and its checkpoint header."""
    missions = _as_list(mission)
    envelope = build_envelope(missions, opts.env.extra_loss_prob)
    pool_sha = set_sha256(missions)
    if opts.algo not in TRAINERS:
        raise FieldbciError(f"unknown algorithm {opts.algo!r} (available: {', '.join(sorted(TRAINERS))})")
    if opts.total_env_steps < 1:
        raise FieldbciError(f"--steps must be >= 1, got {opts.total_env_steps}")
    torch.set_num_threads(max(1, opts.threads))
    t0 = time.perf_counter()
    env_cfg = EnvConfig(**{**asdict(opts.env), "seed": opts.seed})
    config_cls = getattr(TRAINERS[opts.algo], "config_cls", None)
    if config_cls is not None:  # a bad --config fails before minutes of demonstrations
        parse_config(config_cls, opts.algo_config, name=f"{opts.algo} config")
    init_ckpt = (None if opts.init_from is None else
                 read_init(opts.init_from, algo=opts.algo, obs=env_cfg.obs, n_followers=missions[0].n_followers))
    if demos is None:
        demos = record_demos(mission, opts)
    if opts.algo in OBSERVATION_ONLY_ALGOS and float(demos.meta.get("noise_std_mps", 0.0)) > 0.0:
        raise FieldbciError(
            f"{opts.algo} learns from the expert's observed flight, but these demonstrations were flown with"
            f" DART noise {demos.meta['noise_std_mps']} m/s; record clean ones (fieldbci demos ... --noise 0)"
        )
    if demos.obs_kind != env_cfg.obs:
        raise FieldbciError(
            f"demonstrations were recorded in the {demos.obs_kind} observation layout, training uses {env_cfg.obs}"
        )
    if demos.mission_sha256 != pool_sha:
        raise FieldbciError(
            f"demonstrations were recorded on mission {demos.meta.get('mission_name', '?')}, not on"
            f" {missions[0].name if len(missions) == 1 else f'these {len(missions)} missions'}"
        )
    env = _make_env(missions, env_cfg)
    try:
        trainer = TRAINERS[opts.algo](env=env, demos=demos, config=dict(opts.algo_config), seed=opts.seed)
    except ValueError as exc:  # unknown or bad config keys
        raise FieldbciError(f"--algo {opts.algo}: {exc}") from None
    init = None
    if init_ckpt is not None:
        init = init_actor_from(trainer, str(opts.init_from), *init_ckpt)
    history: list[dict[str, float]] = []
    evals: list[dict[str, float]] = []

    def on_iter(figs: dict[str, float]) -> None:
        figs = dict(figs)
        figs["wall_s"] = time.perf_counter() - t0
        it = len(history) + 1
        if opts.eval_every_iters and it % opts.eval_every_iters == 0:
            ev = evaluate(trainer.actor, mission, env_cfg, opts.seed, opts.eval_envs)
            figs.update({f"eval_{k}": v for k, v in ev.items()})
            evals.append({"env_steps": figs.get("env_steps", 0.0), **ev})
        history.append(figs)
        if progress is not None:
            progress(figs)

    trainer.train(opts.total_env_steps, on_iter)
    final = evaluate(trainer.actor, mission, env_cfg, opts.seed, opts.eval_envs)
    last_steps = history[-1].get("env_steps", 0.0) if history else 0.0
    evals.append({"env_steps": last_steps, **final})
    wall = time.perf_counter() - t0
    algo_cfg = trainer.config_dict() if hasattr(trainer, "config_dict") else dict(opts.algo_config)
    header: dict[str, Any] = {
        "algorithm": opts.algo,
        "mission_sha256": pool_sha,
        "mission_name": missions[0].name if len(missions) == 1 else f"{len(missions)} missions ({missions[0].name}, ...)",
        "n_followers": missions[0].n_followers,
        "missions": [m.name for m in missions],
        "envelope": envelope,
        "obs_version": OBS_VERSION,
        "obs": env_cfg.obs,
        "obs_layout": list(obs_layout(env_cfg.obs)),
        "config": {
            "total_env_steps": opts.total_env_steps, "seed": opts.seed, "env": asdict(env_cfg),
            "algo": algo_cfg, "demo_sequences": demos.n_sequences, "demo_steps": demos.horizon_steps,
            "demos_meta": {k: v for k, v in demos.meta.items() if k != "obs_layout"},
            "init": init,
        },
        "figures": {
            "final_eval": final, "evals": evals, "train_wall_s": wall,
            "last_iteration": history[-1] if history else {},
            "history": history[-200:],
        },
        "command": command,
    }
    return TrainResult(trainer.actor, header, history, evals, wall)


def train_and_save(
    mission: Mission | list[Mission], opts: TrainOptions, out: str | Path, *, demos: Demos | None = None,
    progress: Callable[[dict[str, float]], None] | None = None, command: str = "",
) -> TrainResult:
    res = train_policy(mission, opts, demos=demos, progress=progress, command=command)
    save_checkpoint(out, res.actor, res.header)
    return res


class ProgressBar:
    """One self-overwriting line on stderr: steps, normalized reward, disc acc, losses."""

    def __init__(self, total_env_steps: int, stream: TextIO | None = None, width: int = 24) -> None:
        self.total = max(1, total_env_steps)
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, figs: dict[str, float]) -> None:
        steps = figs.get("env_steps", 0.0)
        frac = min(1.0, steps / self.total)
        fill = int(round(frac * self.width))
        parts = [f"[{'#' * fill}{'.' * (self.width - fill)}] {int(steps):>9d}/{self.total}"]
        parts.append(f"reward {figs.get('normalized_reward', float('nan')):.3f}")
        if "disc_acc" in figs:
            # The adversary: its accuracy and the mean reward the policy got from it.
            parts.append(f"disc_acc {figs['disc_acc']:.2f}")
            parts.append(f"d_reward {figs.get('reward', float('nan')):.3f}")
        if "eval_normalized_reward" in figs:
            parts.append(f"eval {figs['eval_normalized_reward']:.3f}/{figs.get('eval_slot_error_m', 0):.2f}m")
        for k, v in figs.items():
            if k.endswith("loss") and len(parts) < 8:
                parts.append(f"{k} {v:.4g}")
        parts.append(f"{figs.get('wall_s', 0.0):.0f}s")
        line = "  ".join(parts)
        self.stream.write(("\r" + line + "\x1b[K") if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
