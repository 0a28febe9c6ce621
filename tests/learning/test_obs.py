from __future__ import annotations

import math

import numpy as np

from fieldbci.core.records import FollowerView, MasterBroadcast
from fieldbci.learning.obs import AGE_CLIP_S, OBS_DIM, OBS_LAYOUT, obs_from_arrays, obs_from_views

IDX = {name: i for i, name in enumerate(OBS_LAYOUT)}


def _view(bc: MasterBroadcast | None, age: float, pos=(12.0, 1.0, -19.0), idx: int = 0) -> FollowerView:
    return FollowerView(
        t_ns=1_000_000_000, follower_index=idx, pos_ned_m=pos, vel_ned_mps=(0.5, 8.0, 0.1), yaw_rad=0.0,
        slot_offset_frd_m=(0.0, -3.0, 0.0), last_broadcast=bc, broadcast_age_s=age,
        prev_action_ned_mps=(0.0, 0.0, 0.0),
    )


BC = MasterBroadcast(
    t_sent_ns=900_000_000, pos_ned_m=(10.0, 0.0, -20.0), vel_ned_mps=(0.0, 9.0, 0.0), yaw_rad=math.pi / 2,
    vel_cmd_ned_mps=(0.0, 9.5, 0.0), phase=1,
)


def test_layout_size_and_hand_computed_slot_error() -> None:
    assert len(OBS_LAYOUT) == OBS_DIM == len(set(OBS_LAYOUT))
    o = obs_from_views([_view(BC, 0.1)])
    assert o.shape == (1, OBS_DIM) and o.dtype == np.float32
    # Heading east: the "left" slot (0, -3, 0) lies 3 m north of the master. Master dead-reckoned
    # 0.1 s at 9 m/s east: predicted slot (13, 0.9, -20); own GPS (12, 1, -19).
    np.testing.assert_allclose(o[0, :3], [1.0, -0.1, -1.0], atol=1e-5)
    np.testing.assert_allclose(o[0, IDX["master_cmd_e_mps"]], 9.5)
    np.testing.assert_allclose(o[0, IDX["age_s"]], 0.1, atol=1e-6)
    assert o[0, IDX["has_broadcast"]] == 1.0
    np.testing.assert_allclose(o[0, [IDX["yaw_cos"], IDX["yaw_sin"]]], [0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(o[0, [IDX["slot_n_m"], IDX["slot_e_m"]]], [3.0, 0.0], atol=1e-5)
    assert o[0, IDX["phase_hover"]] == 1.0 and o[0, IDX["phase_cruise"]] == 0.0


def test_no_broadcast_zeroes_master_features() -> None:
    o = obs_from_views([_view(None, math.inf)])[0]
    master = [i for n, i in IDX.items() if n.startswith(("slot_err", "master_", "yaw_", "phase_", "slot_n", "slot_e"))]
    master.append(IDX["slot_d_ned_m"])
    assert np.all(o[master] == 0.0)
    assert o[IDX["has_broadcast"]] == 0.0 and o[IDX["age_s"]] == AGE_CLIP_S
    np.testing.assert_allclose(o[[IDX["slot_f_m"], IDX["slot_r_m"]]], [0.0, -3.0])
    np.testing.assert_allclose(o[IDX["own_vel_e_mps"]], 8.0)


def test_views_and_arrays_agree_and_clip() -> None:
    far = (200.0, -300.0, 50.0)
    views = [_view(BC, 0.25), _view(BC, 0.05, pos=far, idx=1), _view(None, math.inf, idx=2)]
    ov = obs_from_views(views)
    has = np.array([True, True, False])
    oa = obs_from_arrays(
        np.array([v.pos_ned_m for v in views]), np.array([v.vel_ned_mps for v in views]),
        np.array(BC.pos_ned_m), np.array(BC.vel_ned_mps), BC.yaw_rad, np.array(BC.vel_cmd_ned_mps),
        BC.phase, has, np.array([0.25, 0.05, 99.0]), np.array([v.slot_offset_frd_m for v in views]),
    )
    np.testing.assert_array_equal(ov, oa)
    # 200 m away: the slot error is clipped to +-20 m.
    assert np.all(np.abs(ov[1, :3]) == 20.0)
