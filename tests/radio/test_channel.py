"""The one radio channel: the paper's outage, extra loss, Gilbert-Elliott bursts against
their closed forms, latency and jitter, the newest-sent receiver, per-link reset.

Statistical tolerances are 4 standard errors computed from the sample: links are
independent, so the spread across links of each link's own figure carries whatever
correlation the packets of one link have (batch means).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from fieldbci.mission.schema import Burst, Radio
from fieldbci.radio.burst import (
    mean_burst_packets,
    measured_bursts,
    p_bad_after,
    stationary_bad_fraction,
    stationary_loss,
)
from fieldbci.radio.channel import Channel
from fieldbci.radio.link import outage_probability, transmit

NS = 1_000_000_000
CLEAR = {"rayleigh_fading": False}  # no fading: at 3 m the SINR is far above threshold, no outage


def _run(radio: Radio, links: int, packets: int, period_s: float, seed: int = 0,
         times_s: NDArray[np.float64] | None = None) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Send `packets` on `links` links at 3 m; returns (delivered, burst_bad), (packets, links)."""
    ch = Channel(radio, links, seed)
    t = np.arange(packets) * period_s if times_s is None else times_s
    ok = np.zeros((packets, links), dtype=bool)
    bad = np.zeros((packets, links), dtype=bool)
    for k in range(packets):
        pk = ch.send(int(round(t[k] * NS)), np.full(links, 3.0))
        ok[k] = pk.delivered
        if pk.burst_bad is not None:
            bad[k] = pk.burst_bad
    return ok, bad


def _loss_and_se(lost: NDArray[np.bool_]) -> tuple[float, float]:
    """Loss fraction over (packets, links) and its standard error from the per-link means."""
    per_link = lost.mean(axis=0)
    return float(lost.mean()), float(per_link.std(ddof=1) / math.sqrt(lost.shape[1]))


def test_defaults_are_the_paper_link_with_the_same_draws() -> None:
    radio = Radio()
    d = np.full(50_000, 3.0)
    ch = Channel(radio, d.shape, seed=[3, 99])
    pk = ch.send(0, d)
    legacy = transmit(d, radio, np.random.default_rng([3, 99]))
    # The channel draws what `transmit` drew before it existed: shipped results do not move.
    np.testing.assert_array_equal(pk.delivered, legacy.delivered)
    np.testing.assert_array_equal(pk.delay_s, legacy.delay_s)
    np.testing.assert_array_equal(pk.energy_j, legacy.energy_j)
    p3 = float(outage_probability(3.0, radio))
    assert 0.26 < p3 < 0.28  # DESIGN.md: 27 % at 3 m
    se = math.sqrt(p3 * (1 - p3) / d.size)
    assert abs((1.0 - pk.delivered.mean()) - p3) < 4 * se
    assert pk.burst_bad is None and not pk.extra_drop.any() and np.all(pk.extra_delay_s == 0.0)
    assert [pk.drop_cause(i) for i in np.flatnonzero(~pk.delivered)[:3]] == ["outage"] * 3


@pytest.mark.parametrize("fading", [False, True])
def test_extra_loss_rate_and_it_leaves_the_fading_draws_alone(fading: bool) -> None:
    base = Radio(rayleigh_fading=fading)
    lossy = base.model_copy(update={"extra_loss": 0.2})
    d = np.full(40_000, 3.0)
    a, b = Channel(base, d.shape, 11).send(0, d), Channel(lossy, d.shape, 11).send(0, d)
    np.testing.assert_array_equal(a.sinr_db, b.sinr_db)  # extra loss has its own stream
    p_out = float(outage_probability(3.0, base))
    expect = 1.0 - (1.0 - p_out) * (1.0 - 0.2)
    se = math.sqrt(expect * (1 - expect) / d.size)
    assert abs((1.0 - b.delivered.mean()) - expect) < 4 * se
    assert np.all(b.delivered <= a.delivered)  # only ever removes packets
    assert abs(b.extra_drop.mean() - 0.2 * (1.0 - p_out)) < 4 * se
    assert b.energy_j.sum() == a.energy_j.sum()  # a dropped packet was still sent


