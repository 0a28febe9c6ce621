"""`fieldbci train --init CKPT`: start a training from a checkpoint's actor instead of from scratch.

What Stable-Baselines3 users do with `PPO.load(...)` then `learn(...)`: continue a policy with
another configuration. The use here is the ablation of BCI's adversarial phase: every
variant (without a regulariser, without the adversarial belief term) starts from the *same*
behaviour-cloning warm start (the 15-minute part of a BCI training on these cores), so the
variants differ by the term switched off and not by a warm start each.

Only the actor is taken (weights, observation normalisation, log-std); the discriminators,
value function and optimisers start fresh, as they do after a warm start. An adversarial
trainer's own BC warm start is skipped: the actor is already one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from torch import nn

from fieldbci.errors import FieldbciError
from fieldbci.learning.checkpoint import load_checkpoint
from fieldbci.learning.policy import file_sha256


def read_init(path: str | Path, *, algo: str, obs: str, n_followers: int) -> tuple[dict[str, Any], nn.Module]:
    """The checkpoint a training starts from, checked before any minute is spent on
    demonstrations: same algorithm, observation layout and swarm size. Every mismatch is a
    `FieldbciError` that names the file and the field."""
    header, actor = load_checkpoint(path)  # missing, damaged or foreign files: CheckpointError
    problems = []
    if header.get("algorithm") != algo:
        problems.append(f"it is a {header.get('algorithm')!r} policy, this training is --algo {algo}")
    if header.get("obs") != obs:
        problems.append(f"observation layout {header.get('obs')!r}, this training uses --obs {obs}")
    if header.get("n_followers") != n_followers:
        problems.append(f"{header.get('n_followers')} followers, these missions have {n_followers}")
    if problems:
        raise FieldbciError(f"--init {path}: cannot start this training", details=problems)
    return header, actor


def init_actor_from(trainer: Any, path: str | Path, header: dict[str, Any], actor: nn.Module) -> dict[str, Any]:
    """Load `actor` (read by `read_init` from `path`) into `trainer.actor`; returns what the new
    checkpoint's header records about its start."""
    try:
        trainer.actor.load_state_dict(actor.state_dict(), strict=True)
    except RuntimeError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()][:4]
        raise FieldbciError(f"--init {path}: its actor does not fit the one this --config builds"
                            " (belief_dim, hidden, obs_skip, ...)", details=lines) from None
    if hasattr(trainer, "skip_warm_start"):
        trainer.skip_warm_start()
    return {"path": str(path), "sha256": file_sha256(path), "algorithm": header.get("algorithm"),
            "total_env_steps": header.get("config", {}).get("total_env_steps"),
            "command": header.get("command", "")}
