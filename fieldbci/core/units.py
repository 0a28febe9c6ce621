"""Unit constants. SI everywhere in fieldbci; these exist for the boundaries (JSBSim, MAVLink)."""

from __future__ import annotations

FT_TO_M = 0.3048
M_TO_FT = 1.0 / FT_TO_M
NS_PER_S = 1_000_000_000
# t_ns * S_PER_NS is not t_ns / NS_PER_S: 1e-9 is not exact in binary, so the product differs
# from the (correctly rounded) quotient in the last bit for about 40 % of sim times. The
# headless runner's clocks are products (issue 15: its figures, seed for seed).
S_PER_NS = 1e-9
G_MPS2 = 9.80665
DEG_TO_RAD = 0.017453292519943295
RAD_TO_DEG = 1.0 / DEG_TO_RAD


def s_to_ns(t_s: float) -> int:
    """Seconds to integer nanoseconds (rounded, so 0.0025 s is exactly 2_500_000 ns)."""
    return int(round(t_s * NS_PER_S))


def ns_to_s(t_ns: int) -> float:
    """Integer nanoseconds to seconds."""
    return t_ns / NS_PER_S


def period_ns(rate_hz: float) -> int:
    """The period of a rate, in integer nanoseconds (rounded)."""
    return int(round(NS_PER_S / rate_hz))
