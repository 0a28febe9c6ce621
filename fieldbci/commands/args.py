"""Checks of flags shared by the commands, so the same flag means the same thing everywhere.

Each raises FieldbciError naming the flag (`fieldbci CMD: error: --speed: ...`, exit 2),
the same for `sitl` and `fly`.
"""

from __future__ import annotations

import argparse
import math

from fieldbci.core.rates import MAX_SPEED, MIN_SPEED
from fieldbci.errors import FieldbciError

FIRST_UNPRIVILEGED_PORT = 1024  # binding below needs root (CAP_NET_BIND_SERVICE) on Linux
MAX_PORT = 65535


def speed_arg(text: str) -> float:
    """argparse type of --speed: a number, or "max" (math.inf: as fast as the machine allows)."""
    if text.strip().lower() == "max":
        return math.inf
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of x real time or max, got {text!r}") from None


def check_speed(value: float, flag: str = "--speed", *, allow_max: bool = False,
                max_needs: str = "lockstep") -> float:
    """Sim time per wall time: the vehicles' range, MIN_SPEED..MAX_SPEED, or with `allow_max`
    math.inf ("max", meaningful in lockstep; `max_needs` says what it takes otherwise)."""
    if value == math.inf:
        if allow_max:
            return value
        raise FieldbciError(f"{flag}: max needs {max_needs} (without it the world would outrun its controllers)")
    if not (math.isfinite(value) and MIN_SPEED <= value <= MAX_SPEED):
        raise FieldbciError(f"{flag}: must be within {MIN_SPEED:g}..{MAX_SPEED:g} x real time, got {value:g}"
                            + (" (or max)" if allow_max else ""))
    return value


def check_base_port(value: int, flag: str = "--base-port") -> int:
    """A UDP base port: 1024..65535, or 0 for free ports chosen at start."""
    if 0 < value < FIRST_UNPRIVILEGED_PORT:
        raise FieldbciError(
            f"{flag}: base port {value} is below {FIRST_UNPRIVILEGED_PORT} (ports below {FIRST_UNPRIVILEGED_PORT} "
            f"need root); use {FIRST_UNPRIVILEGED_PORT}..{MAX_PORT}, or 0 for free ports chosen at start")
    if value < 0 or value > MAX_PORT:
        raise FieldbciError(
            f"{flag}: base port {value} is not a port: use {FIRST_UNPRIVILEGED_PORT}..{MAX_PORT}, "
            "or 0 for free ports chosen at start")
    return value
