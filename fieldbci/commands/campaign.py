"""`fieldbci campaign run|status|report`: sweeps of missions x policies x settings x seeds."""

from __future__ import annotations

import argparse
from typing import Any

from fieldbci.errors import FieldbciError


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("campaign", help="run a campaign (grid of missions x policies x settings x seeds)",
                              description="Campaigns: a sweep defined in one YAML file, results in one Parquet table.")
    sub = p.add_subparsers(dest="campaign_command", metavar="ACTION", required=True)

    r = sub.add_parser("run", help="fly every missing run of a campaign (resumable)",
                       description="Fly the campaign's runs that DIR does not hold yet; each finished run is "
                       "written at once to DIR/results.parquet, logs to DIR/logs/. Run it again to resume.")
    r.add_argument("campaign", metavar="FILE", help="campaign YAML file")
    r.add_argument("--out", required=True, metavar="DIR", help="output directory (results, logs)")
    r.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                   help="local worker processes, or the CPUs of a local Ray instance (default: all cores)")
    r.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run every run as a Ray task: on a local instance, or on the cluster at ADDRESS")
    r.add_argument("--runs", type=_positive_int, default=None, metavar="N",
                   help="runs per cell instead of the file's (recorded in the results and the figures)")
    r.add_argument("--retry-failed", action="store_true", help="fly failed runs again (their rows are replaced)")
    r.add_argument("--check", action="store_true", help="only check the campaign and print its plan")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=run_cmd)

    s = sub.add_parser("status", help="done / missing / failed runs per cell")
    s.add_argument("out", metavar="DIR", help="a campaign's output directory")
    s.set_defaults(func=status_cmd)

    rep = sub.add_parser("report", help="figures (PNG, SVG) and a summary table (markdown) of a campaign")
    rep.add_argument("out", metavar="DIR", help="a campaign's output directory")
    rep.add_argument("--out", dest="report_dir", metavar="REPORT_DIR", default=None,
                     help="where the report goes (default DIR/report)")
    rep.set_defaults(func=report_cmd)
    f = sub.add_parser("faults", help="per fault kind and mission: runs, logs, lost followers, separation, failsafes",
                       description="The fault campaign's table (missions with `faults:`): per fault kind and "
                       "mission, runs flown, logs complete, followers lost (expected and not), every "
                       "separation violation with its fault, and each fault's reaction within its limit.")
    f.add_argument("out", metavar="DIR", help="a campaign's output directory")
    f.add_argument("--md", metavar="FILE", default=None, help="also write the table (markdown) here")
    f.add_argument("--json", metavar="FILE", default=None, help="also write the table as JSON here")
    f.set_defaults(func=faults_cmd)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def run_cmd(args: argparse.Namespace) -> int:
    from fieldbci.campaign.driver import load_plan, run_campaign

    if args.check:
        plan = load_plan(args.campaign, runs=args.runs)
        for line in plan.skipped:
            print(line)
        print(f"campaign {plan.spec.name}: ok: {len(plan.cells)} cells x {plan.runs_per_cell} runs "
              f"= {len(plan.cells) * plan.runs_per_cell} runs ({plan.spec.runner})")
        return 0
    if args.ray is not None and args.ray != "" and args.workers is not None:
        raise FieldbciError("--workers sizes a local Ray instance; with --ray ADDRESS the cluster has its own CPUs")
    outcome = run_campaign(
        args.campaign, args.out, workers=args.workers, ray=args.ray is not None, ray_address=args.ray or None,
        runs=args.runs, retry_failed=args.retry_failed, progress=not args.no_progress,
    )
    print(f"{outcome.out_dir}: {outcome.flown} runs flown ({outcome.failed} failed), "
          f"{outcome.already} already written, {outcome.total} in the campaign")
    return 1 if outcome.failed else 0


def status_cmd(args: argparse.Namespace) -> int:
    from fieldbci.campaign.report import campaign_status, status_table

    st = campaign_status(args.out)
    print(status_table(st))
    return 0 if st.complete else 1


def report_cmd(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fieldbci.campaign.report import write_report

    out = Path(args.report_dir) if args.report_dir else Path(args.out) / "report"
    paths = write_report(args.out, out)
    for p in paths:
        print(p)
    return 0


def faults_cmd(args: argparse.Namespace) -> int:
    """Exit 0 when nothing was lost: every log complete, no unexpected loss, no violation."""
    import json
    from pathlib import Path

    from fieldbci.campaign.faults import as_json, fault_table, markdown

    groups = fault_table(args.out)
    text = markdown(groups)
    print(text, end="")
    if args.md:
        Path(args.md).write_text(text)
    if args.json:
        Path(args.json).write_text(json.dumps(as_json(groups), indent=1) + "\n")
    clean = all(g.logs_complete == g.runs and not g.unexpected and not g.violations for g in groups)
    return 0 if clean else 1