@pytest.mark.parametrize(
    "burst",
    [Burst(good_to_bad_hz=0.5, bad_to_good_hz=1.0, bad_loss=1.0, good_loss=0.0),
     Burst(good_to_bad_hz=2.0, bad_to_good_hz=3.0, bad_loss=0.8, good_loss=0.05)],
)
def test_gilbert_elliott_stationary_loss_and_mean_burst_length(burst: Burst) -> None:
    period = 0.1  # 10 Hz broadcasts
    radio = Radio(**CLEAR, burst=burst)
    ok, bad = _run(radio, links=400, packets=1000, period_s=period, seed=5)
    lost = ~ok
    loss, se = _loss_and_se(lost)
    assert abs(loss - stationary_loss(burst)) < 4 * se, (loss, stationary_loss(burst), se)
    frac_bad, se_bad = _loss_and_se(bad)
    assert abs(frac_bad - stationary_bad_fraction(burst)) < 4 * se_bad
    mean, se_b, n_runs = measured_bursts(lost)
    expect = mean_burst_packets(burst, period)
    assert n_runs > 10_000 and abs(mean - expect) < 4 * se_b, (mean, expect, se_b)
    # The bursts are real: an i.i.d. loss at the same rate would have runs of 1 / (1 - loss).
    assert mean > 1.0 / (1.0 - loss) + 8 * se_b


def test_burst_state_evolves_exactly_over_irregular_gaps() -> None:
    """Packets alternately 0.05 s and 1.5 s apart: the chance a bad link is still bad is the
    exact exp(-(a + b) dt) law for each gap (a per-step Bernoulli would get the long gap wrong)."""
    burst = Burst(good_to_bad_hz=0.5, bad_to_good_hz=1.0)
    gaps = np.tile([0.05, 1.5], 600)
    t = np.concatenate([[0.0], np.cumsum(gaps)])[:-1]
    _, bad = _run(Radio(**CLEAR, burst=burst), links=300, packets=len(t), period_s=0.0, seed=9, times_s=t)
    for first, dt in ((0, 0.05), (1, 1.5)):  # pairs (k, k+1) whose gap is dt
        prev, nxt = bad[first:-1:2], bad[first + 1::2][: len(bad[first:-1:2])]
        for state in (0, 1):
            sel = prev == bool(state)
            p_hat = float(nxt[sel].mean())
            p = float(p_bad_after(burst, float(state), dt))
            # Per-link estimates are independent: their spread gives the standard error.
            per_link = np.array([nxt[:, j][sel[:, j]].mean() for j in range(sel.shape[1]) if sel[:, j].sum() > 5])
            se = per_link.std(ddof=1) / math.sqrt(len(per_link))
            assert abs(p_hat - p) < 4 * se + 0.002, (dt, state, p_hat, p, se)


