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
import json
import logging
import math
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from fieldbci.bench import paired
from fieldbci.campaign.spec import BUILTIN_POLICIES, NAME_PATTERN, CampaignError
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
    g.add_argument("--family-seed", type=int, default=None, help="family seed of those missions (required)")
    g.add_argument("--gen-n", type=int, default=None, help="missions for generalisation (default --n; >= 20 asked)")
    g.add_argument("--gen-family-seed", type=int, default=None,
                   help="family seed for generalisation, never used in training (default --family-seed)")
    g.add_argument("--run-seed", type=int, default=1000, help="seed of run 0 of every cell; run k uses S + k")
    g.add_argument("--losses", default="0,0.5,0.8,0.9", help="robustness: radio.extra_loss values")
    g.add_argument("--bursts", default="1,3", help="robustness: mean burst (bad spell) lengths in s; 'none' for none")
    g.add_argument("--burst-bad-fraction", type=float, default=0.2, help="share of time in the bad state (0-1)")
    g.add_argument("--burst-bad-loss", type=float, default=1.0, help="drop probability in the bad state")
    g.add_argument("--ablation-loss", default="0.8", help="ablation: extra loss point ('none' for none)")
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


@dataclass(frozen=True)
class Point:
    """One link condition: `vary` is what the campaign sets on every mission."""

    name: str
    kind: str  # "loss", "burst" or "own"
    x: float | None  # extra loss, or mean burst length (s)
    vary: tuple[tuple[str, Any], ...]


def burst_config(mean_length_s: float, bad_fraction: float, bad_loss: float) -> dict[str, float]:
    """Gilbert-Elliott parameters with a mean bad spell of `mean_length_s` and a stationary
    share `bad_fraction` of time in the bad state: pi = a / (a + b)."""
    b = 1.0 / mean_length_s
    return {"good_to_bad_hz": bad_fraction / (1.0 - bad_fraction) * b, "bad_to_good_hz": b,
            "bad_loss": bad_loss, "good_loss": 0.0}


def loss_point(x: float) -> Point:
    return Point(f"extra loss {x:g}", "loss", x, (("radio.extra_loss", x), ("radio.burst", None)))


def burst_point(length_s: float, bad_fraction: float, bad_loss: float) -> Point:
    return Point(f"bursts {length_s:g} s", "burst", length_s,
                 (("radio.extra_loss", 0.0), ("radio.burst", burst_config(length_s, bad_fraction, bad_loss))))


OWN_RADIO = Point("own radio", "own", None, ())


@dataclass(frozen=True)
class Settings:
    sections: tuple[str, ...]
    policies: dict[str, str]
    family: Path
    n: int
    family_seed: int
    gen_n: int
    gen_family_seed: int
    run_seed: int
    runs: int
    losses: tuple[float, ...]
    bursts: tuple[float, ...]
    bad_fraction: float
    bad_loss: float
    ablation_points: tuple[Point, ...]
    reference: str | None
    order: tuple[str, ...]
    max_sim_s: float | None
    workers: int
    out_dir: Path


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


# ---------------------------------------------------------------------------- campaigns
def campaign_spec(name: str, s: Settings, n_missions: int, family_seed: int,
                  points: list[Point]) -> dict[str, Any]:
    """A campaign of every policy at every point on `n_missions` family missions. Points of
    one campaign vary the same paths (each point a cell, never a product of two sweeps)."""
    paths = [k for k, _ in points[0].vary]
    if any([k for k, _ in p.vary] != paths for p in points):
        raise ValueError("points of one campaign must vary the same paths")  # a bug, not bad input
    per_cell = max(1, math.ceil(s.runs / n_missions))
    spec: dict[str, Any] = {
        "name": name, "runner": "headless", "runs": per_cell, "seed": s.run_seed, "timeout_s": 3600.0,
        "grid": {"mission": [{"family": str(s.family), "n": n_missions, "seed": family_seed}],
                 "policy": list(s.policies.values())},
    }
    if s.max_sim_s is not None:
        spec["max_sim_s"] = s.max_sim_s
    if paths:
        # Every path but one holds a single value, so the product is the points themselves.
        spec["grid"]["vary"] = {k: _unique([dict(p.vary)[k] for p in points]) for k in paths}
        if math.prod(len(v) for v in spec["grid"]["vary"].values()) != len(points):
            raise ValueError("points of one campaign sweep more than one path")
    return spec


def _unique(values: list[Any]) -> list[Any]:
    out: list[Any] = []
    for v in values:
        if v not in out:
            out.append(v)
    return out


def _lost_job(path: str) -> int:
    """Followers lost in one log: slot error > 5 m for 5 s, cruise start to end (the scorer's
    definition, `fieldbci.scoring.lost`)."""
    from fieldbci.scoring.lost import followers_lost
    from fieldbci.scoring.trial import score_data
    from fieldbci.telemetry import read_log

    _, series = score_data(read_log(path), with_series=True)
    assert series is not None
    t = series.mission_times
    return len(followers_lost(series.t_ns, series.error_m, t.cruise_start_ns, t.end_ns))


