"""The `fieldbci` command line: a thin layer that dispatches to `fieldbci.commands.*`."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from fieldbci import __version__
from fieldbci.errors import FieldbciError

# Order is the order of `fieldbci --help`. A module missing here is a bug, not a user error.
COMMAND_MODULES: tuple[str, ...] = (
    "validate",
    "missions",
    "sim",
    "sitl",
    "fly",
    "demos",
    "train",
    "eval",
    "campaign",
    "report",
    "score",
    "log",
    "bench",
    "demo",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fieldbci",
        description="SITL field-trial harness for learned drone-swarm formation control (BCI).",
    )
    parser.add_argument("--version", action="version", version=f"fieldbci {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv: debug)")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        module = importlib.import_module(f"fieldbci.commands.{name}")  # a failure here is a broken install
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        return int(func(args))
    except FieldbciError as exc:
        print(f"fieldbci {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"fieldbci {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