def test_latency_and_jitter_are_delivered_as_configured() -> None:
    radio = Radio(**CLEAR, latency_s=0.2, jitter_s=0.05)
    n = 20_000
    ch = Channel(radio, n, seed=2)
    pk = ch.send(0, np.full(n, 3.0))
    extra = pk.extra_delay_s
    assert extra.min() >= 0.15 and extra.max() <= 0.25
    sd = 0.05 / math.sqrt(3.0)  # uniform on +-0.05
    assert abs(extra.mean() - 0.2) < 4 * sd / math.sqrt(n)
    assert abs(extra.std() - sd) < 0.05 * sd
    np.testing.assert_allclose(pk.delay_s, pk.tx_delay_s + extra)
    assert 4e-4 < pk.tx_delay_s.mean() < 1.4e-3  # eq. 8 on top
    # Each packet shows up exactly at its arrival time, not a nanosecond before.
    arrive = np.round(pk.delay_s * NS).astype(np.int64)
    order = np.argsort(arrive)
    for k in order[:: n // 50]:
        before = ch.release(arrive[k] - 1)
        assert not before[k] and not ch.has[k]
        assert ch.release(arrive[k])[k] and ch.has[k] and ch.newest_sent_ns[k] == 0
    assert ch.mean_delay_s == pytest.approx(float(pk.delay_s.mean()), rel=1e-12)
    # Jitter wider than the latency is clipped at 0, as netem does: a mass at no extra delay.
    ex = Channel(Radio(**CLEAR, latency_s=0.01, jitter_s=0.05), n, seed=3).send(0, np.full(n, 3.0)).extra_delay_s
    assert ex.min() == 0.0 and abs(float((ex == 0.0).mean()) - 0.4) < 4 * math.sqrt(0.24 / n)


def test_receiver_keeps_the_newest_sent_under_reordering() -> None:
    radio = Radio(**CLEAR, latency_s=0.1, jitter_s=0.08)
    links = 4
    ch = Channel(radio, links, seed=4, payload={"seq": ((), np.int64)})
    period_ns = 20_000_000  # 50 Hz: packets overlap in flight and overtake each other
    sent: list[tuple[int, NDArray[np.int64]]] = []
    reordered = 0
    for k in range(400):
        t = k * period_ns
        changed = ch.release(t)
        arrived = [(s, arr) for s, arr in sent]
        for j in range(links):
            got = [s for s, arr in arrived if arr[j] <= t]
            if got:
                assert ch.newest_sent_ns[j] == max(got) and ch.newest["seq"][j] == max(got) // period_ns
            else:
                assert not ch.has[j]
        assert not np.any(changed & ~ch.has)
        pk = ch.send(t, np.full(links, 3.0), payload={"seq": k})
        sent.append((t, np.where(pk.delivered, t + np.round(pk.delay_s * NS).astype(np.int64), np.iinfo(np.int64).max)))
    arr = np.stack([a for _, a in sent])  # (packets, links) arrival times
    reordered = int((np.diff(arr, axis=0) < 0).sum())
    assert reordered > 100  # jitter made later-sent packets arrive first, often
    assert ch.slots_per_link >= 8  # the in-flight store grew to hold them


def test_clear_resets_only_the_given_links() -> None:
    radio = Radio(**CLEAR, latency_s=0.5, burst=Burst(good_to_bad_hz=1.0, bad_to_good_hz=1.0, bad_loss=0.0))
    ch = Channel(radio, (2, 3), seed=1, payload={"x": ((2,), np.float64)})
    ch.send(np.array([[0], [0]]), np.full(6, 3.0), payload={"x": np.arange(12.0).reshape(6, 2)})
    ch.release(NS)
    assert ch.has.all()
    np.testing.assert_array_equal(ch.newest["x"], np.arange(12.0).reshape(2, 3, 2))
    ch.send(2 * NS, np.full(6, 3.0), payload={"x": 0.0})
    ch.clear(np.array([True, False])[:, None])
    assert not ch.has[0].any() and ch.has[1].all()
    assert np.all(ch._last_ns[0] == -1) and np.all(ch._last_ns[1] == 2 * NS)
    assert ch.release(3 * NS).tolist() == [[False] * 3, [True] * 3]  # env 0's packets were dropped
    assert ch.sent.tolist() == [[2] * 3, [2] * 3]  # counters keep counting
    # Only the envs that are due send: `where` picks links, inputs are per picked link.
    pk = ch.send(4 * NS, [1.0, 2.0, 3.0], where=np.array([False, True])[:, None], payload={"x": 1.0})
    assert pk.distance_m.tolist() == [1.0, 2.0, 3.0] and ch.sent.tolist() == [[2] * 3, [3] * 3]
    with pytest.raises(ValueError, match=r"payload fields missing: \['x'\]"):
        ch.send(5 * NS, np.full(6, 3.0))
