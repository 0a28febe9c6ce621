"""Training over a set of missions (domain randomisation).

`load_training_missions(path)` reads what `fieldbci train` is given: one mission YAML, a
directory of mission YAMLs, or a family file (a YAML with a top-level `family:` key), from which
`fieldbci.api.generate_missions(family, n, seed)` draws `n` missions.

`MissionSetEnv` is a `FormationEnv` look-alike over such a pool: its E environments are split
into K sub-batches, each a `FormationEnv` on its own mission; whenever the (fixed, shared)
horizon ends, every sub-batch draws a fresh mission from the pool (seeded, so the same seed
gives the same sequence of missions). Trainers see one batch of E x N followers as before; the
observation is relative and carries each follower's slot offset, so one actor serves every
mission of one swarm size.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fieldbci.errors import FieldbciError
from fieldbci.learning.demos import Demos, generate_demos
from fieldbci.learning.env import EnvConfig, FormationEnv, StepResult
from fieldbci.mission import load_mission
from fieldbci.mission.loader import Mission

log = logging.getLogger(__name__)

DEFAULT_FAMILY_MISSIONS = 50
"""Missions drawn from a family file when `fieldbci train` is not told how many."""


def _is_family_file(path: Path) -> bool:
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        return False  # load_mission reports it properly
    return isinstance(data, dict) and "family" in data


def load_training_missions(path: str | Path, *, n_family: int = DEFAULT_FAMILY_MISSIONS,
                           family_seed: int = 0) -> list[Mission]:
    """The training pool named by `path` (see the module docstring); one follower count."""
    p = Path(path)
    if p.is_dir():
        files = sorted(q for q in p.iterdir() if q.suffix in (".yaml", ".yml"))
        if not files:
            raise FieldbciError(f"{p}: no mission YAMLs (*.yaml) in this directory")
        missions = [load_mission(q) for q in files]
    elif p.is_file() and _is_family_file(p):
        if n_family < 1:
            raise FieldbciError(f"--family-missions must be >= 1, got {n_family}")
        try:
            from fieldbci.api import generate_missions  # type: ignore[attr-defined]
        except ImportError:
            raise FieldbciError(
                f"{p} is a mission family file, but this fieldbci has no mission generator"
                " (fieldbci.api.generate_missions)"
            ) from None
        missions = list(generate_missions(p, n_family, family_seed))
    else:
        missions = [load_mission(p)]
    counts = sorted({m.n_followers for m in missions})
    if len(counts) != 1:
        by_n = {n: [m.name for m in missions if m.n_followers == n][:3] for n in counts}
        raise FieldbciError(
            f"{p}: missions with different follower counts; one policy flies one swarm size",
            details=[f"{n} followers: {', '.join(names)}" for n, names in by_n.items()],
        )
    return missions


def set_sha256(missions: list[Mission]) -> str:
    """Identity of a training pool: the sha256 of its missions' sha256s in order."""
    if len(missions) == 1:
        return missions[0].sha256
    return hashlib.sha256("".join(m.sha256 for m in missions).encode()).hexdigest()


