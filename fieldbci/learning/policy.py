"""The per-step policy runtime that runners and SITL controllers call.

    policy = load_policy("bci.pt")
    policy.reset(n_followers)
    action_ned_mps = policy.act(views)   # views: Sequence[FollowerView], one per follower

Observations are built by `fieldbci.learning.obs.obs_from_views`, the same code the
training env uses. A recurrent actor keeps one belief per follower between calls; its
previous action is the view's `prev_action_ned_mps` (its own previous action).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from fieldbci.core.records import FollowerView
from fieldbci.learning.checkpoint import load_checkpoint
from fieldbci.learning.env import FormationEnv
from fieldbci.learning.obs import DEFAULT_OBS_KIND, PLAN_KINDS, obs_from_views
from fieldbci.mission.loader import Mission
from fieldbci.mission.predict import FlightPlan

MAX_SPEED_MPS = 12.0


class LearnedPolicy:
    """A trained actor acting one control step at a time for N followers."""

    def __init__(
        self, actor: Any, header: dict[str, Any], sha256: str = "", *, deterministic: bool = True,
        seed: int = 0,
    ) -> None:
        self.actor = actor
        self.header = header
        self.algo = str(header.get("algorithm", "?"))
        # The layout the actor was trained on (headers from before the choice: engineered).
        self.obs_kind = str(header.get("obs", DEFAULT_OBS_KIND))
        self.sha256 = sha256
        self.deterministic = deterministic
        self.recurrent = bool(getattr(actor, "recurrent", False))
        self._gen = torch.Generator().manual_seed(seed)
        self._h: torch.Tensor | None = None
        self.n_followers = 0
        self.last_belief_norm: NDArray[np.float64] = np.zeros(0)
        self.plan: FlightPlan | None = None

    @property
    def needs_mission(self) -> bool:
        """Whether this actor's observation needs the mission's flight plan (`bind_mission`)."""
        return self.obs_kind in PLAN_KINDS

    def bind_mission(self, mission: Mission) -> None:
        """Give the policy the flight plan of the mission it flies (every runner calls this
        before the first `act`; only the plan observation uses it)."""
        self.plan = FlightPlan.from_mission(mission)

    def reset(self, n_followers: int) -> None:
        """Start an episode for `n_followers` followers (fresh beliefs)."""
        self.n_followers = int(n_followers)
        self._h = self.actor.initial_state(self.n_followers) if self.recurrent else None
        self.last_belief_norm = np.zeros(self.n_followers)

    def belief_norm(self, i: int) -> float | None:
        """Norm of follower i's belief after the last `act` (None for a feed-forward actor);
        the runners log it on `/uav{k}/policy`."""
        if not self.recurrent or i >= len(self.last_belief_norm):
            return None
        return float(self.last_belief_norm[i])

    def act(self, views: Sequence[FollowerView]) -> NDArray[np.float64]:
        """Velocity setpoints (N, 3) NED m/s for the N followers' views of this step."""
        if len(views) != self.n_followers:
            self.reset(len(views))
        if self.needs_mission and self.plan is None:
            raise RuntimeError(f"a {self.obs_kind}-observation policy flies only with its mission bound (bind_mission)")
        obs = torch.from_numpy(obs_from_views(views, self.obs_kind, self.plan))
        with torch.inference_mode():
            if self.recurrent:
                prev = torch.tensor([v.prev_action_ned_mps for v in views], dtype=torch.float32)
                step = getattr(self.actor, "step_inference", self.actor.step)  # same numbers, less overhead
                mean, self._h = step(obs, prev, self._h)
                # What Tensor.norm(dim=-1) computes, without its Python dispatch.
                self.last_belief_norm = torch.linalg.vector_norm(self._h, 2, -1).double().numpy()
            else:
                mean = self.actor(obs)
            if not self.deterministic:
                mean = mean + torch.exp(self.actor.log_std) * torch.randn(mean.shape, generator=self._gen)
        a = mean.double().numpy()
        speed = np.linalg.norm(a, axis=-1, keepdims=True)
        return a * np.minimum(1.0, MAX_SPEED_MPS / np.maximum(speed, 1e-9))


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def single_thread_inference() -> None:
    """Run torch on one thread in this process.

    A follower step is a handful of (N <= 9) x 128 products: one thread does it fastest, and
    torch's default of one thread per core only makes each step spin against the physics and
    the other workers for the same cores (bci_5.pt on a busy 2-core machine: 0.44 ms a step on
    one thread, 2.9 ms on two). It also makes a flight's numbers independent of the machine's
    core count, as the campaign runner's workers already were.
    """
    if torch.get_num_threads() != 1:
        torch.set_num_threads(1)


def load_policy(
    path: str | Path, *, mission_sha256: str | None = None, deterministic: bool = True, seed: int = 0
) -> LearnedPolicy:
    """Load a checkpoint as a runtime policy (errors as `load_checkpoint`); torch in this
    process then runs on one thread (`single_thread_inference`)."""
    header, actor = load_checkpoint(path, mission_sha256=mission_sha256)
    single_thread_inference()
    return LearnedPolicy(actor, header, file_sha256(path), deterministic=deterministic, seed=seed)


def evaluate_actor(
    actor: Any, env: FormationEnv, n_steps: int, *, deterministic: bool = True,
    rng: torch.Generator | None = None,
) -> dict[str, float]:
    """Reset `env` and fly `actor` for `n_steps`; mean imitation hit and slot error.

    Recurrent actors get `env.last_action` as their previous action and a fresh belief
    wherever an episode restarts.
    """
    e, n = env.n_envs, env.n_followers
    obs = env.reset()
    hits, errs = 0.0, 0.0
    recurrent = bool(getattr(actor, "recurrent", False))
    h = actor.initial_state(e * n) if recurrent else None
    with torch.inference_mode():
        for _ in range(n_steps):
            o = torch.from_numpy(obs).reshape(e * n, -1)
            if recurrent:
                prev = torch.from_numpy(env.last_action).reshape(e * n, 3)
                mean, h = actor.step(o, prev, h)
            else:
                mean = actor(o)
            if not deterministic:
                mean = mean + torch.exp(actor.log_std) * torch.randn(mean.shape, generator=rng)
            r = env.step(mean.reshape(e, n, 3).numpy())
            hits += float(r.imitation_hit.mean())
            errs += float(r.slot_error_m.mean())
            if h is not None and r.done.any():
                keep = torch.from_numpy(np.repeat(~r.done, n)).float()[:, None]
                h = h * keep
            obs = r.obs
    return {"normalized_reward": hits / n_steps, "slot_error_m": errs / n_steps}
