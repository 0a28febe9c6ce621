"""`fieldbci sim` and `fieldbci eval` over a directory of missions or a mission family.

Each mission is one task (mission text, follower, seed, log path) flown headless on JSBSim
in a worker process (`--workers`), logged to MCAP and scored from the log, as a single
`fieldbci eval` run is. The table has one row per flight and a mean row with the 95 % CI
(Student t, `fieldbci.scoring.aggregate.mean_ci95`). A flight that did not complete counts
with reward 0 in the mean (a run that did not finish is never scored as a good one) and
with no completion time.
"""

from __future__ import annotations

import json
import logging
import math
import shutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fieldbci.errors import FieldbciError
from fieldbci.mission import MissionError, load_mission
from fieldbci.mission.loader import Mission, parse_mission

log = logging.getLogger(__name__)

BUILTIN_FOLLOWERS = ("expert", "expert-telemetry", "hover")


@dataclass(frozen=True)
class Flight:
    """One flight of a batch: everything a worker needs (plain data, picklable)."""

    index: int
    mission_text: str
    mission_source: str
    seed: int
    follower: str  # a built-in follower name or a checkpoint path
    log_path: str
    max_sim_s: float | None
    source_kind: str  # "sim" or "eval": the log's `source`


@dataclass(frozen=True)
class MissionSet:
    """What DIR_OR_FAMILY named: missions (in order) and how to describe them."""

    missions: list[Mission]
    label: str  # for the log directory and the heading
    generated: Any = None  # fieldbci.mission.family.Generated for a family


def input_kind(path: str) -> str:
    """'dir', 'family' or 'mission' (anything unreadable is a 'mission': its loader says why)."""
    p = Path(path)
    if p.is_dir():
        return "dir"
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return "mission"
    from fieldbci.mission.family import is_family_data

    return "family" if is_family_data(data) else "mission"


def resolve(path: str, *, n: int | None, seed: int) -> MissionSet:
    """The missions of a directory (every *.yaml / *.yml, sorted by name) or drawn from a family."""
    p = Path(path)
    if p.is_dir():
        if n is not None:
            raise FieldbciError("--n is for a family; a directory flies every mission in it")
        files = sorted([*p.glob("*.yaml"), *p.glob("*.yml")])
        if not files:
            raise FieldbciError(f"{p}: no mission files (*.yaml) in this directory")
        missions, errors = [], []
        for f in files:
            try:
                missions.append(load_mission(f))
            except MissionError as exc:
                errors.append(str(exc))
        if errors:
            raise FieldbciError(f"{p}: {len(errors)} of {len(files)} mission files are invalid; nothing flown",
                                details=errors)
        return MissionSet(missions, p.resolve().name)
    from fieldbci.mission.family import generate, load_family

    family = load_family(p)
    n_missions = 10 if n is None else n
    if n_missions < 1:
        raise FieldbciError(f"--n must be >= 1, got {n_missions}")
    if seed < 0:
        raise FieldbciError(f"--seed must be >= 0 for a family, got {seed}")
    gen = generate(family, n_missions, seed)
    return MissionSet(list(gen.missions), f"{family.name}-s{seed}", gen)


def check_workers(workers: int, n_flights: int) -> int:
    if workers < 1:
        raise FieldbciError(f"--workers must be >= 1, got {workers}")
    return min(workers, n_flights)


