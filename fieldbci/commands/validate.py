"""`fieldbci validate MISSION...`: one summary line per good file, every error of a bad one."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from fieldbci.mission import MissionError, load_mission


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("validate", help="validate mission YAML files")
    p.add_argument("missions", nargs="+", metavar="MISSION", help="mission YAML file(s)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    rc = 0
    for path in args.missions:
        try:
            mission = load_mission(path)
        except MissionError as exc:
            print(f"error: {exc}", file=sys.stderr)
            rc = 2
            continue
        print(mission.summary())
    return rc
