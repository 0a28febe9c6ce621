"""The learning bench's evaluation sections: given policies flown headless on JSBSim through
the campaign runner, on missions generated from a family.

- `robustness`: every policy at each link condition: `radio.extra_loss` set to each of
  `--losses` (the missions' own bursts off), and Gilbert-Elliott bursts of each mean length
  in `--bursts` (extra loss 0), with the same share of time in the bad state
  (`--burst-bad-fraction`): bad_to_good_hz = 1 / length, good_to_bad_hz = f / (1 - f) *
  bad_to_good_hz;
- `generalisation`: every policy at the missions' own radio, on `--gen-n` missions from
  `--gen-family-seed` (a seed the policies never trained on);
- `ablation`: the heavy-loss point(s) (`--ablation-loss`, `--ablation-burst`) with the paired
  difference of every policy against `--reference`.

Each link condition is a cell of a campaign (`fieldbci.campaign`): the extra-loss sweep and
the burst sweep are two campaigns (a campaign's `vary` is a cartesian product), the own-radio
table a third, in OUT/campaign-{loss,burst,own}/. Runs already written there are not flown
again (resumable), and run k of a cell flies the same mission with the same seed for every
policy, so every comparison can be paired.
"""

from __future__ import annotations

import argparse
import logging
import math
import re
import sys
from pathlib import Path
from typing import Any

from fieldbci.bench import paired
from fieldbci.bench.learning_fly import (
    OWN_RADIO,
    Point,
    Prepared,
    Settings,
    burst_config,
    burst_point,
    campaign_spec,
    fly,
    loss_point,
    prepare,
)
from fieldbci.campaign.spec import BUILTIN_POLICIES, NAME_PATTERN
from fieldbci.errors import FieldbciError

log = logging.getLogger(__name__)

EVAL_SECTIONS = ("robustness", "generalisation", "ablation")
REPO = Path(__file__).resolve().parents[2]
DEFAULT_RUNS = 10


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("robustness, generalisation, ablation (evaluation of given policies)")
    g.add_argument("--policies", default=None, metavar="NAME=PATH,...",
                   help=f"policies to fly: checkpoints or builtins ({', '.join(BUILTIN_POLICIES)})")
    g.add_argument("--family", default=None, metavar="FILE", help="mission family the missions are generated from")
    g.add_argument("--n", type=int, default=5, help="missions for robustness and ablation (default 5)")
    g.add_argument("--family-seed", type=int, default=None, help="family seed of those missions (required by these sections)")
    g.add_argument("--gen-n", type=int, default=None, help="missions for generalisation (default --n; >= 20 asked)")
    g.add_argument("--gen-family-seed", type=int, default=None,
                   help="family seed for generalisation, never used in training (default --family-seed)")
    g.add_argument("--run-seed", type=int, default=1000, help="seed of run 0 of every cell; run k uses S + k")
    g.add_argument("--losses", default="0,0.5,0.8,0.9", help="robustness: radio.extra_loss values (default 0,0.5,0.8,0.9)")
    g.add_argument("--bursts", default="1,3", help="robustness: mean burst (bad spell) lengths in s (default 1,3; 'none')")
    g.add_argument("--burst-bad-fraction", type=float, default=0.2, help="share of time in the bad state (default 0.2)")
    g.add_argument("--burst-bad-loss", type=float, default=1.0, help="drop probability in the bad state (default 1)")
    g.add_argument("--ablation-loss", default="0.8", help="ablation: extra loss point (default 0.8; 'none')")
    g.add_argument("--ablation-burst", default="none", help="ablation: mean burst length point in s ('none')")
    g.add_argument("--reference", default=None, help="ablation: the policy every other one is paired against")
    g.add_argument("--order", default=None, metavar="A,B,C",
                   help="claimed order (best first), tested pairwise by paired differences, e.g. bci,ilpo,magail")
    g.add_argument("--max-sim-s", type=float, default=None, help="stop each flight after this much sim time")
    g.add_argument("--figures", default=str(REPO / "docs" / "figures"), help="directory for the PNG figures")
    g.add_argument("--markdown", default=None, metavar="PATH", help="write the tables as markdown")