def fly(task: Flight) -> dict[str, Any]:
    """Fly one task headless, log it, score the log: one table row (a worker's entry point)."""
    from fieldbci.headless.runner import run_headless
    from fieldbci.scoring.lost import followers_lost_in_flight
    from fieldbci.scoring.trial import score_data
    from fieldbci.telemetry import FlightLog, read_log

    mission = parse_mission(task.mission_text, source=task.mission_source)
    policy: Any = task.follower
    algo, sha = task.follower, ""
    if task.follower not in BUILTIN_FOLLOWERS:
        from fieldbci.learning.policy import load_policy

        policy = load_policy(task.follower, mission_sha256=None)
        algo, sha = policy.algo, policy.sha256
    flog = FlightLog.create(Path(task.log_path), mission=mission, seed=task.seed, speed=0.0,
                            source=task.source_kind, policy_algo=algo, policy_sha256=sha)
    try:
        result = run_headless(mission, follower_policy=policy, seed=task.seed, log=flog, max_sim_s=task.max_sim_s)
    finally:
        flog.close()
    scores, series = score_data(read_log(task.log_path), with_series=True)
    assert series is not None
    times = series.mission_times
    lost = followers_lost_in_flight(series)
    if times.cruise_start_ns is None:
        err = series.error_m[:0]
    else:
        t1 = times.end_ns if times.end_ns is not None else int(series.t_ns[-1])
        err = series.error_m[(series.t_ns >= times.cruise_start_ns) & (series.t_ns <= t1)]
    finite = err[np.isfinite(err)]
    completed = bool(result.completed and scores.get("completed"))
    # An incomplete run's mission metrics sit under "flown"; the batch judges completion itself.
    flown = scores.get("flown") or {}

    def window(key: str) -> Any:
        return scores.get(key) if scores.get(key) is not None else flown.get(key)

    return {
        "index": task.index,
        "mission": mission.name,
        "mission_file": task.mission_source,
        "followers": mission.n_followers,
        "policy": algo,
        "seed": task.seed,
        "normalized_reward": window("normalized_reward"),
        "normalized_reward_master_cmd": window("normalized_reward_master_cmd"),
        "slot_error_mean_cruise_m": window("mean_position_error_cruise_m"),
        "slot_error_max_m": float(finite.max()) if finite.size else None,
        "followers_lost": len(lost),
        "lost_followers": [i + 1 for i in lost],  # vehicle numbers (1..N)
        "separation_violations": scores.get("separation_violations"),
        "min_separation_m": scores.get("min_separation_m"),
        "completion_time_s": window("completion_time_s"),
        "completed": completed,
        "sim_s": result.sim_s,
        "wall_s": result.wall_s,
        "log": task.log_path,
    }