class MissionSetEnv:
    """E environments over a pool of missions, in `sub_batches` `FormationEnv`s (see above)."""

    def __init__(self, missions: list[Mission], config: EnvConfig, sub_batches: int = 4) -> None:
        if not missions:
            raise FieldbciError("MissionSetEnv: no missions")
        if len({m.n_followers for m in missions}) != 1:
            raise FieldbciError("MissionSetEnv: every mission must have the same follower count")
        k = max(1, min(int(sub_batches), config.n_envs))
        base, rest = divmod(config.n_envs, k)
        self.sizes = [base + (1 if i < rest else 0) for i in range(k)]
        self.missions = missions
        self.config = config
        self.n_envs = config.n_envs
        self.n_followers = missions[0].n_followers
        self.mission = missions[0]
        self.rng = np.random.default_rng([config.seed, 0x5E7])
        self._episode = 0
        self.envs: list[FormationEnv] = [self._new_env(i) for i in range(k)]
        self.obs_dim = self.envs[0].obs_dim
        self.act_dim = 3
        self.dt_s = self.envs[0].dt_s
        self.drawn: list[str] = [e.mission.name for e in self.envs]

    def _new_env(self, i: int) -> FormationEnv:
        m = self.missions[int(self.rng.integers(len(self.missions)))]
        seed = int(np.random.default_rng([self.config.seed, self._episode, i]).integers(2**31))
        return FormationEnv(m, replace(self.config, n_envs=self.sizes[i], seed=seed))

    def _split(self, a: np.ndarray) -> list[np.ndarray]:
        return np.split(a, np.cumsum(self.sizes)[:-1])

    def _cat(self, attr: str) -> Any:
        return np.concatenate([getattr(e, attr) for e in self.envs])

    def reset(self) -> np.ndarray:
        return np.concatenate([e.reset() for e in self.envs])

    @property
    def last_action(self) -> np.ndarray:
        return self._cat("last_action")

    @property
    def step_count(self) -> np.ndarray:
        return self._cat("step_count")

    @property
    def expert_action(self) -> np.ndarray:
        return self._cat("expert_action")

    @property
    def master_cmd(self) -> np.ndarray:
        return self._cat("master_cmd")

    def _imitation_hit(self, a: np.ndarray) -> np.ndarray:
        return np.concatenate([e._imitation_hit(x) for e, x in zip(self.envs, self._split(a), strict=True)])

    def step(self, action: np.ndarray) -> StepResult:
        parts = [e.step(x) for e, x in zip(self.envs, self._split(np.asarray(action)), strict=True)]
        done = np.concatenate([r.done for r in parts])
        obs = np.concatenate([r.obs for r in parts])
        expert = np.concatenate([r.expert_action for r in parts])
        cmd = np.concatenate([r.master_cmd for r in parts])
        if done.any():
            # Every env shares the horizon and starts together, so all end at once: redraw
            # each sub-batch's mission and start its next episode there.
            if not done.all():
                raise RuntimeError("MissionSetEnv: sub-batches out of step")
            self._episode += 1
            self.envs = [self._new_env(i) for i in range(len(self.envs))]
            self.drawn = [e.mission.name for e in self.envs]
            obs = self.reset()
            expert, cmd = self.expert_action, self.master_cmd
        return StepResult(
            obs=obs, expert_action=expert, master_cmd=cmd,
            slot_error_m=np.concatenate([r.slot_error_m for r in parts]), done=done,
            imitation_hit=np.concatenate([r.imitation_hit for r in parts]),
            final_obs=np.concatenate([r.final_obs for r in parts]),
        )


def record_set_demos(missions: list[Mission], n_episodes: int, *, env_config: EnvConfig, seed: int,
                     noise_std_mps: float) -> Demos:
    """`n_episodes` expert episodes spread round-robin over `missions` (mission i % K flies
    episode i), recorded as `generate_demos` does; `mission_sha256` is `set_sha256`."""
    if n_episodes < 1:
        raise FieldbciError(f"--episodes must be >= 1, got {n_episodes}")
    if len(missions) == 1:
        return generate_demos(missions[0], n_episodes, env_config=env_config, seed=seed, noise_std_mps=noise_std_mps)
    counts = [len(range(i, n_episodes, len(missions))) for i in range(len(missions))]
    parts = [
        generate_demos(m, c, env_config=env_config, seed=seed * 7919 + i, noise_std_mps=noise_std_mps)
        for i, (m, c) in enumerate(zip(missions, counts, strict=True)) if c > 0
    ]
    meta = dict(parts[0].meta)
    meta.update({
        "mission_name": f"{len(missions)} missions ({missions[0].name}, ...)", "n_episodes": n_episodes,
        "missions": [m.name for m in missions],
        "expert_imitation_hit": float(np.mean([d.meta["expert_imitation_hit"] for d in parts])),
        "expert_slot_error_m": float(np.mean([d.meta["expert_slot_error_m"] for d in parts])),
    })
    return Demos(
        obs=np.concatenate([d.obs for d in parts]), act=np.concatenate([d.act for d in parts]),
        mission_sha256=set_sha256(missions), obs_version=parts[0].obs_version,
        follower_index=np.concatenate([d.follower_index for d in parts]), meta=meta,
    )
