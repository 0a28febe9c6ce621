"""Gilbert-Elliott burst loss in continuous (sim) time: exact transition probabilities and
the closed forms the tests and docs compare against.

A link is a two-state Markov process, good (0) and bad (1), leaving good at rate
a = `good_to_bad_hz` and bad at rate b = `bad_to_good_hz`. With lambda = a + b and the
stationary bad fraction pi = a / lambda, the probability of being bad dt seconds after a
known state s in {0, 1} is exactly

    P(bad at t + dt | s at t) = pi + (s - pi) exp(-lambda dt),

which covers both rows of the transition matrix and needs no small-step approximation:
packets may be sent at any (irregular) instants. A link with no state yet (its first
packet, or after a reset) is drawn from the stationary distribution, P(bad) = pi.
A packet sent while bad is dropped with probability `bad_loss`, while good with `good_loss`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fieldbci.mission.schema import Burst


def stationary_bad_fraction(burst: Burst) -> float:
    """pi = good_to_bad / (good_to_bad + bad_to_good): long-run fraction of time spent bad."""
    return burst.good_to_bad_hz / (burst.good_to_bad_hz + burst.bad_to_good_hz)


def p_bad_after(burst: Burst, prev_bad: ArrayLike, dt_s: ArrayLike) -> NDArray[np.float64]:
    """P(bad) `dt_s` after a link was in state `prev_bad` (1 bad, 0 good, NaN unknown:
    stationary). Shapes broadcast; `dt_s` below 0 counts as 0."""
    pi = stationary_bad_fraction(burst)
    lam = burst.good_to_bad_hz + burst.bad_to_good_hz
    s = np.asarray(prev_bad, dtype=np.float64)
    decay = np.exp(-lam * np.maximum(np.asarray(dt_s, dtype=np.float64), 0.0))
    return np.where(np.isnan(s), pi, pi + (np.nan_to_num(s) - pi) * decay)


def stationary_loss(burst: Burst) -> float:
    """Long-run probability that the burst process drops a packet (alone, before SINR)."""
    pi = stationary_bad_fraction(burst)
    return pi * burst.bad_loss + (1.0 - pi) * burst.good_loss


def mean_burst_packets(burst: Burst, period_s: float) -> float:
    """Mean length (in packets) of a run of consecutive burst drops, packets every `period_s`.

    The drops are a hidden Markov chain: P(state s, then s') = pi_s T[s, s'] with the exact
    transition matrix T over one period, and a drop in state s has probability l_s. A run
    starts where a kept packet is followed by a dropped one, so the mean run length is
    P(drop) / P(keep, then drop).
    """
    pi = stationary_bad_fraction(burst)
    p = np.array([1.0 - pi, pi])
    t_bad = np.array([p_bad_after(burst, 0.0, period_s), p_bad_after(burst, 1.0, period_s)], dtype=np.float64)
    trans = np.column_stack([1.0 - t_bad, t_bad])  # rows: from good, from bad
    loss = np.array([burst.good_loss, burst.bad_loss])
    p_drop = float(p @ loss)
    p_start = float(((p * (1.0 - loss)) @ trans) @ loss)
    return p_drop / p_start if p_start > 0.0 else float("inf")


def measured_bursts(lost: NDArray[np.bool_]) -> tuple[float, float, int]:
    """Mean run length of consecutive losses in `lost` (packets, links), its standard error and
    the number of runs that start in the record.

    The estimator is the one the closed form is: drops per packet over run starts per packet
    (a start is a drop after a kept packet), both counted from the second packet on. Both
    counts are unbiased for a stationary process, so runs cut by the ends of the record need no
    special case (dropping or truncating them would favour short runs: a long run is the more
    likely to straddle an end). The standard error is the delta-method one of that ratio with
    links as the independent units, so the correlation within a link is accounted for.
    """
    lost = np.asarray(lost, dtype=bool)
    starts = (lost[1:] & ~lost[:-1]).sum(axis=0)
    drops = lost[1:].sum(axis=0).astype(np.float64)
    total = int(starts.sum())
    if total == 0 or len(starts) < 2:
        return float("nan"), float("nan"), total
    r = float(drops.sum() / total)
    se = float(np.sqrt((drops - r * starts).var(ddof=1) / len(starts)) / starts.mean())
    return r, se, total
