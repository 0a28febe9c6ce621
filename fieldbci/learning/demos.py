"""Expert demonstrations: (follower observation, expert action) sequences, saved as `.npz`.

Sequence m of M is follower `follower_index[m]` of one episode; episodes are stored
episode-major (m = episode * n_followers + follower). Files are plain `.npz` read with
`allow_pickle=False`: arrays `obs` (M, T, obs_dim) float32, `act` (M, T, 3) float32,
`follower_index` (M,) int64 and `meta`, a JSON string (mission sha256 and name, obs version
and layout, env config, expert figures).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fieldbci.errors import FieldbciError
from fieldbci.learning.env import EnvConfig, FormationEnv
from fieldbci.learning.expert import DART_NOISE_TAU_S, rollout_expert
from fieldbci.learning.obs import DEFAULT_OBS_KIND, OBS_KINDS, OBS_VERSION, obs_dim, obs_layout
from fieldbci.mission.loader import Mission


class DemosError(FieldbciError):
    """A demonstrations file that cannot be used."""


@dataclass(frozen=True)
class Demos:
    """M expert sequences of T steps: `obs` (M, T, obs_dim), `act` (M, T, 3), float32."""

    obs: NDArray[np.float32]
    act: NDArray[np.float32]
    mission_sha256: str
    obs_version: int
    follower_index: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.obs.ndim != 3 or self.act.ndim != 3 or self.obs.shape[:2] != self.act.shape[:2]:
            raise ValueError(f"Demos: obs {self.obs.shape} and act {self.act.shape} must be (M, T, .)")
        if self.follower_index.size == 0:
            object.__setattr__(self, "follower_index", np.zeros(self.obs.shape[0], dtype=np.int64))

    @property
    def n_sequences(self) -> int:
        return int(self.obs.shape[0])

    @property
    def horizon_steps(self) -> int:
        return int(self.obs.shape[1])

    @property
    def obs_dim(self) -> int:
        return int(self.obs.shape[2])

    @property
    def obs_kind(self) -> str:
        """Observation layout the sequences were recorded in (`fieldbci.learning.obs.OBS_KINDS`)."""
        return str(self.meta.get("obs", DEFAULT_OBS_KIND))

    @property
    def n_followers(self) -> int:
        return int(self.meta.get("n_followers", int(self.follower_index.max()) + 1 if self.n_sequences else 0))

    def save(self, path: str | Path) -> Path:
        """Write to `path` (`.npz` appended by numpy if missing); returns the path written."""
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_name(p.name + ".npz")
        p.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(self.meta, mission_sha256=self.mission_sha256, obs_version=self.obs_version)
        np.savez_compressed(
            p, obs=self.obs.astype(np.float32), act=self.act.astype(np.float32),
            follower_index=self.follower_index.astype(np.int64), meta=np.array(json.dumps(meta)),
        )
        return p

    @classmethod
    def load(cls, path: str | Path, *, mission: Mission | None = None) -> Demos:
        """Read a file written by `save`; any problem is a `DemosError` naming the file.

        With `mission`, demonstrations recorded on another mission are refused.
        """
        p = Path(path)
        if not p.is_file():
            raise DemosError(f"demonstrations file {p}: not found")
        try:
            with np.load(p, allow_pickle=False) as z:
                missing = [k for k in ("obs", "act", "follower_index", "meta") if k not in z.files]
                if missing:
                    raise DemosError(f"demonstrations file {p}: missing arrays {missing}; not a fieldbci demos file")
                obs, act, fidx = z["obs"], z["act"], z["follower_index"]
                meta_text = str(z["meta"][()])
        except DemosError:
            raise
        except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError) as exc:
            raise DemosError(f"demonstrations file {p}: unreadable ({exc.__class__.__name__}: {exc})") from None
        try:
            meta = json.loads(meta_text)
            sha, version = str(meta["mission_sha256"]), int(meta["obs_version"])
        except (ValueError, KeyError, TypeError) as exc:
            raise DemosError(f"demonstrations file {p}: bad metadata ({exc})") from None
        problems: list[str] = []
        if version != OBS_VERSION:
            problems.append(f"observation version {version}, this fieldbci uses {OBS_VERSION}")
        kind = str(meta.get("obs", DEFAULT_OBS_KIND))
        if kind not in OBS_KINDS:
            problems.append(f"observation layout {kind!r}, known: {', '.join(OBS_KINDS)}")
            kind = DEFAULT_OBS_KIND
        if obs.ndim != 3 or obs.shape[-1] != obs_dim(kind):
            problems.append(f"obs has shape {obs.shape}, expected (M, T, {obs_dim(kind)}) for the {kind} layout")
        if act.ndim != 3 or act.shape[-1] != 3 or act.shape[:2] != obs.shape[:2]:
            problems.append(f"act has shape {act.shape}, expected {(*obs.shape[:2], 3)}")
        if fidx.shape != obs.shape[:1]:
            problems.append(f"follower_index has shape {fidx.shape}, expected {obs.shape[:1]}")
        for name, arr in (("obs", obs), ("act", act)):
            if arr.dtype.kind != "f" or not np.all(np.isfinite(arr)):
                problems.append(f"{name} is not finite floating point")
        if mission is not None and sha != mission.sha256:
            problems.append(
                f"recorded on mission {meta.get('mission_name', '?')} ({sha[:12]}), not {mission.name} ({mission.sha256[:12]})"
            )
        if problems:
            raise DemosError(f"demonstrations file {p}: cannot be used", details=problems)
        return cls(
            obs=obs.astype(np.float32), act=act.astype(np.float32), mission_sha256=sha,
            obs_version=version, follower_index=fidx.astype(np.int64), meta=meta,
        )


def generate_demos(
    mission: Mission, n_episodes: int, *, env_config: EnvConfig | None = None, seed: int = 0,
    noise_std_mps: float = 0.0, noise_tau_s: float = DART_NOISE_TAU_S, batch_envs: int = 64,
) -> Demos:
    """Fly the privileged expert for `n_episodes` episodes (in batches of `batch_envs`), its
    executed actions perturbed by correlated noise (`rollout_expert`), the clean ones recorded."""
    if n_episodes < 1:
        raise FieldbciError(f"--episodes must be >= 1, got {n_episodes}")
    base = env_config or EnvConfig()
    obs_parts, act_parts, hits, errs = [], [], [], []
    done, batch = 0, 0
    while done < n_episodes:
        e = min(batch_envs, n_episodes - done)
        cfg = EnvConfig(**{**asdict(base), "n_envs": e, "seed": seed * 1_000_003 + batch})
        env = FormationEnv(mission, cfg)
        ro = rollout_expert(env, noise_std_mps=noise_std_mps, noise_tau_s=noise_tau_s)
        n = env.n_followers
        # (E, T, N, D) -> (E*N, T, D), episode-major.
        obs_parts.append(ro.obs.transpose(0, 2, 1, 3).reshape(e * n, cfg.horizon_steps, -1))
        act_parts.append(ro.act.transpose(0, 2, 1, 3).reshape(e * n, cfg.horizon_steps, 3))
        hits.append(float(ro.hit.mean()))
        errs.append(float(ro.slot_error_m.mean()))
        done += e
        batch += 1
    n = mission.n_followers
    meta = {
        "mission_name": mission.name, "n_followers": n, "n_episodes": n_episodes, "seed": seed,
        "obs": base.obs, "obs_layout": list(obs_layout(base.obs)), "env_config": asdict(base), "noise_std_mps": noise_std_mps,
        "noise_tau_s": noise_tau_s,
        "expert_imitation_hit": float(np.mean(hits)), "expert_slot_error_m": float(np.mean(errs)),
    }
    return Demos(
        obs=np.concatenate(obs_parts), act=np.concatenate(act_parts), mission_sha256=mission.sha256,
        obs_version=OBS_VERSION, follower_index=np.tile(np.arange(n, dtype=np.int64), n_episodes),
        meta=meta,
    )