# ------------------------------------------------------------------------------ inputs
def parse_policies(text: str | None) -> dict[str, str]:
    """`NAME=PATH,...` -> {name: builtin name or absolute checkpoint path}; FieldbciError
    naming the bad item otherwise."""
    if not text or not text.strip():
        raise FieldbciError("--policies: give NAME=PATH,... (a checkpoint or one of "
                            f"{', '.join(BUILTIN_POLICIES)})")
    out: dict[str, str] = {}
    seen: dict[str, str] = {}
    for item in (s.strip() for s in text.split(",")):
        if not item:
            raise FieldbciError(f"--policies {text!r}: empty item (a stray comma?)")
        name, eq, path = (s.strip() for s in item.partition("="))
        if not eq or not name or not path:
            raise FieldbciError(f"--policies: {item!r} is not NAME=PATH")
        if not re.match(NAME_PATTERN, name):
            raise FieldbciError(f"--policies: name {name!r}: letters, digits, '_', '.', '-' only")
        if name in out:
            raise FieldbciError(f"--policies: name {name!r} given twice")
        if path not in BUILTIN_POLICIES:
            p = Path(path)
            if not p.is_file():
                raise FieldbciError(f"--policies: {name}={path}: no such checkpoint "
                                    f"(or one of {', '.join(BUILTIN_POLICIES)})")
            path = str(p.resolve())
        if path in seen:
            raise FieldbciError(f"--policies: {name} and {seen[path]} are the same policy ({path})")
        seen[path] = name
        out[name] = path
    return out


def _floats(flag: str, text: str, lo: float, hi: float, *, lo_open: bool = False) -> list[float]:
    if text.strip().lower() == "none":
        return []
    out = []
    for item in text.split(","):
        try:
            v = float(item)
        except ValueError:
            raise FieldbciError(f"{flag}: {item.strip()!r} is not a number") from None
        if not math.isfinite(v) or v > hi or v < lo or (lo_open and v == lo):
            raise FieldbciError(f"{flag}: {v:g} outside {'(' if lo_open else '['}{lo:g}, {hi:g}]")
        out.append(v)
    if len(set(out)) != len(out):
        raise FieldbciError(f"{flag}: a value is given twice ({text})")
    return out


