"""The radio channel of a mission: simulated loss, bursts and delay against the closed forms.

For the mission's `radio:` section (or `--burst` / `--extra-loss` / `--latency` / `--jitter`
overrides) at one distance: the SINR outage against 1 - exp(-theta (N + I) d^alpha / P), the
extra loss, the Gilbert-Elliott process alone (no fading, no extra loss) against its stationary
loss and mean burst length, the whole link's loss, the delay against eq. 8 + latency + jitter,
and the channel's throughput (packets per CPU second through `Channel.send` + `release`, all
links of a broadcast in one vectorised call). Standard errors come from the spread across the
independent links, so they hold however correlated one link's packets are.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from fieldbci.core.units import period_ns
from fieldbci.errors import FieldbciError
from fieldbci.mission import load_mission
from fieldbci.mission.schema import Burst, Radio
from fieldbci.radio.burst import mean_burst_packets, measured_bursts, stationary_loss
from fieldbci.radio.channel import Channel
from fieldbci.radio.link import outage_probability

REPO = Path(__file__).resolve().parents[2]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mission", default=str(REPO / "missions" / "tiny.yaml"), help="mission whose radio: section to use")
    p.add_argument("--distance", type=float, default=3.0, help="link distance (m, default 3: one slot spacing)")
    p.add_argument("--links", type=int, default=400, help="independent links (default 400)")
    p.add_argument("--packets", type=int, default=1000, help="packets per link at radio.broadcast_hz (default 1000)")
    p.add_argument("--burst", metavar="JSON", help='override radio.burst, e.g. \'{"good_to_bad_hz": 0.5, "bad_to_good_hz": 1.0}\'')
    p.add_argument("--extra-loss", type=float, help="override radio.extra_loss")
    p.add_argument("--latency", type=float, help="override radio.latency_s")
    p.add_argument("--jitter", type=float, help="override radio.jitter_s")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")


def _radio(args: argparse.Namespace) -> Radio:
    base = load_mission(args.mission).radio.model_dump()
    if args.burst is not None:
        try:
            base["burst"] = json.loads(args.burst)
        except ValueError as exc:
            raise FieldbciError(f"--burst is not JSON: {exc}") from None
    for key, val in (("extra_loss", args.extra_loss), ("latency_s", args.latency), ("jitter_s", args.jitter)):
        if val is not None:
            base[key] = val
    try:
        return Radio.model_validate(base)
    except ValidationError as exc:
        bad = "; ".join(f"radio.{'.'.join(str(x) for x in e['loc'])}: {e['msg']}" for e in exc.errors())
        raise FieldbciError(f"bad radio override: {bad}") from None


def _run(radio: Radio, links: int, packets: int, distance_m: float, seed: int) -> dict[str, NDArray[Any]]:
    """Every packet's fate, (packets, links) arrays, and the CPU time of the channel calls."""
    ch = Channel(radio, links, seed)
    dt_ns = period_ns(radio.broadcast_hz)
    d = np.full(links, distance_m)
    out = {k: np.zeros((packets, links), dtype=bool) for k in ("delivered", "outage", "extra", "burst")}
    extra_delay = np.zeros((packets, links))
    tx_delay = np.full((packets, links), np.nan)
    c0 = time.process_time()  # CPU time: the steady figure on a shared machine
    for k in range(packets):
        ch.release(k * dt_ns)
        pk = ch.send(k * dt_ns, d)
        out["delivered"][k], out["outage"][k] = pk.delivered, pk.outage
        out["extra"][k], out["burst"][k] = pk.extra_drop, pk.burst_drop
        extra_delay[k] = pk.extra_delay_s
        tx_delay[k] = np.where(pk.outage, np.nan, pk.tx_delay_s)
    cpu = time.process_time() - c0
    return {**out, "extra_delay_s": extra_delay, "tx_delay_s": tx_delay, "cpu_s": np.array(cpu)}


def _mean_se(x: NDArray[Any]) -> tuple[float, float]:
    """Mean over (packets, links) and its standard error from the per-link means."""
    per_link = np.nanmean(x.astype(np.float64), axis=0)
    return float(np.nanmean(x.astype(np.float64))), float(np.nanstd(per_link, ddof=1) / math.sqrt(x.shape[1]))


