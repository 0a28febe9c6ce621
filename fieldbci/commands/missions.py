"""`fieldbci missions generate FAMILY --n N --seed S --out DIR`: missions drawn from a family."""

from __future__ import annotations

import argparse
from typing import Any

from fieldbci.errors import FieldbciError


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "missions", help="mission families: generate missions from a family file",
        description="Work with mission families (docs/families.md).",
    )
    sub = p.add_subparsers(dest="missions_command", metavar="SUBCOMMAND")
    g = sub.add_parser(
        "generate", help="draw N flyable missions from a family by seed and write their YAMLs",
        description="Draw N missions from FAMILY with SEED (the same family and seed give "
        "byte-identical files) and write them to DIR as FAMILY-sSEED-III.yaml. Infeasible draws "
        "are rejected and redrawn; how many is printed.",
    )
    g.add_argument("family", metavar="FAMILY", help="family YAML file (e.g. missions/families/spiral_5.yaml)")
    g.add_argument("--n", type=int, required=True, metavar="N", help="how many missions")
    g.add_argument("--seed", type=int, default=0, metavar="S", help="generator seed (>= 0; default 0)")
    g.add_argument("--out", required=True, metavar="DIR", help="directory for the mission YAMLs (created)")
    g.set_defaults(func=run_generate)

    def no_sub(args: argparse.Namespace) -> int:
        p.print_help()
        return 2

    p.set_defaults(func=no_sub)


def run_generate(args: argparse.Namespace) -> int:
    from fieldbci.mission.family import generate, load_family, write_generated

    if args.n < 1:
        raise FieldbciError(f"--n must be >= 1, got {args.n}")
    if args.seed < 0:
        raise FieldbciError(f"--seed must be >= 0, got {args.seed}")
    family = load_family(args.family)
    gen = generate(family, args.n, args.seed)
    paths = write_generated(gen, args.out)
    for path, mission in zip(paths, gen.missions, strict=True):
        print(f"{path}: {mission.summary().split(': ok: ', 1)[1]}")
    print(f"{len(paths)} missions from family {family.name} (seed {args.seed}) in {args.out}; {gen.redraw_summary()}")
    return 0
