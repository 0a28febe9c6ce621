"""Formation slots: offsets in the master's heading frame (forward, right, down)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fieldbci.core.frames import yaw_rotation
from fieldbci.mission.schema import SLOT_OFFSETS_FRD, Swarm


def slot_offsets_frd_m(swarm: Swarm) -> NDArray[np.float64]:
    """(N, 3) slot offsets of the followers in the heading frame, scaled by slot_spacing_m."""
    return np.array([SLOT_OFFSETS_FRD[name] for name in swarm.slots], dtype=np.float64) * swarm.slot_spacing_m


def slot_positions_ned(
    master_pos_ned_m: ArrayLike, master_yaw_rad: ArrayLike, offsets_frd_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Theoretical follower positions: master position plus offsets rotated by its heading.

    master_pos_ned_m: (..., 3); master_yaw_rad: (...); offsets_frd_m: (N, 3) -> (..., N, 3).
    """
    rot = yaw_rotation(master_yaw_rad)  # (..., 3, 3)
    off_ned = np.einsum("...ij,nj->...ni", rot, offsets_frd_m)
    return np.asarray(master_pos_ned_m, dtype=np.float64)[..., None, :] + off_ned


def ground_offsets_ned_m(n_vehicles: int, spacing_m: float) -> NDArray[np.float64]:
    """Where each vehicle (0 = master) starts on the ground, relative to home: a row going east.

    A row keeps every pair at least `spacing_m` apart on the ground, whatever the slot names
    (`up` and `down` share a horizontal position, so slot offsets cannot be used on the ground).
    """
    off = np.zeros((n_vehicles, 3))
    off[:, 1] = spacing_m * np.arange(n_vehicles)
    return off


def min_pairwise_distance_m(points_m: NDArray[np.float64]) -> float:
    """Smallest distance between any two of (N, 3) points."""
    d = np.linalg.norm(points_m[:, None, :] - points_m[None, :, :], axis=-1)
    d[np.diag_indices(len(points_m))] = np.inf
    return float(d.min())
