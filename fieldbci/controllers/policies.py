"""What a follower controller can fly: a learned policy (one copy per follower) or the expert.

A learned policy is anything with `reset(n_followers)` and `act(views) -> (N, 3)` (see
`fieldbci.learning.policy.LearnedPolicy`). Each follower runs its own copy with
`reset(1)` and one view per step, as each drone's onboard computer would.
The expert is privileged: it knows the master's command directly (a perfect link), and the
positions it flies by come from the world's ground truth (`"expert"`, the same reference
the headless runner uses) or from the vehicles' own telemetry (`"expert-telemetry"`: the
master's and its own GPS estimates, each with the mission's `gps_noise_m` error, which the
follower then tracks: about 0.4 m per axis of relative error at the default 0.3 m).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.records import FollowerView
from fieldbci.mission.formation import expert_follower_velocity


@runtime_checkable
class FollowerPolicy(Protocol):
    def reset(self, n_followers: int) -> None: ...
    def act(self, views: Sequence[FollowerView]) -> NDArray[np.float64]: ...


class ExpertPolicy:
    """The privileged expert (`--policy expert` or `expert-telemetry`)."""

    sha256 = ""

    def __init__(self, source: str = "truth") -> None:
        if source not in ("truth", "telemetry"):
            raise ValueError(f"expert source must be truth or telemetry, got {source!r}")
        self.source = source
        self.algo = "expert" if source == "truth" else "expert-telemetry"


EXPERT = ExpertPolicy("truth")
EXPERT_TELEMETRY = ExpertPolicy("telemetry")


def policy_algo(policy: object) -> str:
    return str(getattr(policy, "algo", type(policy).__name__))


def policy_sha256(policy: object) -> str:
    return str(getattr(policy, "sha256", ""))


def copy_for_follower(policy: FollowerPolicy) -> FollowerPolicy:
    """An independent copy (own recurrent state) of a learned policy for one follower."""
    clone = copy.deepcopy(policy)
    clone.reset(1)
    return clone


def expert_velocity(master_pos_ned_m: tuple[float, float, float], master_yaw_rad: float,
                    master_yaw_rate_radps: float, master_vel_cmd_ned_mps: tuple[float, float, float],
                    own_pos_ned_m: tuple[float, float, float],
                    slot_offset_frd_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """The expert law for one follower: (3,) NED m/s."""
    v = expert_follower_velocity(
        np.array([master_pos_ned_m]), np.array([master_yaw_rad]), np.array([master_yaw_rate_radps]),
        np.array([master_vel_cmd_ned_mps]), np.array([[own_pos_ned_m]]), slot_offset_frd_m[None, :],
    )
    return np.asarray(v[0, 0], dtype=np.float64)
