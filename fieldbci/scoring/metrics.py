"""The metrics of DESIGN.md as pure functions of arrays (units in the names).

Everything here works on plain numpy arrays so each metric can be checked against a hand
computation; `fieldbci.scoring.trial` pulls the arrays out of a flight log.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

# The correct action of the normalized reward lives with the formation geometry.
from fieldbci.core.units import NS_PER_S
from fieldbci.mission.formation import rigid_slot_velocity_ned_mps as rigid_slot_velocity_ned_mps
from fieldbci.mission.schema import Radio
from fieldbci.radio.compute import compute_energy_j
from fieldbci.radio.link import db_to_linear, rate_bps, tx_energy_j

NS = NS_PER_S
# A follower command older than this no longer counts as "what it commands now" (a follower
# that stopped commanding must not keep scoring with its last setpoint).
STALE_COMMAND_S = 0.25


def commanded_yaw_rate_radps(t_ns: NDArray[np.int64], yaw_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """The yaw rate a heading command implies, for logs that carry only the heading.

    Sample j gets wrap(yaw_j - yaw_(j-1)) / (t_j - t_(j-1)): what the SITL master itself
    derives for its followers. `t_ns` sorted; the first sample, samples without a heading
    (NaN: position or land setpoints) and their successors get 0."""
    rate = np.zeros(len(t_ns))
    if len(t_ns) < 2:
        return rate
    dt_s = np.diff(t_ns).astype(np.float64) / NS
    dyaw = np.angle(np.exp(1j * np.diff(yaw_rad)))  # wrapped to (-pi, pi]; NaN stays NaN
    ok = np.isfinite(dyaw) & (dt_s > 0)
    rate[1:][ok] = dyaw[ok] / dt_s[ok]
    return rate


def normalized_reward(
    master_t_ns: NDArray[np.int64],
    master_vel_ned_mps: NDArray[np.float64],
    followers: list[tuple[NDArray[np.int64], NDArray[np.float64]]],
    *,
    tolerance_mps: float,
    delay_s: float,
    t0_ns: int,
    t1_ns: int,
    stale_s: float = STALE_COMMAND_S,
) -> tuple[float | None, list[float | None]]:
    """The imitation score of DESIGN.md.

    At each master control step t in [t0_ns, t1_ns], follower i scores +1 when its command
    at t (its newest setpoint at or before t, at most `stale_s` or three of its median
    command periods old) is within
    `tolerance_mps` (Euclidean) of the master's command at some instant of [t - delay_s, t].
    Commands are held between steps, so the master commands in that window are the one
    active at t - delay_s and every one issued in (t - delay_s, t]. The master compared
    with itself scores every step: the result is sum(hits) / (n_followers x master steps).
    `master_vel_ned_mps` (T, 3) is that command, the same for every follower (the
    paper-literal `normalized_reward_master_cmd`); (T, N, 3) gives follower i its own
    reference at each master step, the correct action of `rigid_slot_velocity_ned_mps`
    (DESIGN's `normalized_reward`).
    Returns (swarm score, per-follower scores); None where there is no master step.
    """
    order = np.argsort(master_t_ns, kind="stable")
    mt, mv = master_t_ns[order], master_vel_ned_mps[order]
    steps = mt[(mt >= t0_ns) & (mt <= t1_ns)]
    if len(steps) == 0 or not followers:
        return None, [None] * len(followers)
    d_ns = int(round(delay_s * NS))
    j_hi = np.searchsorted(mt, steps, side="right") - 1
    j_lo = np.maximum(np.searchsorted(mt, steps - d_ns, side="right") - 1, 0)
    width = int((j_hi - j_lo).max()) + 1
    if mv.ndim == 3 and mv.shape[1] != len(followers):
        raise ValueError(f"reference velocities for {mv.shape[1]} followers, {len(followers)} given")
    per: list[float | None] = []
    for i, (ft, fv) in enumerate(followers):
        ref = mv[:, i] if mv.ndim == 3 else mv
        fo = np.argsort(ft, kind="stable")
        ft, fv = ft[fo], fv[fo]
        fi = np.searchsorted(ft, steps, side="right") - 1
        has = fi >= 0
        fi_c = np.maximum(fi, 0)
        if len(ft):
            # Stale after stale_s, or three of the follower's own control periods when it
            # commands slower in sim time (a SITL flight faster than real time).
            period = float(np.median(np.diff(ft))) if len(ft) > 1 else 0.0
            has &= (steps - ft[fi_c]) <= max(int(round(stale_s * NS)), int(3 * period))
            vf = fv[fi_c]
        else:
            vf = np.zeros((len(steps), 3))
        hit = np.zeros(len(steps), dtype=bool)
        tol2 = tolerance_mps * tolerance_mps
        for w in range(width):
            j = j_hi - w
            inside = j >= j_lo
            diff = vf - ref[np.maximum(j, 0)]
            hit |= inside & (np.einsum("ti,ti->t", diff, diff) <= tol2)
        hit &= has
        per.append(float(hit.sum()) / len(steps))
    total = float(np.mean([p for p in per if p is not None]))
    return total, per


def in_intervals(t_ns: NDArray[np.int64], intervals: list[tuple[int, int]]) -> NDArray[np.bool_]:
    """Mask of times inside any closed interval [a, b]."""
    mask = np.zeros(len(t_ns), dtype=bool)
    for a, b in intervals:
        mask |= (t_ns >= a) & (t_ns <= b)
    return mask


def subtract_intervals(base: tuple[int, int], holes: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """[a, b] minus the open holes: the cruise legs between hovers."""
    out: list[tuple[int, int]] = []
    cur = base[0]
    for a, b in sorted(holes):
        if b <= cur:
            continue
        if a > cur:
            out.append((cur, min(a, base[1])))
        cur = max(cur, b)
        if cur >= base[1]:
            break
    if cur < base[1]:
        out.append((cur, base[1]))
    return [(a, b) for a, b in out if b > a]


@dataclass(frozen=True)
class MissionTimes:
    """Phase times from /mission (ns); None where the log never reached them."""

    cruise_start_ns: int | None
    cruise_end_ns: int | None
    hovers: list[tuple[int, int | None]]  # (hover_start, hover_end) in order
    end_ns: int | None  # later of the last hover's end and cruise_end

    @property
    def completion_time_s(self) -> float | None:
        if self.cruise_start_ns is None or self.end_ns is None:
            return None
        return (self.end_ns - self.cruise_start_ns) / NS


def mission_times(t_ns: NDArray[np.int64], phases: list[str], hover_index: list[int | None], n_hover_points: int) -> MissionTimes:
    """Completion-time rule: from `cruise_start` to the end of the last hover point or
    `cruise_end`, whichever is later. The end of a hover is logged only once the formation
    settled (or the settle timeout ran out), so a slow formation lengthens the mission.
    A log that stops before the last hover point's end (or cruise_end) has no end."""
    order = np.argsort(t_ns, kind="stable")
    cruise_start = cruise_end = None
    starts: dict[int, int] = {}
    ends: dict[int, int] = {}
    n_started = 0
    for i in order:
        t, ph, hi = int(t_ns[i]), phases[i], hover_index[i]
        if ph == "cruise_start" and cruise_start is None:
            cruise_start = t
        elif ph == "cruise_end":
            cruise_end = t
        elif ph == "hover_start":
            idx = n_started if hi is None else int(hi)
            starts.setdefault(idx, t)
            n_started += 1
        elif ph == "hover_end":
            idx = (max(starts) if starts else 0) if hi is None else int(hi)
            ends[idx] = t
    hovers = [(starts[i], ends.get(i)) for i in sorted(starts)]
    last_hover_end = ends.get(n_hover_points - 1) if n_hover_points else None
    if n_hover_points == 0:
        end = cruise_end
    elif last_hover_end is None and cruise_end is None:
        end = None
    else:
        end = max(x for x in (last_hover_end, cruise_end) if x is not None)
    return MissionTimes(cruise_start, cruise_end, hovers, end)


def match_times(ref_t_ns: NDArray[np.int64], t_ns: NDArray[np.int64], tol_ns: int = 10_000_000) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """For each reference time, the index of the nearest sample in sorted `t_ns` and
    whether it lies within `tol_ns` (truth of all vehicles is logged at the same ticks)."""
    if len(t_ns) == 0:
        return np.zeros(len(ref_t_ns), dtype=np.int64), np.zeros(len(ref_t_ns), dtype=bool)
    i = np.clip(np.searchsorted(t_ns, ref_t_ns), 0, len(t_ns) - 1)
    j = np.maximum(i - 1, 0)
    pick = np.where(np.abs(t_ns[j] - ref_t_ns) < np.abs(t_ns[i] - ref_t_ns), j, i)
    return pick.astype(np.int64), np.abs(t_ns[pick] - ref_t_ns) <= tol_ns


def computation_energy_j(compute_cycles: NDArray[np.float64], cpu_hz: float, xi: float) -> float:
    """Eqs. (4)-(5) summed over steps: sum_t xi * cycles_t * f^2 (J)."""
    return float(np.sum(compute_energy_j(compute_cycles, cpu_hz, xi)))


def communication_energy_j(sinr_db: NDArray[np.float64], delivered: NDArray[np.bool_], bits: NDArray[np.float64], radio: Radio) -> NDArray[np.float64]:
    """Eqs. (6)-(9) per transmission: E = P_tx * bits / R with R = B log2(1 + SINR).

    A packet lost to an outage (SINR below threshold) was still sent, at the rate the link
    aimed for: the threshold rate R(theta), as in `fieldbci.radio.link.transmit`. One that
    reached the threshold but was then dropped (`radio.extra_loss`, a burst) was sent at
    R(SINR), like a delivered one. `sinr_db` NaN (logged null: -inf dB) only occurs on lost
    packets."""
    theta = float(db_to_linear(radio.sinr_threshold_db))
    g = db_to_linear(np.nan_to_num(sinr_db, nan=-1e3))
    gamma = np.where(delivered | (g >= theta), g, theta)
    return tx_energy_j(bits, rate_bps(gamma, radio), radio.tx_power_w)


def propulsion_energy_j(t_ns: NDArray[np.int64], power_w: NDArray[np.float64]) -> float:
    """Trapezoidal integral of motor power over the samples (J)."""
    if len(t_ns) < 2:
        return 0.0
    t_s = (t_ns - t_ns[0]) / NS
    return float(np.sum(0.5 * (power_w[1:] + power_w[:-1]) * np.diff(t_s)))


@dataclass(frozen=True)
class Separation:
    min_m: float | None
    min_pair: tuple[int, int] | None
    min_t_ns: int | None
    violations: int  # episodes: a pair going below the limit
    violation_s: float  # time below the limit, summed over pairs
    per_vehicle_min_m: list[float | None]
    series_t_ns: NDArray[np.int64]
    series_min_m: NDArray[np.float64]  # min pairwise distance at each tick


def separation(t_ns: NDArray[np.int64], pos_ned_m: NDArray[np.float64], airborne: NDArray[np.bool_], min_sep_m: float) -> Separation:
    """Pairwise separation over ticks: pos (T, V, 3), airborne (T, V); a pair counts at a
    tick when at least one of the two is airborne (the ground row is not a near miss).
    NaN positions (a vehicle missing at a tick) are ignored."""
    n_t, n_v = pos_ned_m.shape[:2]
    iu = np.triu_indices(n_v, 1)
    # One pair at a time: (T, P) distances without a (T, V, V, 3) temporary.
    dp = np.empty((n_t, len(iu[0])))
    for p, (i, j) in enumerate(zip(iu[0].tolist(), iu[1].tolist(), strict=True)):
        diff = pos_ned_m[:, i] - pos_ned_m[:, j]
        dist = np.sqrt(np.einsum("ti,ti->t", diff, diff))
        counts = (airborne[:, i] | airborne[:, j]) & ~np.isnan(dist)
        dp[:, p] = np.where(counts, dist, np.inf)
    series = dp.min(axis=1) if dp.shape[1] else np.full(n_t, np.inf)
    if not np.isfinite(series).any():
        return Separation(None, None, None, 0, 0.0, [None] * n_v, t_ns, series)
    ti, pi = np.unravel_index(int(np.argmin(dp)), dp.shape)
    below = dp < min_sep_m
    rising = below & ~np.vstack([np.zeros((1, dp.shape[1]), dtype=bool), below[:-1]])
    dt_s = np.diff(t_ns, append=t_ns[-1]) / NS if n_t > 1 else np.zeros(n_t)
    per_v: list[float | None] = []
    pair_min = dp.min(axis=0) if n_t else np.full(len(iu[0]), np.inf)
    for k in range(n_v):
        mine = pair_min[(iu[0] == k) | (iu[1] == k)]
        m = float(mine.min()) if mine.size else np.inf
        per_v.append(m if np.isfinite(m) else None)
    return Separation(
        min_m=float(dp[ti, pi]),
        min_pair=(int(iu[0][pi]), int(iu[1][pi])),
        min_t_ns=int(t_ns[ti]),
        violations=int(rising.sum()),
        violation_s=float((below * dt_s[:, None]).sum()),
        per_vehicle_min_m=per_v,
        series_t_ns=t_ns,
        series_min_m=series,
    )