def figures(radio: Radio, links: int, packets: int, distance_m: float, seed: int) -> dict[str, Any]:
    full = _run(radio, links, packets, distance_m, seed)
    passed = ~full["outage"]
    p_out = float(outage_probability(distance_m, radio))
    res: dict[str, Any] = {
        "radio": radio.model_dump(), "distance_m": distance_m, "links": links, "packets_per_link": packets,
        "outage": {"analytic": p_out, "simulated": _mean_se(full["outage"])},
        "extra_loss": {"configured": radio.extra_loss,
                       "simulated_among_passed": float(full["extra"][passed].mean()) if passed.any() else None},
    }
    burst_loss = 0.0
    if radio.burst is not None:
        b: Burst = radio.burst
        alone = radio.model_copy(update={"rayleigh_fading": False, "extra_loss": 0.0, "tx_power_w": 1e6})
        ge = _run(alone, links, packets, 1.0, seed + 1)
        lost = ~ge["delivered"]
        burst_loss = stationary_loss(b)
        res["burst"] = {
            "stationary_loss": {"analytic": burst_loss, "simulated": _mean_se(lost)},
            "mean_burst_packets": {"analytic": mean_burst_packets(b, 1.0 / radio.broadcast_hz), "simulated": measured_bursts(lost)[:2]},
        }
    total = 1.0 - (1.0 - p_out) * (1.0 - radio.extra_loss) * (1.0 - burst_loss)
    res["total_loss"] = {"analytic": total, "simulated": _mean_se(~full["delivered"])}
    ok = full["delivered"]
    ex = full["extra_delay_s"]
    res["delay"] = {
        "eq8_mean_s": float(np.nanmean(full["tx_delay_s"])),
        "extra_mean_s": float(ex.mean()), "extra_min_s": float(ex.min()), "extra_max_s": float(ex.max()),
        "configured_latency_s": radio.latency_s, "configured_jitter_s": radio.jitter_s,
        "delivered_mean_s": float(np.nanmean(np.where(ok, full["tx_delay_s"] + ex, np.nan))) if ok.any() else None,
    }
    cpu = max(float(full["cpu_s"]), 1e-9)
    res["speed"] = {"packets_per_cpu_s": links * packets / cpu, "cpu_us_per_send": 1e6 * cpu / packets}
    return res


def _pm(pair: tuple[float, float]) -> str:
    return f"{pair[0]:.4f} +- {pair[1]:.4f}"


def run(args: argparse.Namespace) -> int:
    if args.links < 2 or args.packets < 2:
        raise FieldbciError("--links and --packets must be >= 2")
    if not args.distance > 0:
        raise FieldbciError(f"--distance must be > 0, got {args.distance}")
    radio = _radio(args)
    f = figures(radio, args.links, args.packets, args.distance, args.seed)
    if args.json:
        print(json.dumps(f, indent=1))
        return 0
    print(f"radio channel at {args.distance:g} m, {args.links} links x {args.packets} packets at {radio.broadcast_hz:g} Hz "
          f"(simulated: mean +- standard error)")
    print(f"  SINR outage       analytic {f['outage']['analytic']:.4f}   simulated {_pm(f['outage']['simulated'])}")
    sim_x = f["extra_loss"]["simulated_among_passed"]
    print(f"  extra loss        configured {radio.extra_loss:.4f}   simulated {'n/a' if sim_x is None else f'{sim_x:.4f}'}")
    if "burst" in f:
        b = f["burst"]
        print(f"  burst loss alone  analytic {b['stationary_loss']['analytic']:.4f}   simulated {_pm(b['stationary_loss']['simulated'])}")
        print(f"  mean burst        analytic {b['mean_burst_packets']['analytic']:.3f} packets   "
              f"simulated {_pm(b['mean_burst_packets']['simulated'])}")
    print(f"  total loss        analytic {f['total_loss']['analytic']:.4f}   simulated {_pm(f['total_loss']['simulated'])}")
    d = f["delay"]
    print(f"  delay             eq. 8 {1e3 * d['eq8_mean_s']:.3f} ms + extra mean {1e3 * d['extra_mean_s']:.2f} ms "
          f"(range {1e3 * d['extra_min_s']:.2f}-{1e3 * d['extra_max_s']:.2f}; latency {1e3 * radio.latency_s:g} ms, "
          f"jitter +-{1e3 * radio.jitter_s:g} ms)")
    s = f["speed"]
    print(f"  speed             {s['packets_per_cpu_s'] / 1e6:.2f} M packets per CPU second, "
          f"{s['cpu_us_per_send']:.0f} us CPU per {args.links}-link send + release")
    return 0