def run_flights(tasks: Sequence[Flight], workers: int,
                on_row: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Fly every task (a process pool of `workers`; in this process for 1); rows in task order."""
    rows: dict[int, dict[str, Any]] = {}
    if workers <= 1:
        for t in tasks:
            rows[t.index] = fly(t)
            if on_row:
                on_row(rows[t.index])
    else:
        # spawn: JSBSim instances and torch must be created inside each worker.
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(fly, t) for t in tasks]
            try:
                for fut in as_completed(futures):
                    row = fut.result()
                    rows[row["index"]] = row
                    if on_row:
                        on_row(row)
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
    return [rows[t.index] for t in tasks]


# --- the table -------------------------------------------------------------------------------

COLUMNS: tuple[tuple[str, str, str], ...] = (
    # (row key, heading, format)
    ("normalized_reward", "reward", "{:.3f}"),
    ("slot_error_mean_cruise_m", "slot err cruise (m)", "{:.3f}"),
    ("slot_error_max_m", "max slot err (m)", "{:.2f}"),
    ("followers_lost", "lost", "{:d}"),
    ("separation_violations", "sep viol", "{:d}"),
    ("completion_time_s", "completion (s)", "{:.1f}"),
)


# Shown when the scorer reports it (the paper-literal reward, against the master's raw command).
MASTER_CMD_COLUMN = ("normalized_reward_master_cmd", "reward (master cmd)", "{:.3f}")


def columns(rows: Sequence[dict[str, Any]]) -> tuple[tuple[str, str, str], ...]:
    if any(r.get(MASTER_CMD_COLUMN[0]) is not None for r in rows):
        return (COLUMNS[0], MASTER_CMD_COLUMN, *COLUMNS[1:])
    return COLUMNS


def summarize(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Mean and 95 % CI of each column; incomplete flights: reward 0, no completion time."""
    from fieldbci.scoring.aggregate import mean_ci95

    out: dict[str, Any] = {}
    for key, _, _ in columns(rows):
        vals = []
        for r in rows:
            v = r.get(key)
            if key.startswith("normalized_reward") and v is not None and not r["completed"]:
                v = 0.0
            if key == "completion_time_s" and not r["completed"]:
                v = None
            if v is not None:
                vals.append(float(v))
        out[key] = mean_ci95(vals)
    out["flights"] = len(rows)
    out["completed"] = sum(bool(r["completed"]) for r in rows)
    out["flights_losing_a_follower"] = sum(r["followers_lost"] > 0 for r in rows)
    out["followers_lost_total"] = sum(r["followers_lost"] for r in rows)
    out["separation_violations_total"] = sum(int(r["separation_violations"] or 0) for r in rows)
    return out


def _cell(fmt: str, v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return fmt.format(int(v) if fmt == "{:d}" else v)


def format_table(rows: Sequence[dict[str, Any]], summary: dict[str, Any]) -> str:
    cols = columns(rows)
    head = ["mission", "seed", *[h for _, h, _ in cols], "complete"]
    table = [head]
    for r in rows:
        table.append([r["mission"], str(r["seed"]), *[_cell(f, r.get(k)) for k, _, f in cols],
                      "yes" if r["completed"] else "no"])
    mean = ["mean +- 95% CI", ""]
    for key, _, fmt in cols:
        m = summary[key]
        f = "{:.3f}" if fmt == "{:d}" else fmt
        if m["mean"] is None:
            mean.append("-")
        elif m["ci95"] is None:
            mean.append(f.format(m["mean"]))
        else:
            mean.append(f"{f.format(m['mean'])} +- {f.format(m['ci95'])}")
    mean.append(f"{summary['completed']}/{summary['flights']}")
    table.append(mean)
    widths = [max(len(r[i]) for r in table) for i in range(len(head))]
    lines = ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True)))
             for r in table]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.insert(len(lines) - 1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def footer(summary: dict[str, Any]) -> list[str]:
    n = summary["flights"]
    lines = [
        f"{summary['flights_losing_a_follower']} of {n} flights lost a follower "
        f"(slot error > 5 m for 5 s; {summary['followers_lost_total']} followers in all); "
        f"{summary['separation_violations_total']} separation violations in all; "
        f"{summary['completed']} of {n} completed",
    ]
    if summary["completed"] < n:
        lines.append("incomplete flights count with reward 0 and no completion time in the mean")
    return lines


def _progress(n: int) -> Callable[[dict[str, Any]], None]:
    """A progress line per finished flight on a terminal's stderr (the table goes to stdout)."""
    done = [0]

    def on_row(r: dict[str, Any]) -> None:
        done[0] += 1
        log.info("flown %s: completed %s", r["mission"], r["completed"])
        if sys.stderr.isatty():
            print(f"[{done[0]}/{n}] {r['mission']}: {'completed' if r['completed'] else 'NOT completed'}, "
                  f"{r['wall_s']:.0f} s wall", file=sys.stderr)

    return on_row


def make_tasks(missions: Sequence[Mission], *, follower: str, seed: int, runs: int, log_dir: Path,
               max_sim_s: float | None, source_kind: str) -> list[Flight]:
    """Flight k (missions in order, `runs` each) uses seed + k."""
    tasks: list[Flight] = []
    tag = Path(follower).stem if follower not in BUILTIN_FOLLOWERS else follower
    for m in missions:
        for _ in range(runs):
            k = len(tasks)
            tasks.append(Flight(index=k, mission_text=m.yaml_text, mission_source=m.source, seed=seed + k,
                                follower=follower, log_path=str(log_dir / f"{m.name}-{tag}-seed{seed + k}.mcap"),
                                max_sim_s=max_sim_s, source_kind=source_kind))
    return tasks


def run_batch(mset: MissionSet, *, follower: str, seed: int, runs: int, workers: int, log_dir: Path | None,
              max_sim_s: float | None, json_path: str | None, source_kind: str, heading: str) -> int:
    """Fly, print the table and the footer, write --json; exit 0 when every flight completed."""
    if json_path is not None and Path(json_path).is_dir():
        raise FieldbciError(f"--json {json_path}: is a directory; give a file name")
    tmp = None
    if log_dir is None:
        tmp = tempfile.mkdtemp(prefix="fieldbci-batch-")
        logs = Path(tmp)
    else:
        logs = log_dir
        logs.mkdir(parents=True, exist_ok=True)
        if mset.generated is not None:
            from fieldbci.mission.family import write_generated

            write_generated(mset.generated, logs / "missions")
    tasks = make_tasks(mset.missions, follower=follower, seed=seed, runs=runs, log_dir=logs,
                       max_sim_s=max_sim_s, source_kind=source_kind)
    w = check_workers(workers, len(tasks))
    print(heading)
    if mset.generated is not None:
        print(f"family {mset.generated.family}, seed {mset.generated.seed}: {mset.generated.redraw_summary()}")
    try:
        rows = run_flights(tasks, w, on_row=_progress(len(tasks)))
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    summary = summarize(rows)
    print(format_table(rows, summary))
    for line in footer(summary):
        print(line)
    if log_dir is not None:
        print(f"logs: {log_dir}")
    if json_path is not None:
        for r in rows:
            if tmp is not None:
                r["log"] = None
        Path(json_path).write_text(json.dumps({"rows": rows, "summary": summary}, indent=2) + "\n")
    return 0 if summary["completed"] == summary["flights"] else 1
