"""The executor changes nothing but speed: --workers 1, --workers 2 and --ray (a local Ray
instance of 2 CPUs, started and stopped by the run) give identical rows per (cell, seed).
Two cells of one run each, six short flights in all (tiny cut down: campaign_helpers.SHORT_TINY);
the report's mean and 95 % CI over several runs are checked on numbers at the end."""

from __future__ import annotations

from pathlib import Path

import duckdb
import pyarrow.parquet as pq
import pytest
from campaign_helpers import EXECUTION_COLUMNS, cli, same, write

from fieldbci import api

CAMPAIGN = """
name: executors
runs: 1
seed: 11
grid:
  mission: [SHORT]
  policy: [expert-telemetry]
  vary:
    compute.workload_cycles_per_bit: [500, 2000]
"""


def _rows(out: Path) -> dict[tuple[str, int], dict[str, object]]:
    t = api.load_results(out)
    return {(r["cell_id"], r["seed"]): r for r in t.to_pylist()}


def test_workers_1_2_and_ray_give_identical_metrics(tmp_path: Path) -> None:
    f = write(tmp_path / "c.yaml", CAMPAIGN)
    outs = {}
    for name, args in (("w1", ["--workers", "1"]), ("w2", ["--workers", "2"]), ("ray", ["--ray", "--workers", "2"])):
        outs[name] = tmp_path / name
        res = cli("campaign", "run", str(f), "--out", str(outs[name]), *args, cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        assert "2/2 runs" in res.stderr and "0 failed" in res.stderr  # the progress bar's last line
    base = _rows(outs["w1"])
    assert len(base) == 2
    assert {r["status"] for r in base.values()} == {"ok"}
    assert {r["executor"] for r in _rows(outs["ray"]).values()} == {"ray"}
    for name in ("w2", "ray"):
        other = _rows(outs[name])
        assert set(other) == set(base)
        for key, row in base.items():
            diff = [c for c in row if c not in EXECUTION_COLUMNS and not same(row[c], other[key][c])]
            assert diff == [], (name, key, diff)
    # Not trivially equal: the two cells' energies differ. The workload is the one thing varied and
    # flies the same seed (the same noisy-GPS flight); computation energy is W_i x bits x xi x f^2
    # per step: 4x the workload, 4x the energy.
    r = sorted(base.values(), key=lambda r: r["vary_x.compute.workload_cycles_per_bit"])
    assert [x["seed"] for x in r] == [11, 11]
    assert r[0]["mean_position_error_cruise_m"] == r[1]["mean_position_error_cruise_m"]
    assert r[1]["energy_j.computation"] == pytest.approx(4.0 * r[0]["energy_j.computation"], rel=0.02)
    for row in r:
        assert row["extra_json"] is None  # every metric of the scorer has its own column
        assert Path(str(row["log_path"])).is_file()
        assert 0.0 < row["normalized_reward"] <= 1.0 and row["completed"] is True
    # One table for everyone: pyarrow, DuckDB on the directory, pandas-free.
    assert pq.read_table(outs["w1"] / "results.parquet").num_rows == 2
    q = duckdb.sql(f"select count(*), count(distinct run_id), avg(\"energy_j.computation\") "
                   f"from read_parquet('{outs['w1'] / 'results.parquet'}')").fetchall()[0]
    assert q[0] == 2 and q[1] == 2
    assert q[2] == pytest.approx(sum(x["energy_j.computation"] for x in r) / 2)

    # status and report of the same directory
    st = cli("campaign", "status", str(outs["w1"]), cwd=tmp_path)
    assert st.returncode == 0, st.stderr
    assert "total: 2/2 runs written (0 failed), 0 missing" in st.stdout
    rep = cli("campaign", "report", str(outs["w1"]), "--out", str(tmp_path / "rep"), cwd=tmp_path)
    assert rep.returncode == 0, rep.stderr
    files = {Path(p).name for p in rep.stdout.split()}
    assert "executors-normalized_reward-vs-compute_workload_cycles_per_bit.png" in files
    assert "executors-energy_j_total-vs-compute_workload_cycles_per_bit.svg" in files
    assert "executors-energy_j_comp_comm-vs-compute_workload_cycles_per_bit.png" in files
    assert all((tmp_path / "rep" / n).stat().st_size > 1000 for n in files)
    md = (tmp_path / "rep" / "summary.md").read_text()
    low = r[0]  # one run per cell: its values, no CI
    line = next(ln for ln in md.splitlines() if ln.startswith("| ") and "| 500 |" in ln)
    assert f"| {float(low['normalized_reward']):.4g} |" in line and "| 1 | 0 | 0 |" in line
    # the paper's energy (computation + communication) beside the total, propulsion included
    comp, total = float(low["energy_j.comp_comm"]), float(low["energy_j.total"])
    assert f"| {comp:.4g} |" in line and f"| {total:.4g} |" in line and total > 100 * comp


def test_the_summary_cells_show_mean_and_95_ci_over_the_runs() -> None:
    # Three runs 1, 2, 3: mean 2, sample std 1, t_{0.975,2} = 4.303: CI 4.303 / sqrt(3) = 2.48.
    from fieldbci.campaign.report import _fmt, _stats

    assert _fmt(_stats([1.0, 2.0, 3.0])) == "2 ± 2.5"
    assert _fmt(_stats([0.5, None])) == "0.5"  # one value: no CI (as the one-run cells above)
    assert _fmt(_stats([None])) == "-"
