"""The privileged ("expert") follower law and the formation-settled test.

The expert knows the master's true state and commanded velocity at every instant. It
commands the velocity of its slot (master command plus the slot's rotation with the
master's yaw rate) plus a proportional correction toward the slot. Its command is the
demonstration the learned followers imitate, and the reference every score is judged against.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.frames import yaw_rotation
from fieldbci.mission.slots import slot_positions_ned

KP_SLOT_PER_S = 1.2
MAX_CORRECTION_MPS = 4.0


def expert_follower_velocity(
    master_pos_ned_m: NDArray[np.float64],
    master_yaw_rad: NDArray[np.float64],
    master_yaw_rate_radps: NDArray[np.float64],
    master_vel_cmd_ned_mps: NDArray[np.float64],
    follower_pos_ned_m: NDArray[np.float64],
    offsets_frd_m: NDArray[np.float64],
    max_speed_mps: float = 12.0,
) -> NDArray[np.float64]:
    """Commanded velocity (E, N, 3) NED m/s for N followers in each of E trials.

    master_pos_ned_m (E, 3), master_yaw_rad (E,), master_yaw_rate_radps (E,),
    master_vel_cmd_ned_mps (E, 3), follower_pos_ned_m (E, N, 3), offsets_frd_m (N, 3).
    """
    slots = slot_positions_ned(master_pos_ned_m, master_yaw_rad, offsets_frd_m)  # (E, N, 3)
    off_ned = slots - master_pos_ned_m[:, None, :]
    # d/dt of R(yaw) @ offset = yaw_rate * z x (R @ offset), horizontal only.
    w = master_yaw_rate_radps[:, None]
    slot_vel = np.stack([-w * off_ned[..., 1], w * off_ned[..., 0], np.zeros_like(off_ned[..., 2])], -1)
    corr = KP_SLOT_PER_S * (slots - follower_pos_ned_m)
    norm = np.linalg.norm(corr, axis=-1, keepdims=True)
    corr = corr * np.minimum(1.0, MAX_CORRECTION_MPS / np.maximum(norm, 1e-9))
    vel = master_vel_cmd_ned_mps[:, None, :] + slot_vel + corr
    speed = np.linalg.norm(vel, axis=-1, keepdims=True)
    return vel * np.minimum(1.0, max_speed_mps / np.maximum(speed, 1e-9))


def rigid_slot_velocity_ned_mps(
    master_vel_cmd_ned_mps: NDArray[np.float64],
    master_yaw_rate_cmd_radps: NDArray[np.float64],
    master_yaw_rad: NDArray[np.float64],
    offsets_frd_m: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The correct action of every follower at each master step (T, N, 3) NED m/s.

    The velocity that keeps a slot rigid with the master: the master's commanded velocity
    plus its commanded yaw rate (about down) crossed with the slot offset rotated into NED
    by the master's heading, w z x (R(yaw) o) = w (-o_e, o_n, 0). Inputs (T, 3), (T,), (T,),
    (N, 3), T master steps (scorer) or trials (env). A follower on the outside of a turn of
    radius r must fly |o| w = v |o| / r faster than the master's command."""
    c, s = np.cos(master_yaw_rad)[:, None], np.sin(master_yaw_rad)[:, None]
    o = np.asarray(offsets_frd_m, dtype=np.float64)
    off_n = c * o[None, :, 0] - s * o[None, :, 1]  # (T, N)
    off_e = s * o[None, :, 0] + c * o[None, :, 1]
    w = master_yaw_rate_cmd_radps[:, None]
    spin = np.stack([-w * off_e, w * off_n, np.zeros_like(off_n)], axis=-1)
    return master_vel_cmd_ned_mps[:, None, :] + spin


def slot_errors_m(
    master_pos_ned_m: NDArray[np.float64],
    master_yaw_rad: NDArray[np.float64],
    follower_pos_ned_m: NDArray[np.float64],
    offsets_frd_m: NDArray[np.float64],
) -> NDArray[np.float64]:
    """(E, N) distance of each follower from its theoretical slot (m)."""
    slots = slot_positions_ned(master_pos_ned_m, master_yaw_rad, offsets_frd_m)
    return np.linalg.norm(follower_pos_ned_m - slots, axis=-1)


def formation_settled(errors_m: NDArray[np.float64], tolerance_m: float) -> NDArray[np.bool_]:
    """(E,) True where every follower is within `tolerance_m` of its slot."""
    return np.all(errors_m <= tolerance_m, axis=-1)


__all__ = [
    "expert_follower_velocity",
    "formation_settled",
    "rigid_slot_velocity_ned_mps",
    "slot_errors_m",
    "yaw_rotation",
]
