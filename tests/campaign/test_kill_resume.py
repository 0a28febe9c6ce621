"""SIGKILL of the driver mid-campaign: what was written stays whole and readable (pyarrow,
DuckDB), the rerun flies only the missing runs, and ends with every run once."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import duckdb
import pyarrow.parquet as pq
from campaign_helpers import cli, write

CAMPAIGN = """
name: killed
runs: 4
seed: 100
grid:
  mission: [SHORT]
  policy: [expert-telemetry]
"""


def _parts(out: Path) -> list[Path]:
    return sorted((out / "results.parquet").glob("part-*.parquet"))


def test_sigkill_of_the_driver_loses_no_row_and_the_rerun_completes_without_duplicates(tmp_path: Path) -> None:
    f = write(tmp_path / "c.yaml", CAMPAIGN)
    out = tmp_path / "out"
    args = [sys.executable, "-m", "fieldbci", "campaign", "run", str(f), "--out", str(out), "--workers", "2",
            "--no-progress"]
    proc = subprocess.Popen(args, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240.0
    try:
        while len(_parts(out)) < 2:
            assert proc.poll() is None, f"driver ended before the kill: {proc.stderr.read() if proc.stderr else ''}"
            assert time.monotonic() < deadline, "no 2 runs written in 240 s"
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=0.1)  # a bounded wait on the driver, not a sleep
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    before = {p.name: p.read_bytes() for p in _parts(out)}
    assert 2 <= len(before) < 4

    # Readable right after the kill, by both readers, with exactly the parts written.
    t = pq.read_table(out / "results.parquet")
    assert t.num_rows == len(before)
    assert len(set(t.column("run_id").to_pylist())) == len(before)
    assert set(t.column("status").to_pylist()) == {"ok"}
    n, distinct = duckdb.sql(f"select count(*), count(distinct run_id) from read_parquet('{out / 'results.parquet'}')"
                             ).fetchall()[0]
    assert (n, distinct) == (len(before), len(before))
    st = cli("campaign", "status", str(out), cwd=tmp_path)
    assert st.returncode == 1 and f"{4 - len(before)} missing" in st.stdout

    # Rerun: only the missing runs fly.
    res = cli("campaign", "run", str(f), "--out", str(out), "--workers", "2", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert f"{len(before)} written, {4 - len(before)} to fly" in res.stderr
    t = pq.read_table(out / "results.parquet")
    assert t.num_rows == 4
    assert sorted(t.column("seed").to_pylist()) == [100, 101, 102, 103]
    assert len(set(t.column("run_id").to_pylist())) == 4
    assert set(t.column("status").to_pylist()) == {"ok"}
    # The rows written before the kill were not flown again: byte for byte the same parts.
    assert all((out / "results.parquet" / name).read_bytes() == data for name, data in before.items())
    assert duckdb.sql(f"select count(distinct seed) from read_parquet('{out / 'results.parquet'}')").fetchall()[0][0] == 4
    st = cli("campaign", "status", str(out), cwd=tmp_path)
    assert st.returncode == 0 and "total: 4/4 runs written (0 failed), 0 missing" in st.stdout
    # A third run flies nothing.
    res = cli("campaign", "run", str(f), "--out", str(out), cwd=tmp_path)
    assert res.returncode == 0 and "4 written, 0 to fly" in res.stderr
