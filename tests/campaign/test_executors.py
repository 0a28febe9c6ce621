"""The executor changes nothing but speed: --workers 1, --workers 2 and --ray (a local Ray
instance of 2 CPUs, started and stopped by the run) give identical rows per (cell, seed)."""

from __future__ import annotations

from pathlib import Path

import duckdb
import pyarrow.parquet as pq
import pytest
from campaign_helpers import EXECUTION_COLUMNS, cli, same, write

from fieldbci import api

CAMPAIGN = """
name: executors
runs: 2
seed: 11
grid:
  mission: [TINY]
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
        assert "4/4 runs" in res.stderr and "0 failed" in res.stderr  # the progress bar's last line
    base = _rows(outs["w1"])
    assert len(base) == 4
    assert {r["status"] for r in base.values()} == {"ok"}
    assert {r["executor"] for r in _rows(outs["ray"]).values()} == {"ray"}
    for name in ("w2", "ray"):
        other = _rows(outs[name])
        assert set(other) == set(base)
        for key, row in base.items():
            diff = [c for c in row if c not in EXECUTION_COLUMNS and not same(row[c], other[key][c])]
            assert diff == [], (name, key, diff)
    # Not trivially equal: the seeds differ, and so do the noisy-GPS flights and the energy.
    r = sorted(base.values(), key=lambda r: (r["vary_x.compute.workload_cycles_per_bit"], r["seed"]))
    assert [x["seed"] for x in r] == [11, 12, 11, 12]
    assert r[0]["mean_position_error_cruise_m"] != r[1]["mean_position_error_cruise_m"]
    # Computation energy is W_i x bits x xi x f^2 per step: 4x the workload, 4x the energy.
    assert r[2]["energy_j.computation"] == pytest.approx(4.0 * r[0]["energy_j.computation"], rel=0.02)
    for row in r:
        assert row["extra_json"] is None  # every metric of the scorer has its own column
        assert Path(str(row["log_path"])).is_file()
        assert 0.0 < row["normalized_reward"] <= 1.0 and row["completed"] is True
    # One table for everyone: pyarrow, DuckDB on the directory, pandas-free.
    assert pq.read_table(outs["w1"] / "results.parquet").num_rows == 4
    q = duckdb.sql(f"select count(*), count(distinct run_id), avg(\"energy_j.computation\") "
                   f"from read_parquet('{outs['w1'] / 'results.parquet'}')").fetchall()[0]
    assert q[0] == 4 and q[1] == 4
    assert q[2] == pytest.approx(sum(x["energy_j.computation"] for x in r) / 4)

    # status and report of the same directory
    st = cli("campaign", "status", str(outs["w1"]), cwd=tmp_path)
    assert st.returncode == 0, st.stderr
    assert "total: 4/4 runs written (0 failed), 0 missing" in st.stdout
    rep = cli("campaign", "report", str(outs["w1"]), "--out", str(tmp_path / "rep"), cwd=tmp_path)
    assert rep.returncode == 0, rep.stderr
    files = {Path(p).name for p in rep.stdout.split()}
    assert "executors-normalized_reward-vs-compute_workload_cycles_per_bit.png" in files
    assert "executors-energy_j_total-vs-compute_workload_cycles_per_bit.svg" in files
    assert "executors-energy_j_comp_comm-vs-compute_workload_cycles_per_bit.png" in files
    assert all((tmp_path / "rep" / n).stat().st_size > 1000 for n in files)
    md = (tmp_path / "rep" / "summary.md").read_text()
    low = [x for x in r if x["vary_x.compute.workload_cycles_per_bit"] == 500.0]
    mean = sum(float(x["normalized_reward"]) for x in low) / 2
    line = next(ln for ln in md.splitlines() if ln.startswith("| ") and "| 500 |" in ln)
    assert f"{mean:.4g} ± " in line and "| 2 | 0 | 0 |" in line
    # the paper's energy (computation + communication) beside the total, propulsion included
    comp = sum(float(x["energy_j.comp_comm"]) for x in low) / 2
    total = sum(float(x["energy_j.total"]) for x in low) / 2
    assert f"{comp:.4g} ± " in line and f"{total:.4g} ± " in line and total > 100 * comp
