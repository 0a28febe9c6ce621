"""The follower's observation: ONE implementation for the vectorised env and the policy runtime.

A follower sees only its own noisy GPS position/velocity, the newest master broadcast its
radio link delivered (and how old it is), and its slot offset. The observation is relative,
so one actor serves every point of the spiral and every follower:

| index | name | meaning | clip |
|---|---|---|---|
| 0-2 | `slot_err_{n,e,d}_m` | predicted slot position minus own GPS position, NED (m). The slot is predicted from the broadcast: master position + master velocity x age + slot offset rotated by the broadcast yaw | +-20 |
| 3-5 | `master_vel_{n,e,d}_mps` | master velocity from the broadcast, NED | +-15 |
| 6-8 | `master_cmd_{n,e,d}_mps` | master commanded velocity from the broadcast, NED (the action to imitate, as the master sent it) | +-15 |
| 9-11 | `own_vel_{n,e,d}_mps` | own velocity estimate (noisy), NED | +-15 |
| 12 | `age_s` | age of the newest delivered broadcast (s); `AGE_CLIP_S` when none | 0..5 |
| 13 | `has_broadcast` | 1 once any broadcast arrived, else 0 | |
| 14-15 | `yaw_cos`, `yaw_sin` | master heading from the broadcast | |
| 16-18 | `slot_{f,r,d}_m` | slot offset in the master's heading frame (FRD, m) | |
| 19-21 | `slot_{n,e,d}_m` | the same offset rotated into NED by the broadcast yaw | |
| 22-24 | `phase_{cruise,hover,done}` | master phase from the broadcast, one-hot (zeros when none) | |

Without any broadcast, every master-derived feature is 0. Values are float32. Bump
`OBS_VERSION` whenever this layout or its meaning changes: checkpoints store it and refuse
to load under another version.

Two layouts, chosen at train time (`fieldbci train --obs`) and stored in the checkpoint header
(`obs`; a header without it is `engineered`, every checkpoint written before the choice existed):

* `engineered` (the table above): the slot error is already dead-reckoned over the message's
  age and the master's command and phase are given, so `master_cmd + 1.2 * slot_err` nearly
  solves the task without memory;
* `raw` (`RAW_LAYOUT`): what the radio delivered as it was sent, nothing predicted:

| index | name | meaning | clip |
|---|---|---|---|
| 0-2 | `rel_master_{n,e,d}_m` | broadcast master position minus own GPS position, NED (m), NOT moved over the age | +-POS_CLIP_M |
| 3-5 | `master_vel_{n,e,d}_mps` | master velocity from the broadcast, NED | +-15 |
| 6-8 | `own_vel_{n,e,d}_mps` | own velocity estimate (noisy), NED | +-15 |
| 9 | `age_s` | age of the newest delivered broadcast (s); `AGE_CLIP_S` when none | 0..5 |
| 10 | `has_broadcast` | 1 once any broadcast arrived | |
| 11-12 | `yaw_cos`, `yaw_sin` | master heading from the broadcast | |
| 13-15 | `slot_{f,r,d}_m` | slot offset in the master's heading frame (FRD, m) | |

Own state enters relative to the broadcast master position (an absolute NED position means
nothing on another mission); there is no master command, no phase and no slot prediction, so a
policy must carry what it needs between messages itself.

* `plan` (the engineered table's names and order): the master is predicted over the message's
  age along the mission's flight plan (`fieldbci.mission.predict`: the broadcast carries the
  master's arc length along the plan, the carrot's speed and the next hover point) instead of
  in a straight line; features 0-2 use that prediction, 3-5 are the predicted master velocity,
  6-8 the broadcast command turned by the heading change the plan predicts, 14-15 and 19-21
  the predicted heading. A broadcast without a plan point (before the cruise) falls back to the
  straight line. The policy needs the mission's plan at run time (`LearnedPolicy.bind_mission`).
* `plan_cmd` (the same names and order): as `plan`, and the master's command (6-8) and phase
  (22-24) are predicted too: the broadcast command plus the change of the plan's velocity since
  the message, and the phase the plan puts the master in now. Under `plan` a follower whose link
  drops as the master leaves a hover keeps seeing "hover, 0 m/s" while its slot runs away.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fieldbci.core.records import FollowerView
from fieldbci.core.units import ns_to_s
from fieldbci.mission.guidance import Phase
from fieldbci.mission.predict import FlightPlan, PlanPrediction

OBS_VERSION = 1
OBS_LAYOUT: tuple[str, ...] = (
    "slot_err_n_m", "slot_err_e_m", "slot_err_d_m",
    "master_vel_n_mps", "master_vel_e_mps", "master_vel_d_mps",
    "master_cmd_n_mps", "master_cmd_e_mps", "master_cmd_d_mps",
    "own_vel_n_mps", "own_vel_e_mps", "own_vel_d_mps",
    "age_s", "has_broadcast", "yaw_cos", "yaw_sin",
    "slot_f_m", "slot_r_m", "slot_d_m",
    "slot_n_m", "slot_e_m", "slot_d_ned_m",
    "phase_cruise", "phase_hover", "phase_done",
)
OBS_DIM = len(OBS_LAYOUT)
N_PHASES = 3

RAW_LAYOUT: tuple[str, ...] = (
    "rel_master_n_m", "rel_master_e_m", "rel_master_d_m",
    "master_vel_n_mps", "master_vel_e_mps", "master_vel_d_mps",
    "own_vel_n_mps", "own_vel_e_mps", "own_vel_d_mps",
    "age_s", "has_broadcast", "yaw_cos", "yaw_sin",
    "slot_f_m", "slot_r_m", "slot_d_m",
)
OBS_KINDS: tuple[str, ...] = ("engineered", "raw", "plan", "plan_cmd")
PLAN_KINDS: tuple[str, ...] = ("plan", "plan_cmd")  # layouts that need the mission's flight plan
DEFAULT_OBS_KIND = "engineered"

POS_CLIP_M = 20.0
VEL_CLIP_MPS = 15.0
AGE_CLIP_S = 5.0


def obs_from_arrays(
    own_pos_ned_m: ArrayLike,
    own_vel_ned_mps: ArrayLike,
    bc_pos_ned_m: ArrayLike,
    bc_vel_ned_mps: ArrayLike,
    bc_yaw_rad: ArrayLike,
    bc_cmd_ned_mps: ArrayLike,
    bc_phase: ArrayLike,
    has_broadcast: ArrayLike,
    age_s: ArrayLike,
    slot_offset_frd_m: ArrayLike,
    prediction: PlanPrediction | None = None,
    predict_command: bool = False,
) -> NDArray[np.float32]:
    """Observations (..., OBS_DIM) float32 from arrays that broadcast against each other.

    Vectors are (..., 3), scalars (...): e.g. (E, N, 3) and (E, N) in the env, (N, 3) and
    (N,) in the runtime. `slot_offset_frd_m` may be (N, 3). Where `has_broadcast` is False
    the broadcast fields are ignored (may hold anything finite). With `prediction` (the
    `plan` layouts) the master's state now is that prediction instead of a straight line;
    `predict_command` (`plan_cmd`) also predicts its command and phase.
    """
    own_pos = np.asarray(own_pos_ned_m, dtype=np.float64)
    own_vel = np.asarray(own_vel_ned_mps, dtype=np.float64)
    has = np.asarray(has_broadcast, dtype=bool)
    yaw = np.asarray(bc_yaw_rad, dtype=np.float64)
    offset = np.asarray(slot_offset_frd_m, dtype=np.float64)
    bc_pos = np.asarray(bc_pos_ned_m, dtype=np.float64)
    bc_vel = np.asarray(bc_vel_ned_mps, dtype=np.float64)
    bc_cmd = np.asarray(bc_cmd_ned_mps, dtype=np.float64)
    age_a = np.asarray(age_s, dtype=np.float64)
    phase = np.asarray(bc_phase, dtype=np.int64)
    if prediction is not None:
        # The heading the plan predicts turns the slot and the master's command with it.
        yaw = np.asarray(prediction.yaw_rad, dtype=np.float64)
        tc, ts = np.cos(prediction.turned_rad), np.sin(prediction.turned_rad)
        cmd_n, cmd_e, cmd_d = np.broadcast_arrays(bc_cmd[..., 0], bc_cmd[..., 1], bc_cmd[..., 2], tc)[:3]
        bc_cmd = np.stack([tc * cmd_n - ts * cmd_e, ts * cmd_n + tc * cmd_e, cmd_d], axis=-1)
        bc_vel = np.asarray(prediction.vel_ned_mps, dtype=np.float64)
        if predict_command:
            # plan_cmd: the command the master flies now, not the one it sent (a message from a
            # hover says 0 m/s long after the master has ramped up to cruise speed).
            bc_cmd = bc_cmd + prediction.vel_change_ned_mps
            phase = np.asarray(prediction.phase, dtype=np.int64)
    lead = np.broadcast_shapes(
        own_pos.shape[:-1], own_vel.shape[:-1], bc_pos.shape[:-1], bc_vel.shape[:-1], bc_cmd.shape[:-1],
        offset.shape[:-1], has.shape, yaw.shape, age_a.shape, phase.shape,
    )
    has = np.broadcast_to(has, lead)
    age = np.where(has, np.minimum(age_a, AGE_CLIP_S), AGE_CLIP_S)
    hf = has.astype(np.float64)
    c, s = np.cos(yaw) * hf, np.sin(yaw) * hf  # zero without a broadcast
    # Offset rotated into NED by the broadcast heading (the heading frame is forward-right-down).
    off_n = c * offset[..., 0] - s * offset[..., 1]
    off_e = s * offset[..., 0] + c * offset[..., 1]
    off_d = offset[..., 2] * hf
    out = np.empty((*lead, OBS_DIM), dtype=np.float32)
    hm = hf[..., None]
    # Dead-reckon the master over the age of the message: stale state is the POMDP's point,
    # but a constant-velocity guess is what any follower would do with it.
    pred = bc_pos + bc_vel * age[..., None] if prediction is None else np.asarray(prediction.pos_ned_m)
    out[..., 0] = pred[..., 0] + off_n - own_pos[..., 0]
    out[..., 1] = pred[..., 1] + off_e - own_pos[..., 1]
    out[..., 2] = pred[..., 2] + off_d - own_pos[..., 2]
    out[..., 0:3] = np.clip(out[..., 0:3], -POS_CLIP_M, POS_CLIP_M) * hm
    out[..., 3:6] = np.clip(bc_vel, -VEL_CLIP_MPS, VEL_CLIP_MPS) * hm
    out[..., 6:9] = np.clip(bc_cmd, -VEL_CLIP_MPS, VEL_CLIP_MPS) * hm
    out[..., 9:12] = np.clip(own_vel, -VEL_CLIP_MPS, VEL_CLIP_MPS)
    out[..., 12] = age
    out[..., 13] = hf
    out[..., 14] = c
    out[..., 15] = s
    out[..., 16:19] = offset
    out[..., 19] = off_n
    out[..., 20] = off_e
    out[..., 21] = off_d
    out[..., 22:25] = (phase[..., None] == np.arange(N_PHASES)) & has[..., None]
    # Where there is no broadcast its fields may hold anything finite; zero them exactly
    # (0 * finite = 0, but a NaN or inf placeholder must not leak).
    if not has.all():
        out[..., 0:9][~has] = 0.0
    return out


def obs_layout(kind: str) -> tuple[str, ...]:
    """The feature names of observation layout `kind` (`OBS_KINDS`)."""
    if kind in ("engineered", *PLAN_KINDS):
        return OBS_LAYOUT
    if kind == "raw":
        return RAW_LAYOUT
    raise ValueError(f"unknown observation layout {kind!r} (known: {', '.join(OBS_KINDS)})")


def obs_dim(kind: str) -> int:
    return len(obs_layout(kind))


def raw_obs_from_arrays(
    own_pos_ned_m: ArrayLike,
    own_vel_ned_mps: ArrayLike,
    bc_pos_ned_m: ArrayLike,
    bc_vel_ned_mps: ArrayLike,
    bc_yaw_rad: ArrayLike,
    has_broadcast: ArrayLike,
    age_s: ArrayLike,
    slot_offset_frd_m: ArrayLike,
) -> NDArray[np.float32]:
    """Raw observations (..., len(RAW_LAYOUT)) float32; arguments as `obs_from_arrays`."""
    own_pos = np.asarray(own_pos_ned_m, dtype=np.float64)
    own_vel = np.asarray(own_vel_ned_mps, dtype=np.float64)
    has = np.asarray(has_broadcast, dtype=bool)
    yaw = np.asarray(bc_yaw_rad, dtype=np.float64)
    offset = np.asarray(slot_offset_frd_m, dtype=np.float64)
    bc_pos = np.asarray(bc_pos_ned_m, dtype=np.float64)
    bc_vel = np.asarray(bc_vel_ned_mps, dtype=np.float64)
    age_a = np.asarray(age_s, dtype=np.float64)
    lead = np.broadcast_shapes(
        own_pos.shape[:-1], own_vel.shape[:-1], bc_pos.shape[:-1], bc_vel.shape[:-1],
        offset.shape[:-1], has.shape, yaw.shape, age_a.shape,
    )
    has = np.broadcast_to(has, lead)
    hf = has.astype(np.float64)
    out = np.zeros((*lead, len(RAW_LAYOUT)), dtype=np.float32)
    rel = np.where(has[..., None], bc_pos - own_pos, 0.0)
    out[..., 0:3] = np.clip(rel, -POS_CLIP_M, POS_CLIP_M)
    out[..., 3:6] = np.where(has[..., None], np.clip(bc_vel, -VEL_CLIP_MPS, VEL_CLIP_MPS), 0.0)
    out[..., 6:9] = np.clip(own_vel, -VEL_CLIP_MPS, VEL_CLIP_MPS)
    out[..., 9] = np.where(has, np.minimum(age_a, AGE_CLIP_S), AGE_CLIP_S)
    out[..., 10] = hf
    out[..., 11] = np.where(has, np.cos(yaw), 0.0)
    out[..., 12] = np.where(has, np.sin(yaw), 0.0)
    out[..., 13:16] = offset
    return out


def build_obs(
    kind: str, own_pos_ned_m: ArrayLike, own_vel_ned_mps: ArrayLike, bc_pos_ned_m: ArrayLike,
    bc_vel_ned_mps: ArrayLike, bc_yaw_rad: ArrayLike, bc_cmd_ned_mps: ArrayLike, bc_phase: ArrayLike,
    has_broadcast: ArrayLike, age_s: ArrayLike, slot_offset_frd_m: ArrayLike, *,
    plan: FlightPlan | None = None, bc_path_s_m: ArrayLike | None = None,
    bc_path_speed_mps: ArrayLike | None = None, bc_hover_index: ArrayLike | None = None,
    bc_hover_elapsed_s: ArrayLike | None = None, predict_age_s: ArrayLike | None = None,
) -> NDArray[np.float32]:
    """Observations of layout `kind` from the same inputs (the raw layout ignores command and
    phase; the plan layout also needs `plan` and the broadcast's plan fields, and predicts over
    `predict_age_s` where given, else over the message's age)."""
    if kind == "raw":
        return raw_obs_from_arrays(
            own_pos_ned_m, own_vel_ned_mps, bc_pos_ned_m, bc_vel_ned_mps, bc_yaw_rad, has_broadcast,
            age_s, slot_offset_frd_m,
        )
    obs_layout(kind)  # raises on an unknown kind
    prediction = None
    if kind in PLAN_KINDS:
        if (plan is None or bc_path_s_m is None or bc_path_speed_mps is None or bc_hover_index is None
                or bc_hover_elapsed_s is None):
            raise ValueError(f"the {kind} observation needs the mission's flight plan and the broadcast's plan fields")
        prediction = plan.predict(bc_pos_ned_m, bc_vel_ned_mps, bc_yaw_rad, bc_path_s_m, bc_path_speed_mps,
                                  bc_hover_index, bc_phase, age_s if predict_age_s is None else predict_age_s,
                                  bc_hover_elapsed_s)
    return obs_from_arrays(
        own_pos_ned_m, own_vel_ned_mps, bc_pos_ned_m, bc_vel_ned_mps, bc_yaw_rad, bc_cmd_ned_mps,
        bc_phase, has_broadcast, age_s, slot_offset_frd_m, prediction, predict_command=kind == "plan_cmd",
    )


def obs_from_views(views: Sequence[FollowerView], kind: str = DEFAULT_OBS_KIND,
                   plan: FlightPlan | None = None) -> NDArray[np.float32]:
    """Observations (N, dim of `kind`) for one control step of N followers (the policy runtime);
    the plan layout needs the mission's `plan`."""
    n = len(views)
    own_pos = np.zeros((n, 3))
    own_vel = np.zeros((n, 3))
    bc_pos = np.zeros((n, 3))
    bc_vel = np.zeros((n, 3))
    bc_cmd = np.zeros((n, 3))
    bc_yaw = np.zeros(n)
    bc_phase = np.zeros(n, dtype=np.int64)
    bc_s = np.full(n, np.nan)
    bc_speed = np.zeros(n)
    bc_hover = np.full(n, -1, dtype=np.int64)
    bc_hover_t = np.zeros(n)
    has = np.zeros(n, dtype=bool)
    age = np.full(n, AGE_CLIP_S)
    predict_age = np.full(n, AGE_CLIP_S)
    offset = np.zeros((n, 3))
    for i, v in enumerate(views):
        own_pos[i] = v.pos_ned_m
        own_vel[i] = v.vel_ned_mps
        offset[i] = v.slot_offset_frd_m
        b = v.last_broadcast
        if b is not None:
            has[i] = True
            bc_pos[i] = b.pos_ned_m
            bc_vel[i] = b.vel_ned_mps
            bc_cmd[i] = b.vel_cmd_ned_mps
            bc_yaw[i] = b.yaw_rad
            bc_phase[i] = b.phase
            bc_s[i], bc_speed[i], bc_hover[i] = b.path_s_m, b.path_speed_mps, b.hover_index
            bc_hover_t[i] = b.hover_elapsed_s
            age[i] = v.broadcast_age_s if math.isfinite(v.broadcast_age_s) else AGE_CLIP_S
            predict_age[i] = age[i]
            if (kind in PLAN_KINDS and not math.isfinite(b.path_s_m) and v.cruise_start_ns is not None
                    and v.t_ns >= v.cruise_start_ns):
                # The newest broadcast is from the hold before the cruise (no plan point), but the
                # follower knows the cruise has started: the master left its hold then, from rest at
                # the plan's start. Without this, a follower whose link drops at the go predicts a
                # master still holding and falls back into the slot behind it.
                bc_s[i], bc_speed[i], bc_hover[i], bc_hover_t[i] = 0.0, 0.0, 0, 0.0
                bc_phase[i] = int(Phase.CRUISE)
                predict_age[i] = ns_to_s(v.t_ns - v.cruise_start_ns)
    return build_obs(kind, own_pos, own_vel, bc_pos, bc_vel, bc_yaw, bc_cmd, bc_phase, has, age, offset,
                     plan=plan, bc_path_s_m=bc_s, bc_path_speed_mps=bc_speed, bc_hover_index=bc_hover,
                     bc_hover_elapsed_s=bc_hover_t, predict_age_s=predict_age)
