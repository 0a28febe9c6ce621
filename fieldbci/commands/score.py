"""`fieldbci score LOG.mcap... [--json] [--plots DIR]`: the paper's metrics from flight logs."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from fieldbci.errors import FieldbciError
from fieldbci.scoring.aggregate import aggregate, comparison_table
from fieldbci.scoring.trial import score_data
from fieldbci.telemetry.reader import read_log


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("score", help="score flight logs (normalized reward, position error, completion time, energy...)")
    p.add_argument("logs", nargs="+", metavar="LOG", help="flight log(s), .mcap")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plots", metavar="DIR", help="write PNG plots into DIR")
    p.add_argument("--include-incomplete", action="store_true",
                   help="count incomplete runs (aborted, killed, truncated, a vehicle lost) in the means, "
                        "by their flown part (default: listed apart, left out)")
    p.set_defaults(func=run)


def _fmt(x: Any, unit: str = "", nd: int = 4) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{nd}g}{unit}"
    return f"{x}{unit}"


def _incomplete_lines(s: dict[str, Any]) -> list[str]:
    """Why a run is incomplete, and its flown part's figures, clearly not the mission's."""
    if s.get("complete", True):
        return []
    lines = ["  INCOMPLETE RUN: not scored as a mission (mission metrics null):"]
    lines += [f"    - {r['message']}" for r in s.get("incomplete_reasons", [])]
    f = s.get("flown") or {}
    win = (f.get("window_s") or {}).get("mission")
    if win is None:
        lines.append("    flown part: no mission window (the log ends before cruise_start)")
    else:
        lines.append(f"    flown part only ({win:.4g} s of the mission window): reward {_fmt(f.get('normalized_reward'))}, "
                     f"position error {_fmt(f.get('mean_position_error_m'), ' m')}")
    return lines


def _text(s: dict[str, Any]) -> str:
    e = s["energy_j"]
    lines = [
        f"{s['log']}: {s['mission']}, {s['n_followers']} followers, policy {s['policy_algo'] or '-'}, seed {s['seed']}"
        + (" (TRUNCATED)" if s["truncated"] else "") + ("" if s["completed"] else " (mission not completed)")
        + ("" if s.get("complete", True) else " complete: false"),
        *_incomplete_lines(s),
        f"  normalized reward         {_fmt(s['normalized_reward'])} (rigid slot; vs the master's raw command "
        f"{_fmt(s.get('normalized_reward_master_cmd'))})",
        f"  position error            {_fmt(s['mean_position_error_m'], ' m')} (mission), "
        f"{_fmt(s['mean_position_error_cruise_m'], ' m')} (cruise legs)",
        f"  completion time           {_fmt(s['completion_time_s'], ' s', 6)}",
        f"  energy comp+comm          {_fmt(e.get('comp_comm'), ' J')} = computation {_fmt(e['computation'], ' J')}"
        f" + communication {_fmt(e['communication'], ' J')}",
        f"  energy total              {_fmt(e['total'], ' J', 6)} (propulsion {_fmt(e['propulsion'], ' J', 6)})",
        f"  min separation            {_fmt(s['min_separation_m'], ' m')} (pair {s['min_separation_pair']}), "
        f"{s['separation_violations']} violation(s)",
        f"  link                      delivery {_fmt(s['link_delivery_ratio'])}, mean delay {_fmt(s['link_delay_s'], ' s')}",
    ]
    width = max([11, *(len(str(row["slot"])) for row in s["per_vehicle"][1:])])
    for row in s["per_vehicle"][1:]:
        lines.append(
            f"    uav{row['vehicle']} {row['slot']:<{width}} reward {_fmt(row['normalized_reward'])}"
            f" (master cmd {_fmt(row.get('normalized_reward_master_cmd'))})  "
            f"error {_fmt(row['mean_position_error_m'], ' m')}  delivery {_fmt(row['link']['delivery_ratio'])}"
            + (f"  FAULTED {row['faults']}" if row.get("faults") else "")
        )
    lines += [_fault_line(f) for f in s.get("faults", [])]
    lines += [f"  warning: {w}" for w in s["warnings"]]
    return "\n".join(lines)


def _fault_line(f: dict[str, Any]) -> str:
    """One line per scripted fault: when, on whom, what followed."""
    if not f["started"]:
        return f"  fault {f['index']} {f['kind']}: never started (its anchor never came)"
    seq = ", ".join(f"{e['kind']} uav{e['vehicle']} +{e['after_s']:g} s" for e in f["followed"]
                    if e["kind"] != "vehicle:mode") or "nothing"
    return (f"  fault {f['index']} {f['kind']} on {f['vehicles'] or 'all'} at {f['start_s']:g} s: {seq}; "
            f"closest approach {_fmt(f.get('closest_m'), ' m')}")


def run(args: argparse.Namespace) -> int:
    from fieldbci.scoring.plots import plot_comparison, plot_trial  # matplotlib only when asked

    runs: list[dict[str, Any]] = []
    plot_dir = Path(args.plots) if args.plots else None
    if plot_dir is not None and plot_dir.exists() and not plot_dir.is_dir():
        raise FieldbciError(f"{plot_dir}: --plots needs a directory, this is a file")
    written: list[Path] = []
    for i, path in enumerate(args.logs):
        data = read_log(path)
        scores, series = score_data(data, with_series=plot_dir is not None)
        runs.append(scores)
        if plot_dir is not None and series is not None and data.mission is not None:
            sub = plot_dir if len(args.logs) == 1 else plot_dir / f"{i:03d}_{Path(path).stem}"
            written += plot_trial(series, data.mission, scores, sub)
    result: dict[str, Any] = runs[0] if len(runs) == 1 else {
        "runs": runs, **aggregate(runs, include_incomplete=args.include_incomplete)}
    if plot_dir is not None and len(runs) > 1:
        written.append(plot_comparison(result, plot_dir))
    if args.json:
        json.dump(result, sys.stdout, indent=1)
        print()
    else:
        print("\n\n".join(_text(s) for s in runs))
        if len(runs) > 1:
            print("\nmean with 95% CI (Student t) by algorithm and swarm size:")
            print(comparison_table(result))
    for p in written:
        print(f"plot: {p}", file=sys.stderr)
    return 0