def settings(args: argparse.Namespace, sections: list[str]) -> Settings:
    """Every evaluation flag checked, before anything flies."""
    policies = parse_policies(args.policies)
    if args.family is None:
        raise FieldbciError("--family: give the mission family file (e.g. missions/families/spiral_5.yaml)")
    fam = Path(args.family)
    if not fam.is_file():
        raise FieldbciError(f"--family: no such file {args.family!r}")
    if args.family_seed is None:
        raise FieldbciError("--family-seed: give the family seed of the missions (one the policies never trained on)")
    gen_n = args.gen_n if args.gen_n is not None else args.n
    gen_seed = args.gen_family_seed if args.gen_family_seed is not None else args.family_seed
    for flag, v in (("--n", args.n), ("--gen-n", gen_n)):
        if v < 1:
            raise FieldbciError(f"{flag} must be >= 1, got {v}")
    for flag, v in (("--family-seed", args.family_seed), ("--gen-family-seed", gen_seed), ("--run-seed", args.run_seed)):
        if v < 0:
            raise FieldbciError(f"{flag} must be >= 0, got {v}")
    runs = DEFAULT_RUNS if args.runs is None else args.runs
    if runs < 1:
        raise FieldbciError(f"--runs must be >= 1, got {runs}")
    if args.workers < 1:
        raise FieldbciError(f"--workers must be >= 1, got {args.workers}")
    if args.max_sim_s is not None and not (math.isfinite(args.max_sim_s) and args.max_sim_s > 0):
        raise FieldbciError(f"--max-sim-s must be > 0, got {args.max_sim_s}")
    if not 0.0 < args.burst_bad_fraction < 1.0:
        raise FieldbciError(f"--burst-bad-fraction must be in (0, 1), got {args.burst_bad_fraction}")
    if not 0.0 <= args.burst_bad_loss <= 1.0:
        raise FieldbciError(f"--burst-bad-loss must be in [0, 1], got {args.burst_bad_loss}")
    losses = _floats("--losses", args.losses, 0.0, 1.0)
    bursts = _floats("--bursts", args.bursts, 0.0, 3600.0, lo_open=True)
    ab_loss = _floats("--ablation-loss", args.ablation_loss, 0.0, 1.0)
    ab_burst = _floats("--ablation-burst", args.ablation_burst, 0.0, 3600.0, lo_open=True)
    if "robustness" in sections and not losses and not bursts:
        raise FieldbciError("robustness: --losses and --bursts are both 'none': nothing to fly")
    ab_points = tuple([loss_point(x) for x in ab_loss]
                      + [burst_point(s, args.burst_bad_fraction, args.burst_bad_loss) for s in ab_burst])
    reference = args.reference
    if "ablation" in sections:
        if not ab_points:
            raise FieldbciError("ablation: --ablation-loss and --ablation-burst are both 'none': no point to fly")
        if reference is None:
            raise FieldbciError(f"ablation: give --reference NAME (one of {', '.join(policies)})")
    if reference is not None and reference not in policies:
        raise FieldbciError(f"--reference {reference!r}: not in --policies ({', '.join(policies)})")
    order = tuple(s.strip() for s in args.order.split(",")) if args.order else ()
    if order:
        unknown = [o for o in order if o not in policies]
        if unknown or len(order) < 2 or len(set(order)) != len(order):
            raise FieldbciError(f"--order {args.order!r}: give two or more distinct names from --policies "
                                f"({', '.join(policies)})" + (f"; unknown: {', '.join(unknown)}" if unknown else ""))
    if "generalisation" in sections and gen_n < 20:
        print(f"bench learning: generalisation on {gen_n} missions (the issue asks for at least 20)", file=sys.stderr)
    if runs < 10:
        print(f"bench learning: {runs} runs per point asked (the issue asks for at least 10)", file=sys.stderr)
    return Settings(tuple(sections), policies, fam.resolve(), args.n, args.family_seed, gen_n, gen_seed,
                    args.run_seed, runs, tuple(losses), tuple(bursts), args.burst_bad_fraction, args.burst_bad_loss,
                    ab_points, reference, order, args.max_sim_s, args.workers, Path(args.out_dir))


