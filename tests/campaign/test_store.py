"""The results dataset without flying: one schema for every part, atomic parts, unknown
metrics kept in extra_json, the part name as the run's identity."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import duckdb
import pyarrow.parquet as pq
import pytest

from fieldbci.campaign.spec import CampaignError
from fieldbci.campaign.store import ResultStore, flatten_score, read_results


def _row(run_id: str, **extra: object) -> dict[str, object]:
    return {"run_id": run_id, "cell_id": "c", "status": "ok", "seed": 1, "wall_s": 2.5,
            "finished_at": dt.datetime(2026, 1, 1, tzinfo=dt.UTC), "vary.radio.extra_loss": "0.5",
            "vary_x.radio.extra_loss": 0.5, **extra}


def test_flatten_names_metrics_by_dotted_path_and_keeps_unknown_ones() -> None:
    score = {"log": "x.mcap", "mission": "m", "seed": 3, "normalized_reward": 0.9, "completed": True,
             "energy_j": {"total": 1.5, "computation": None, "brand_new": 7.0},
             "link": {"transmissions": 10}, "per_vehicle": [{"vehicle": 0}], "warnings": ["w"],
             "faults": {"count": 2}}
    flat = flatten_score(score)
    assert flat["normalized_reward"] == 0.9 and flat["energy_j.total"] == 1.5 and flat["energy_j.computation"] is None
    assert flat["link.transmissions"] == 10
    assert json.loads(flat["per_vehicle"]) == [{"vehicle": 0}] and json.loads(flat["warnings"]) == ["w"]
    assert json.loads(flat["extra_json"]) == {"energy_j.brand_new": 7.0, "faults.count": 2}
    assert "log" not in flat and "mission" not in flat and "seed" not in flat  # identity columns, set by the driver


def test_parts_share_one_schema_whatever_is_null_and_a_rewrite_replaces(tmp_path: Path) -> None:
    store = ResultStore(tmp_path, ["radio.extra_loss"])
    store.write(_row("a", normalized_reward=0.8))
    store.write(_row("b", status="failed", error="boom"))  # no metrics at all
    store.write(_row("c", **flatten_score({"normalized_reward": None, "completion_time_s": 12.0})))
    t = read_results(tmp_path)
    assert t.num_rows == 3 and t.schema == store.schema
    assert dict(zip(t.column("run_id").to_pylist(), t.column("normalized_reward").to_pylist(), strict=True)) == {
        "a": 0.8, "b": None, "c": None}
    # Flying a run again replaces its row: same part name, no duplicate.
    store.write(_row("b", normalized_reward=0.7))
    assert duckdb.sql(f"select count(*), count(distinct run_id) from read_parquet('{store.path}')").fetchall() == [(3, 3)]
    assert store.statuses() == {"a": "ok", "b": "ok", "c": "ok"}
    # A half-written temporary of a killed driver is invisible to readers and cleaned up.
    (store.path / ".tmp-d-123").write_bytes(b"PAR1 half a file")
    assert pq.read_table(store.path).num_rows == 3
    ResultStore(tmp_path, ["radio.extra_loss"])
    assert not (store.path / ".tmp-d-123").exists()


def test_a_directory_of_another_sweep_is_refused(tmp_path: Path) -> None:
    ResultStore(tmp_path, ["radio.extra_loss"]).write(_row("a"))
    with pytest.raises(CampaignError, match="give another --out"):
        ResultStore(tmp_path, ["compute.workload_cycles_per_bit"])
