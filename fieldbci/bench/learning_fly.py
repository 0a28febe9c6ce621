"""Campaigns of the learning bench's evaluation sections: the link conditions (points), the
campaign spec of a set of points, and flying it through the campaign runner.

Each point is a cell of a campaign: the extra-loss sweep and the burst sweep are separate
campaigns (a campaign's `vary` is a cartesian product; here every path but one holds one
value). `prepare` checks a campaign completely (files, checkpoints, values, follower counts,
missions the checkpoints trained on) without flying; `fly` runs what its store lacks, then
reads the rows of its plan back, with `followers_lost` from each completed run's log.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from fieldbci.campaign.spec import BUILTIN_POLICIES, CampaignError
from fieldbci.errors import FieldbciError

log = logging.getLogger(__name__)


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
    from fieldbci.scoring.lost import followers_lost_in_flight
    from fieldbci.scoring.trial import score_data
    from fieldbci.telemetry import read_log

    _, series = score_data(read_log(path), with_series=True)
    assert series is not None
    return len(followers_lost_in_flight(series))


def _add_lost(rows: list[dict[str, Any]], cache_path: Path, workers: int) -> None:
    """`followers_lost` on every completed row, from its log; cached per run id beside the
    campaign (a resumed bench reads each log once)."""
    cache: dict[str, int] = json.loads(cache_path.read_text()) if cache_path.is_file() else {}
    todo = [r for r in rows if r["status"] == "ok" and r["run_id"] not in cache]
    if todo:
        paths = [str(r["log_path"]) for r in todo]
        if workers <= 1 or len(todo) <= 16:  # a log takes 0.1-1 s; spawning workers costs more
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


@dataclass
class Prepared:
    """A campaign checked and ready: its spec file, plan, store directory, points."""

    tag: str
    spec_file: Path
    out: Path
    plan: Any  # fieldbci.campaign.cells.Plan
    points: list[Point]
    seen_in_training: dict[str, list[str]]  # policy -> the plan's missions its checkpoint trained on


def _trained_on(path: str) -> set[str]:
    """Mission names a checkpoint's header says it trained on (empty for builtins)."""
    if path in BUILTIN_POLICIES:
        return set()
    from fieldbci.learning.checkpoint import load_checkpoint

    header, _ = load_checkpoint(path)
    names = header.get("missions") or [header.get("mission_name")]
    return {str(n) for n in names if n}


def prepare(s: Settings, tag: str, n_missions: int, family_seed: int, points: list[Point]) -> Prepared:
    """Write and check the campaign of `points` (FieldbciError in the bench's terms); flies nothing."""
    from fieldbci.campaign.driver import load_plan

    spec = campaign_spec(f"bench-learning-{tag}", s, n_missions, family_seed, points)
    s.out_dir.mkdir(parents=True, exist_ok=True)
    spec_file = s.out_dir / f"campaign-{tag}.yaml"
    spec_file.write_text(yaml.safe_dump(spec, sort_keys=False))
    names = {path: name for name, path in s.policies.items()}
    try:
        plan = load_plan(spec_file)
    except CampaignError as exc:
        raise FieldbciError(exc.message, details=[_user_terms(d, list(s.policies)) for d in exc.details]) from None
    fits = {c.policy.label for c in plan.cells}
    unfit = [names[p] for p in s.policies.values() if p not in fits]
    if unfit:
        raise FieldbciError(f"--policies: {', '.join(unfit)} fit(s) no mission of {s.family.name} "
                            f"(follower count)", details=plan.skipped[:5])
    flown = {c.mission.name for c in plan.cells}
    seen = {name: sorted(_trained_on(path) & flown) for name, path in s.policies.items()}
    return Prepared(tag, spec_file, s.out_dir / f"campaign-{tag}", plan, points, {k: v for k, v in seen.items() if v})


def fly(s: Settings, prep: Prepared) -> dict[str, list[dict[str, Any]]]:
    """Fly (or resume) a prepared campaign; rows per point name, each row's `policy` replaced
    by the bench's name for it."""
    from fieldbci.api import load_results, run_campaign
    from fieldbci.campaign.vary import canonical

    names = {path: name for name, path in s.policies.items()}
    out = prep.out
    outcome = run_campaign(prep.spec_file, out, workers=s.workers, progress=True)
    log.info("campaign %s: %d flown, %d failed", prep.tag, outcome.flown, outcome.failed)
    wanted = {t.run_id: t for t in prep.plan.tasks()}
    table = load_results(out)
    rows = [r for r in table.to_pylist() if r["run_id"] in wanted] if table.num_columns else []
    if len(rows) != len(wanted):
        raise FieldbciError(f"{out}: {len(wanted) - len(rows)} of {len(wanted)} runs have no result row "
                            "(interrupted? run the bench again to fly them)")
    _add_lost(rows, out / "followers_lost.json", s.workers)
    by_vary = {canonical({k: v for k, v in p.vary}): p.name for p in prep.points}
    per_point: dict[str, list[dict[str, Any]]] = {p.name: [] for p in prep.points}
    for r in rows:
        cell = wanted[r["run_id"]].cell
        r["policy_path"], r["policy"] = r["policy"], names[r["policy"]]
        per_point[by_vary[canonical({k: v for k, v in cell.vary})]].append(r)
    return per_point

