"""CLI subcommands: one module each, with `register(subparsers)` and a `run(args) -> int`.

Each module's `register` adds its parser and sets `func=run` on it; `fieldbci.cli` lists the
modules. Keeping one module per command lets each part of the project own its command.
"""

from __future__ import annotations
