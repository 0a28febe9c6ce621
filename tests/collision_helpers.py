"""Shared by the collision-prevention tests (headless and SITL): a policy that flies follower 0
into the master, and tiny.yaml with the guard and the GPS error set."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray

from fieldbci.core.records import FollowerView
from fieldbci.mission import Mission, parse_mission
from fieldbci.mission.formation import expert_follower_velocity

REPO = Path(__file__).resolve().parents[1]


class RamsTheMaster:
    """The formation law on the views (noisy own GPS, the newest broadcast dead-reckoned over its
    age), except that follower 0's slot is the master's own place: it flies into the master."""

    algo = "rams-the-master"

    def reset(self, n_followers: int) -> None:
        self.n = n_followers

    def act(self, views: Sequence[FollowerView]) -> NDArray[np.float64]:
        out = np.zeros((len(views), 3))
        for i, v in enumerate(views):
            b = v.last_broadcast
            if b is None:
                continue
            mpos = np.array(b.pos_ned_m) + np.array(b.vel_ned_mps) * v.broadcast_age_s
            slot = np.zeros(3) if v.follower_index == 0 else np.array(v.slot_offset_frd_m)
            out[i] = expert_follower_velocity(
                mpos[None], np.array([b.yaw_rad]), np.zeros(1), np.array([b.vel_cmd_ned_mps]),
                np.array([[v.pos_ned_m]]), slot[None],
            )[0, 0]
        return out


def tiny_mission(cp_m: float | None, gps_noise_m: float | None = None) -> Mission:
    spec = yaml.safe_load((REPO / "missions" / "tiny.yaml").read_text())
    if cp_m is not None:
        spec["swarm"]["collision_prevention_m"] = cp_m
    if gps_noise_m is not None:
        spec.setdefault("sensors", {})["gps_noise_m"] = gps_noise_m
    return parse_mission(yaml.safe_dump(spec), source=f"tiny, collision_prevention_m {cp_m}")