def _add_lost(rows: list[dict[str, Any]], cache_path: Path, workers: int) -> None:
    """`followers_lost` on every completed row, from its log; cached per run id beside the
    campaign (a resumed bench reads each log once)."""
    cache: dict[str, int] = json.loads(cache_path.read_text()) if cache_path.is_file() else {}
    todo = [r for r in rows if r["status"] == "ok" and r["run_id"] not in cache]
    if todo:
        paths = [str(r["log_path"]) for r in todo]
        if workers <= 1 or len(todo) == 1:
            counts = [_lost_job(p) for p in paths]
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=mp.get_context("spawn")) as pool:
                counts = list(pool.map(_lost_job, paths))
        cache.update({r["run_id"]: c for r, c in zip(todo, counts, strict=True)})
        tmp = cache_path.with_name(f".{cache_path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(cache, indent=0, sort_keys=True))
        os.replace(tmp, cache_path)
    for r in rows:
        r["followers_lost"] = cache.get(r["run_id"]) if r["status"] == "ok" else None


def _user_terms(line: str, names: list[str]) -> str:
    """A problem of the generated campaign in the bench's terms: grid.policy.K -> --policies NAME."""
    m = re.match(r"grid\.policy\.(\d+)(.*)", line, re.S)
    if m and int(m.group(1)) < len(names):
        return f"--policies {names[int(m.group(1))]}{m.group(2)}"
    return line


def fly(s: Settings, tag: str, n_missions: int, family_seed: int, points: list[Point]) -> dict[str, list[dict[str, Any]]]:
    """Fly (or resume) the campaign of `points`; rows per point name, each row's `policy`
    replaced by the bench's name for it."""
    from fieldbci.api import load_results, run_campaign
    from fieldbci.campaign.driver import load_plan
    from fieldbci.campaign.vary import canonical

    out = s.out_dir / f"campaign-{tag}"
    out.mkdir(parents=True, exist_ok=True)
    spec = campaign_spec(f"bench-learning-{tag}", s, n_missions, family_seed, points)
    spec_file = s.out_dir / f"campaign-{tag}.yaml"
    spec_file.write_text(yaml.safe_dump(spec, sort_keys=False))
    names = {path: name for name, path in s.policies.items()}
    try:
        plan = load_plan(spec_file)  # every check (files, checkpoints, values) before anything flies
    except CampaignError as exc:
        raise FieldbciError(exc.message, details=[_user_terms(d, list(s.policies)) for d in exc.details]) from None
    fits = {c.policy.label for c in plan.cells}
    unfit = [names[p] for p in s.policies.values() if p not in fits]
    if unfit:
        raise FieldbciError(f"--policies: {', '.join(unfit)} fit(s) no mission of {s.family.name} "
                            f"(follower count)", details=plan.skipped[:5])
    outcome = run_campaign(spec_file, out, workers=s.workers, progress=True)
    log.info("campaign %s: %d flown, %d failed", tag, outcome.flown, outcome.failed)
    wanted = {t.run_id: t for t in plan.tasks()}
    table = load_results(out)
    rows = [r for r in table.to_pylist() if r["run_id"] in wanted] if table.num_columns else []
    if len(rows) != len(wanted):
        raise FieldbciError(f"{out}: {len(wanted) - len(rows)} of {len(wanted)} runs have no result row "
                            "(interrupted? run the bench again to fly them)")
    _add_lost(rows, out / "followers_lost.json", s.workers)
    by_vary = {canonical({k: v for k, v in p.vary}): p.name for p in points}
    per_point: dict[str, list[dict[str, Any]]] = {p.name: [] for p in points}
    for r in rows:
        cell = wanted[r["run_id"]].cell
        r["policy_path"], r["policy"] = r["policy"], names[r["policy"]]
        per_point[by_vary[canonical({k: v for k, v in cell.vary})]].append(r)
    return per_point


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
    """Fly what the sections need (each campaign once) and compute every table."""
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
    if abl:
        losses += [p.x for p in s.ablation_points if p.kind == "loss" and p.x not in losses]  # type: ignore[misc]
        bursts += [p.x for p in s.ablation_points if p.kind == "burst" and p.x not in bursts]  # type: ignore[misc]
    flown: dict[str, list[dict[str, Any]]] = {}
    points: list[Point] = []
    if losses:
        pts = [loss_point(x) for x in losses]
        flown.update(fly(s, "loss", s.n, s.family_seed, pts))
        points += pts
    if bursts:
        pts = [burst_point(x, s.bad_fraction, s.bad_loss) for x in bursts]
        flown.update(fly(s, "burst", s.n, s.family_seed, pts))
        points += pts
    if rob:
        rob_points = [p for p in points if (p.kind == "loss" and p.x in s.losses) or (p.kind == "burst" and p.x in s.bursts)]
        sub = {p.name: flown[p.name] for p in rob_points}
        out["robustness"] = {"points": [_point_record(p) for p in rob_points], "table": tables(s, sub),
                             "order": orders(s, sub)}
    if abl:
        sub = {p.name: flown[p.name] for p in s.ablation_points}
        out["ablation"] = {"reference": s.reference, "points": [_point_record(p) for p in s.ablation_points],
                           "table": tables(s, sub), "differences": ablation(s, sub), "order": orders(s, sub)}
    if "generalisation" in s.sections:
        sub = fly(s, "own", s.gen_n, s.gen_family_seed, [OWN_RADIO])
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
