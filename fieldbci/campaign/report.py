"""What a campaign directory holds: status per cell, and the report (figures against every
varied parameter with 95 % CI bands, one line per policy, one panel per swarm size; a
markdown table of means and CIs per cell).

Only runs whose mission completed (`status == "ok"`) enter a mean: a run that did not
finish is counted beside the means, never averaged in as a good one.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fieldbci.campaign.store import read_results, results_dir
from fieldbci.errors import FieldbciError
from fieldbci.scoring.aggregate import mean_ci95

REPORT_METRICS: tuple[tuple[str, str], ...] = (
    ("normalized_reward", "normalized reward"),
    ("mean_position_error_cruise_m", "relative position error, cruise (m)"),
    ("completion_time_s", "completion time (s)"),
    # The paper's energy is computation + communication (its Fig. 6 moves with the workload);
    # propulsion dwarfs it by three orders of magnitude, so the total gets its own line.
    ("energy_j.comp_comm", "computation + communication energy (J)"),
    ("energy_j.total", "total energy, propulsion included (J)"),
)


def _stats(values: Sequence[Any]) -> dict[str, Any]:
    """Mean and 95 % CI of the non-null values."""
    return mean_ci95([float(v) for v in values if v is not None])


@dataclass
class CellStatus:
    cell_id: str
    mission: str
    policy: str
    n_followers: int
    vary: dict[str, Any]
    planned: int
    ok: int = 0
    incomplete: int = 0
    failed: int = 0

    @property
    def missing(self) -> int:
        return self.planned - self.ok - self.incomplete - self.failed


@dataclass
class Status:
    campaign: str
    runs_per_cell: int
    runs_in_file: int
    vary: list[str]
    cells: list[CellStatus]
    skipped: list[str]
    stale_rows: int = 0  # rows of runs not in the current plan (another runs count, an edited grid)
    errors: dict[str, int] = field(default_factory=dict)  # failure message -> count

    @property
    def complete(self) -> bool:
        return all(c.missing == 0 for c in self.cells)


def _plan(out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    p = Path(out_dir) / "plan.json"
    if not p.is_file():
        raise FieldbciError(f"{out_dir}: no plan.json here (not a campaign output directory)")
    try:
        plan: dict[str, Any] = json.loads(p.read_text())
    except ValueError as exc:
        raise FieldbciError(f"{p}: unreadable ({exc})") from None
    return plan


def campaign_status(out_dir: str | os.PathLike[str]) -> Status:
    plan = _plan(out_dir)
    if not results_dir(out_dir).is_dir():
        raise FieldbciError(f"{out_dir}: no results.parquet here")
    t = read_results(out_dir, columns=None)
    rows = t.select(["run_id", "status", "error"]).to_pylist() if t.num_rows else []
    by_run = {r["run_id"]: r for r in rows}
    cells = []
    planned_ids: set[str] = set()
    errors: dict[str, int] = defaultdict(int)
    for c in plan["cells"]:
        cs = CellStatus(c["cell_id"], c["mission"], c["policy"], int(c["n_followers"]), c["vary"], len(c["run_ids"]))
        for rid in c["run_ids"]:
            planned_ids.add(rid)
            r = by_run.get(rid)
            if r is None:
                continue
            setattr(cs, r["status"], getattr(cs, r["status"]) + 1)
            if r["status"] == "failed":
                errors[str(r["error"]).split(" (at ")[0][:120]] += 1
        cells.append(cs)
    return Status(plan["campaign"], int(plan["runs_per_cell"]), int(plan["runs_in_file"]), list(plan["vary"]),
                  cells, list(plan.get("skipped", [])), stale_rows=len(set(by_run) - planned_ids), errors=dict(errors))


def _table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(str(r[i])) for r in [head, *rows]) for i in range(len(head))]
    return "\n".join("  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)) for r in [head, *rows])


def _vary_text(vary: dict[str, Any]) -> str:
    return ", ".join(f"{k}={json.dumps(v, separators=(',', ':'))}" for k, v in vary.items()) or "-"


def status_table(st: Status) -> str:
    rows = [[c.mission, c.policy, str(c.n_followers), _vary_text(c.vary), str(c.ok + c.incomplete),
             str(c.missing), str(c.failed), str(c.incomplete)] for c in st.cells]
    out = [f"campaign {st.campaign}: {len(st.cells)} cells x {st.runs_per_cell} runs"
           + (f" (file says {st.runs_in_file})" if st.runs_per_cell != st.runs_in_file else ""),
           _table(["mission", "policy", "followers", "vary", "done", "missing", "failed", "incomplete"], rows)]
    done = sum(c.ok + c.incomplete for c in st.cells)
    total = sum(c.planned for c in st.cells)
    failed = sum(c.failed for c in st.cells)
    out.append(f"total: {done + failed}/{total} runs written ({failed} failed), "
               f"{total - done - failed} missing" + (f"; {st.stale_rows} rows outside this plan" if st.stale_rows else ""))
    out += [f"failed {n}x: {msg}" for msg, n in sorted(st.errors.items(), key=lambda kv: -kv[1])]
    out += st.skipped
    return "\n".join(out)


def _fmt(m: dict[str, Any]) -> str:
    if m["mean"] is None:
        return "-"
    if m["ci95"] is None:
        return f"{m['mean']:.4g}"
    return f"{m['mean']:.4g} ± {m['ci95']:.2g}"


def summary_markdown(st: Status, rows: list[dict[str, Any]]) -> str:
    by_cell: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if r["status"] == "ok":
            by_cell[r["cell_id"]].append(r)
    head = ["mission", "policy", "followers", *st.vary, "ok", "incomplete", "failed", *(lbl for _, lbl in REPORT_METRICS)]
    lines = [f"# Campaign {st.campaign}", "",
             f"{st.runs_per_cell} runs per cell" + (f" (the file asks {st.runs_in_file})" if st.runs_per_cell != st.runs_in_file else "")
             + "; means with 95 % CI (Student t) over the runs whose mission completed.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in st.cells:
        vals = [json.dumps(c.vary[p], separators=(",", ":")) for p in st.vary]
        ms = [_fmt(_stats([r.get(k) for r in by_cell[c.cell_id]])) for k, _ in REPORT_METRICS]
        cells = [c.mission, c.policy, str(c.n_followers), *vals, str(c.ok), str(c.incomplete), str(c.failed), *ms]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _policy_name(row: dict[str, Any]) -> str:
    return str(row.get("policy_algo") or row["policy"])


def _colours(names: Sequence[str]) -> dict[str, Any]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return {n: cmap(i % 10) for i, n in enumerate(sorted(set(names)))}


def plot_against(st: Status, rows: list[dict[str, Any]], path: str, out: Path) -> list[Path]:
    """One figure per metric: x = the varied parameter, one panel per swarm size, one line
    (mean, 95 % CI band) per policy and combination of the other varied parameters."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] == "ok" and r.get(f"vary_x.{path}") is not None]
    sizes = sorted({int(r["n_followers"]) for r in rows})
    colours = _colours([_policy_name(r) for r in rows])
    others = [p for p in st.vary if p != path]
    written: list[Path] = []
    x_label = path + (" (number of items)" if any(str(r.get(f"vary.{path}", "")).startswith("[") for r in rows) else "")
    for key, label in REPORT_METRICS:
        fig, axes = plt.subplots(1, len(sizes), figsize=(max(6.4, 4.6 * len(sizes)), 4.0), squeeze=False, sharey=True)
        for ax, n in zip(axes[0], sizes, strict=True):
            groups: dict[tuple[str, str], dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
            for r in ok:
                if int(r["n_followers"]) != n or r.get(key) is None:
                    continue
                other = ", ".join(f"{p.split('.')[-1]}={r[f'vary.{p}']}" for p in others)
                groups[(_policy_name(r), other)][float(r[f"vary_x.{path}"])].append(float(r[key]))
            styles = ["-", "--", ":", "-."]
            other_keys = sorted({o for _, o in groups})
            for (pol, other), pts in sorted(groups.items()):
                xs = sorted(pts)
                stats = [mean_ci95(pts[x]) for x in xs]
                mean = [float(s["mean"] or 0.0) for s in stats]  # every point has >= 1 value
                ci = [float(s["ci95"] or 0.0) for s in stats]
                ls = styles[other_keys.index(other) % len(styles)]
                ax.plot(xs, mean, ls, marker="o", color=colours[pol], label=pol + (f" ({other})" if other else ""))
                ax.fill_between(xs, [m - c for m, c in zip(mean, ci, strict=True)],
                                [m + c for m, c in zip(mean, ci, strict=True)], color=colours[pol], alpha=0.18, lw=0)
            ax.set_title(f"{n} followers", fontsize=10)
            ax.set_xlabel(x_label)
            ax.grid(alpha=0.3)
            if groups:
                ax.legend(fontsize=7)
        axes[0][0].set_ylabel(label)
        runs = f"{st.runs_per_cell} runs per point" + (
            f" (reduced from {st.runs_in_file})" if st.runs_per_cell < st.runs_in_file else "")
        fig.suptitle(f"{st.campaign}: {label}\nmean and 95 % CI (Student t), {runs}", fontsize=10)
        fig.tight_layout()
        stem = f"{st.campaign}-{key.replace('.', '_')}-vs-{path.replace('.', '_')}"
        for ext in ("png", "svg"):
            p = out / f"{stem}.{ext}"
            fig.savefig(p, dpi=120)
            written.append(p)
        plt.close(fig)
    return written


def plot_by_policy(st: Status, rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """No varied parameter: each metric per policy (mean, 95 % CI), one panel per swarm size."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] == "ok"]
    sizes = sorted({int(r["n_followers"]) for r in rows})
    colours = _colours([_policy_name(r) for r in rows])
    fig, axes = plt.subplots(len(REPORT_METRICS), len(sizes), figsize=(max(6.4, 4.6 * len(sizes)), 2.6 * len(REPORT_METRICS)),
                             squeeze=False)
    for j, n in enumerate(sizes):
        pols = sorted({_policy_name(r) for r in rows if int(r["n_followers"]) == n})
        for i, (key, label) in enumerate(REPORT_METRICS):
            ax = axes[i][j]
            for x, pol in enumerate(pols):
                s = _stats([r.get(key) for r in ok if int(r["n_followers"]) == n and _policy_name(r) == pol])
                if s["mean"] is not None:
                    ax.errorbar([x], [s["mean"]], yerr=[s["ci95"] or 0.0], fmt="o", color=colours[pol], capsize=4)
            ax.set_xticks(range(len(pols)), pols, fontsize=8)
            ax.set_ylabel(label, fontsize=8)
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(f"{n} followers", fontsize=10)
    runs = f"{st.runs_per_cell} runs per cell" + (
        f" (reduced from {st.runs_in_file})" if st.runs_per_cell < st.runs_in_file else "")
    fig.suptitle(f"{st.campaign}: mean and 95 % CI (Student t), {runs}", fontsize=10)
    fig.tight_layout()
    written = []
    for ext in ("png", "svg"):
        p = out / f"{st.campaign}-by-policy.{ext}"
        fig.savefig(p, dpi=120)
        written.append(p)
    plt.close(fig)
    return written


def write_report(out_dir: str | os.PathLike[str], report_dir: str | os.PathLike[str]) -> list[Path]:
    """Figures (PNG and SVG) and summary.md for the campaign in `out_dir`; returns the files."""
    st = campaign_status(out_dir)
    t = read_results(out_dir)
    if t.num_rows == 0:
        raise FieldbciError(f"{out_dir}: no results yet (run `fieldbci campaign run` first)")
    planned = {rid for c in _plan(out_dir)["cells"] for rid in c["run_ids"]}
    rows = [r for r in t.to_pylist() if r["run_id"] in planned]
    out = Path(report_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for path in st.vary:
        written += plot_against(st, rows, path, out)
    if not st.vary:
        written += plot_by_policy(st, rows, out)
    md = out / "summary.md"
    md.write_text(summary_markdown(st, rows) + "\n```\n" + status_table(st) + "\n```\n")
    written.append(md)
    return written

