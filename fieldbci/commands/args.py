"""Argument types shared by the commands, so the same flag means the same thing everywhere.

argparse turns their ArgumentTypeError into `fieldbci CMD: error: argument --speed: ...`
and exit 2, the same for `sitl`, `fly` and every command that takes the flag.
"""

from __future__ import annotations

import argparse

from fieldbci.shim.server import MAX_SPEED, MIN_SPEED

FIRST_UNPRIVILEGED_PORT = 1024  # binding below needs root (CAP_NET_BIND_SERVICE) on Linux
MAX_PORT = 65535


def speed(text: str) -> float:
    """Sim time per wall time: the vehicles' range, MIN_SPEED..MAX_SPEED."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not MIN_SPEED <= value <= MAX_SPEED:  # also refuses nan
        raise argparse.ArgumentTypeError(
            f"must be within {MIN_SPEED:g}..{MAX_SPEED:g} x real time, got {text}")
    return value


def base_port(text: str) -> int:
    """A UDP base port: 1024..65535, or 0 for ports chosen by the OS."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if 0 < value < FIRST_UNPRIVILEGED_PORT:
        raise argparse.ArgumentTypeError(
            f"base port {value} is below {FIRST_UNPRIVILEGED_PORT} (ports below {FIRST_UNPRIVILEGED_PORT} need root); "
            f"use {FIRST_UNPRIVILEGED_PORT}..{MAX_PORT}, or 0 for ports chosen by the OS")
    if value < 0 or value > MAX_PORT:
        raise argparse.ArgumentTypeError(
            f"base port {value} is not a port: use {FIRST_UNPRIVILEGED_PORT}..{MAX_PORT}, or 0 for ports chosen by the OS")
    return value
