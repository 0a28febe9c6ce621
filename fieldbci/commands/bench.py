"""`fieldbci bench NAME`: run one of the project's benchmarks and print its figures."""

from __future__ import annotations

import argparse
import importlib
from typing import Any

from fieldbci.bench import BENCHES


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("bench", help="run a benchmark (" + ", ".join(BENCHES) + ")")
    sub = p.add_subparsers(dest="bench", metavar="NAME", required=True)
    for name in BENCHES:
        try:
            module = importlib.import_module(f"fieldbci.bench.{name}")
        except ImportError as exc:  # a listed bench that cannot load is a broken install, not an option
            raise ImportError(f"bench {name!r} (fieldbci.bench.{name}, listed in BENCHES) does not import: {exc}") \
                from exc
        bp = sub.add_parser(name, help=(module.__doc__ or "").strip().splitlines()[0])
        module.add_arguments(bp)
        bp.set_defaults(func=module.run)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def run(args: argparse.Namespace) -> int:  # pragma: no cover - replaced by each bench's run
    return 2
