"""`run_campaign`: check the campaign, skip the runs already written, fly the rest, write each
row the moment its run finishes.

DIR/ holds:
    campaign.yaml        the campaign file as given (first run)
    plan.json            cells, their keys and run ids (rewritten atomically on each run)
    results.parquet/     one part per finished run (see store.py)
    logs/                one MCAP log per run
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from fieldbci import __version__
from fieldbci.campaign.cells import Plan, RunTask, expand, vary_columns
from fieldbci.campaign.executors import LocalPool, RayExecutor
from fieldbci.campaign.progress import Progress
from fieldbci.campaign.spec import CampaignError, read_campaign
from fieldbci.campaign.store import ResultStore, flatten_score

log = logging.getLogger(__name__)


@dataclass
class CampaignOutcome:
    out_dir: Path
    total: int  # runs in the plan
    already: int  # written before this call
    flown: int  # finished in this call
    failed: int  # failed rows written in this call
    skipped: list[str]


def load_plan(campaign_file: str | os.PathLike[str], *, runs: int | None = None,
              base_dir: str | os.PathLike[str] | None = None) -> Plan:
    """Read and check a campaign file into its plan (CampaignError before anything flies)."""
    spec, _ = read_campaign(campaign_file)
    if runs is not None and runs < 1:
        raise CampaignError(f"--runs must be >= 1, got {runs}")
    return expand(spec, base_dir=base_dir if base_dir is not None else Path(campaign_file).parent, runs=runs)


def _write_json_atomic(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1, default=str))
    os.replace(tmp, path)


def plan_record(plan: Plan) -> dict[str, Any]:
    return {
        "campaign": plan.spec.name,
        "runner": plan.spec.runner,
        "runs_per_cell": plan.runs_per_cell,
        "runs_in_file": plan.spec.runs,
        "seed": plan.spec.seed,
        "vary": list(plan.vary_paths),
        "skipped": plan.skipped,
        "cells": [
            {"cell_id": c.cell_id, "mission": c.mission_label, "policy": c.policy.label,
             "n_followers": c.n_followers, "vary": {k: v for k, v in c.vary},
             "run_ids": [t.run_id for t in plan.tasks() if t.cell.cell_id == c.cell_id]}
            for c in plan.cells
        ],
    }


def _prepare_dir(out: Path, plan: Plan, campaign_text: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "logs").mkdir(exist_ok=True)
    prev = out / "plan.json"
    if prev.exists():
        old = json.loads(prev.read_text())
        if old.get("campaign") != plan.spec.name:
            raise CampaignError(f"{out}: holds campaign {old.get('campaign')!r}, not {plan.spec.name!r}: give another --out")
    copy = out / "campaign.yaml"
    if not copy.exists():
        copy.write_text(campaign_text)
    _write_json_atomic(prev, plan_record(plan))


def _task_dict(t: RunTask, plan: Plan, out: Path) -> dict[str, Any]:
    c = t.cell
    stem = Path(c.policy.label).stem
    return {
        "runner": plan.spec.runner,
        "mission_yaml": c.mission.yaml_text,
        "mission_source": c.mission.source,
        "policy": c.policy.path,
        "seed": t.seed,
        "log_path": str(out / "logs" / f"{c.mission.name}-{stem}-s{t.seed}-{t.run_id[:10]}.mcap"),
        "max_sim_s": plan.spec.max_sim_s,
        "speed": plan.spec.sitl_speed,
    }


def _row(t: RunTask, plan: Plan, result: dict[str, Any], executor: str) -> dict[str, Any]:
    c = t.cell
    row: dict[str, Any] = {
        "run_id": t.run_id, "cell_id": c.cell_id, "campaign": plan.spec.name, "runner": plan.spec.runner,
        "mission": c.mission_label, "mission_name": c.mission.name, "policy": c.policy.label,
        "policy_algo": c.policy.algo, "n_followers": c.n_followers, "run_index": t.index, "seed": t.seed,
        "runs_planned": plan.runs_per_cell, "runs_in_file": plan.spec.runs,
        "status": result["status"], "error": result["error"], "log_path": result["log_path"],
        "wall_s": result["wall_s"], "cpu_s": result["cpu_s"], "fieldbci_version": __version__,
        "mission_sha256": c.mission.sha256, "policy_sha256": c.policy.sha256, "executor": executor,
        "host": result["host"], "finished_at": dt.datetime.now(dt.UTC),
        **vary_columns(c),
    }
    if result.get("score"):
        row.update(flatten_score(result["score"]))
    return row


def run_campaign(
    campaign_file: str | os.PathLike[str], out_dir: str | os.PathLike[str], *, workers: int | None = None,
    ray: bool = False, ray_address: str | None = None, runs: int | None = None, retry_failed: bool = False,
    base_dir: str | os.PathLike[str] | None = None, progress: bool = True, stream: TextIO | None = None,
) -> CampaignOutcome:
    """Fly every missing run of the campaign; see the module docstring for what DIR holds.

    `workers`: processes of the local pool, or CPUs of a local Ray instance (default: the
    machine's cores). `ray`: run every run as a Ray task (`ray_address`: a cluster's).
    `runs`: runs per cell instead of the file's (recorded in each row). `retry_failed`: fly
    failed runs again (their rows are replaced). `base_dir`: where relative paths in the
    campaign are looked for after the current directory (default: the file's directory).
    """
    err = stream if stream is not None else sys.stderr
    spec, text = read_campaign(campaign_file)
    plan = load_plan(campaign_file, runs=runs, base_dir=base_dir)
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    if n_workers < 1:
        raise CampaignError(f"--workers must be >= 1, got {n_workers}")
    out = Path(out_dir)
    store = ResultStore(out, plan.vary_paths)  # before anything is written: a mismatch is an error
    _prepare_dir(out, plan, text)
    for line in plan.skipped:
        print(line, file=err)
    written = store.statuses()
    tasks = plan.tasks()
    todo = [t for t in tasks if t.run_id not in written or (retry_failed and written[t.run_id] == "failed")]
    already = len(tasks) - len(todo)
    print(f"campaign {spec.name}: {len(plan.cells)} cells x {plan.runs_per_cell} runs = {len(tasks)} runs; "
          f"{already} written, {len(todo)} to fly ({'ray' if ray else f'{n_workers} local workers'})", file=err)
    executor: LocalPool | RayExecutor = (
        RayExecutor(ray_address, n_workers, spec.timeout_s) if ray else LocalPool(n_workers, spec.timeout_s)
    )
    by_id = {t.run_id: t for t in todo}
    bar = Progress(len(tasks), already, stream=err) if progress else None
    failed = 0

    def on_result(run_id: str, result: dict[str, Any]) -> None:
        nonlocal failed
        store.write(_row(by_id[run_id], plan, result, executor.name))
        failed += result["status"] == "failed"
        if result["status"] == "failed":
            log.warning("run %s failed: %s", run_id, result["error"])
        if bar is not None:
            bar.update(result["status"] == "failed")

    try:
        if todo:
            executor.run([(t.run_id, _task_dict(t, plan, out)) for t in todo], on_result)
    finally:
        if bar is not None:
            bar.close()
    return CampaignOutcome(out_dir=out, total=len(tasks), already=already, flown=len(todo), failed=failed,
                           skipped=plan.skipped)
