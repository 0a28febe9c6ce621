"""Benchmarks the project keeps (`fieldbci bench NAME`): speed and memory goals live here,
not in timed tests. Each module has `add_arguments(parser)` and `run(args) -> int`."""

from __future__ import annotations

BENCHES: tuple[str, ...] = ("dynamics", "sitl", "scoring", "learning", "trial", "gap", "radio", "campaign",
                             "lockstep")