def tables(s: Settings, per_point: dict[str, list[dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    """{point: {policy: summary}}."""
    return {pt: {name: paired.summarise([r for r in rows if r["policy"] == name]) for name in s.policies}
            for pt, rows in per_point.items()}


def by_policy(rows: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault(str(r["policy"]), []).append(r)
    return out


def orders(s: Settings, per_point: dict[str, list[dict[str, Any]]]) -> dict[str, list[dict[str, Any]]]:
    if not s.order:
        return {}
    return {pt: paired.paper_order(by_policy(rows), s.order) for pt, rows in per_point.items()}


def ablation(s: Settings, per_point: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Paired differences (policy - reference) at each ablation point, on slot error and
    normalized reward, with the way each falls in words."""
    assert s.reference is not None
    ref = s.reference
    out: dict[str, Any] = {}
    for pt, rows in per_point.items():
        groups = by_policy(rows)
        out[pt] = {}
        for name in s.policies:
            if name == ref:
                continue
            d: dict[str, Any] = {}
            for key in ("slot_error_m", "normalized_reward"):
                m = paired.METRIC_BY_KEY[key]
                diff = paired.paired_difference(groups.get(name, []), groups.get(ref, []), m.column)
                d[key] = {"difference": diff, "text": paired.direction_text(name, ref, diff, m)}
            out[pt][name] = d
    return out


def run_sections(s: Settings) -> dict[str, Any]:
    """Check every campaign the sections need, then fly each once and compute every table."""
    out: dict[str, Any] = {"settings": {
        "policies": s.policies, "family": str(s.family), "n": s.n, "family_seed": s.family_seed,
        "gen_n": s.gen_n, "gen_family_seed": s.gen_family_seed, "run_seed": s.run_seed,
        "runs_asked": s.runs, "runs_per_mission": max(1, math.ceil(s.runs / s.n)),
        "gen_runs_per_mission": max(1, math.ceil(s.runs / s.gen_n)),
        "max_sim_s": s.max_sim_s, "burst_bad_fraction": s.bad_fraction, "burst_bad_loss": s.bad_loss}}
    rob = "robustness" in s.sections
    abl = "ablation" in s.sections
    losses = list(s.losses) if rob else []
    bursts = list(s.bursts) if rob else []
    if abl:  # the ablation points are cells of the same campaigns: flown once for both sections
        losses += [float(p.x) for p in s.ablation_points if p.kind == "loss" and p.x not in losses]  # type: ignore[arg-type]
        bursts += [float(p.x) for p in s.ablation_points if p.kind == "burst" and p.x not in bursts]  # type: ignore[arg-type]
    preps: list[Prepared] = []
    if losses:
        preps.append(prepare(s, "loss", s.n, s.family_seed, [loss_point(x) for x in losses]))
    if bursts:
        preps.append(prepare(s, "burst", s.n, s.family_seed, [burst_point(x, s.bad_fraction, s.bad_loss) for x in bursts]))
    gen = prepare(s, "own", s.gen_n, s.gen_family_seed, [OWN_RADIO]) if "generalisation" in s.sections else None
    if gen is not None and gen.seen_in_training:
        raise FieldbciError("generalisation: missions the policies trained on (give another --gen-family-seed)",
                            details=[f"{k}: {', '.join(v[:5])}" + (" ..." if len(v) > 5 else "")
                                     for k, v in gen.seen_in_training.items()])
    seen = {name: m for p in preps for name, m in p.seen_in_training.items()}
    if seen:
        print("bench learning: note: the robustness / ablation missions include missions the policies trained on: "
              + "; ".join(f"{k}: {len(v)}" for k, v in seen.items()), file=sys.stderr)
        out["settings"]["missions_seen_in_training"] = seen
    flown: dict[str, list[dict[str, Any]]] = {}
    for prep in preps:
        flown.update(fly(s, prep))
    if rob:
        rob_points = [p for q in preps for p in q.points
                      if (p.kind == "loss" and p.x in s.losses) or (p.kind == "burst" and p.x in s.bursts)]
        sub = {p.name: flown[p.name] for p in rob_points}
        out["robustness"] = {"points": [_point_record(p) for p in rob_points], "table": tables(s, sub),
                             "order": orders(s, sub)}
    if abl:
        sub = {p.name: flown[p.name] for p in s.ablation_points}
        out["ablation"] = {"reference": s.reference, "points": [_point_record(p) for p in s.ablation_points],
                           "table": tables(s, sub), "differences": ablation(s, sub), "order": orders(s, sub)}
    if gen is not None:
        sub = fly(s, gen)
        out["generalisation"] = {"points": [_point_record(OWN_RADIO)], "n_missions": s.gen_n,
                                 "family_seed": s.gen_family_seed, "table": tables(s, sub), "order": orders(s, sub)}
    return out


def _point_record(p: Point) -> dict[str, Any]:
    return {"name": p.name, "kind": p.kind, "x": p.x, "vary": {k: v for k, v in p.vary}}


def run(args: argparse.Namespace, s: Settings) -> dict[str, Any]:
    """The evaluation sections of `s` (from `settings`): fly, tabulate, print, write the figures."""
    from fieldbci.bench import learning_report

    result = run_sections(s)
    text = learning_report.markdown(result)
    print(text)
    if args.markdown:
        Path(args.markdown).parent.mkdir(parents=True, exist_ok=True)
        Path(args.markdown).write_text(text)
    result["figures"] = [str(p) for p in learning_report.figures(result, Path(args.figures))]
    for p in result["figures"]:
        print(f"figure: {p}")
    return result


__all__ = ["EVAL_SECTIONS", "Point", "add_arguments", "burst_config", "campaign_spec", "parse_policies", "run",
           "settings"]
