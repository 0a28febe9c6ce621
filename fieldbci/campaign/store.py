"""The results of a campaign: `DIR/results.parquet/`, a Parquet dataset directory with one
part file per finished run (`part-<run_id>.parquet`).

Each part is written to a hidden temporary file in the same directory, fsynced and renamed
into place, then the directory is fsynced: a driver killed at any instant leaves every
written row whole and no half file under a name that readers look at (pyarrow and DuckDB skip
names starting with "." or "_"). The part's name is the run's identity, so flying a run
again replaces its row instead of adding one: no duplicate is possible.

Every part of a dataset has one schema: the fixed columns below, the campaign's vary
columns, and the scalar metrics of `fieldbci score --json` under their dotted names
(`energy_j.total`); list-valued metrics (`per_vehicle`, `phases_s.hovers`, `warnings`) are
JSON text. A metric this table does not know yet goes into `extra_json`, never lost.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

log = logging.getLogger(__name__)

RESULTS_NAME = "results.parquet"

IDENTITY: tuple[tuple[str, pa.DataType], ...] = (
    ("run_id", pa.string()),
    ("cell_id", pa.string()),
    ("campaign", pa.string()),
    ("runner", pa.string()),
    ("mission", pa.string()),
    ("mission_name", pa.string()),
    ("policy", pa.string()),
    ("policy_algo", pa.string()),
    ("n_followers", pa.int64()),
    ("run_index", pa.int64()),
    ("seed", pa.int64()),
    ("runs_planned", pa.int64()),
    ("runs_in_file", pa.int64()),
    ("status", pa.string()),  # ok | incomplete (flew, mission not finished) | failed
    ("error", pa.string()),
    ("log_path", pa.string()),
    ("wall_s", pa.float64()),
    ("cpu_s", pa.float64()),
    ("fieldbci_version", pa.string()),
    ("mission_sha256", pa.string()),
    ("policy_sha256", pa.string()),
    ("executor", pa.string()),
    ("host", pa.string()),
    ("finished_at", pa.timestamp("ms", tz="UTC")),
)

F, N, B, J = pa.float64(), pa.int64(), pa.bool_(), pa.string()
# The metrics of `score --json` (fieldbci.scoring.trial.score_data), by dotted name.
METRICS: tuple[tuple[str, pa.DataType], ...] = (
    ("source", J), ("truncated", B), ("completed", B), ("complete", B), ("incomplete_reasons", J),
    ("duration_s", F), ("window_s.mission", F), ("window_s.cruise_legs", F),
    ("normalized_reward", F), ("normalized_reward_master_cmd", F),
    ("mean_position_error_m", F), ("mean_position_error_cruise_m", F), ("completion_time_s", F),
    ("energy_j.computation", F), ("energy_j.communication", F), ("energy_j.comp_comm", F),
    ("energy_j.propulsion", F),
    ("energy_j.total", F), ("energy_per_vehicle_j", F),
    ("min_separation_m", F), ("min_separation_pair", J), ("min_separation_t_s", F),
    ("separation_violations", N), ("separation_violation_s", F),
    ("link_delivery_ratio", F), ("link_delay_s", F),
    ("link.transmissions", N), ("link.delivered", N), ("link.delivery_ratio", F),
    ("link.delay_s", F), ("link.delay_p95_s", F), ("link.delay_max_s", F),
    ("phases_s.cruise_start", F), ("phases_s.cruise_end", F), ("phases_s.end", F),
    ("phases_s.hovers", J), ("warnings", J), ("per_vehicle", J),
    # An incomplete run's figures over what it flew (null when the run is complete).
    ("flown.window_s.mission", F), ("flown.window_s.cruise_legs", F), ("flown.normalized_reward", F),
    ("flown.normalized_reward_master_cmd", F), ("flown.mean_position_error_m", F),
    ("flown.mean_position_error_cruise_m", F), ("flown.completion_time_s", F),
    ("extra_json", J),
)
# Score keys that are identity columns here (same values, taken from the run's task).
SCORE_IDENTITY = {"log", "mission", "mission_sha256", "policy_algo", "policy_sha256", "seed", "n_followers"}
_METRIC_TYPES = dict(METRICS)


def schema_for(vary_paths: Sequence[str]) -> pa.Schema:
    fields = [pa.field(n, t) for n, t in IDENTITY]
    for p in vary_paths:
        fields += [pa.field(f"vary.{p}", pa.string()), pa.field(f"vary_x.{p}", pa.float64())]
    fields += [pa.field(n, t) for n, t in METRICS]
    return pa.schema(fields)


def flatten_score(score: dict[str, Any]) -> dict[str, Any]:
    """Score dict -> {dotted metric column: value}; unknown keys land in `extra_json`."""
    out: dict[str, Any] = {}
    extra: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if prefix in _METRIC_TYPES:
            out[prefix] = json.dumps(value) if _METRIC_TYPES[prefix] == J and not isinstance(value, str | None) else value
        elif isinstance(value, dict) and value:
            for k, v in value.items():
                walk(f"{prefix}.{k}", v)
        else:
            extra[prefix] = value

    for k, v in score.items():
        if k not in SCORE_IDENTITY:
            walk(k, v)
    if extra:
        out["extra_json"] = json.dumps(extra, sort_keys=True, default=str)
    return out


def results_dir(out_dir: str | os.PathLike[str]) -> Path:
    return Path(out_dir) / RESULTS_NAME


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class ResultStore:
    """Writer and reader of one campaign's dataset directory (one writer: the driver)."""

    def __init__(self, out_dir: str | os.PathLike[str], vary_paths: Sequence[str]) -> None:
        self.path = results_dir(out_dir)
        self.path.mkdir(parents=True, exist_ok=True)
        self._clean_temporaries()
        existing = self.part_files()
        # An existing dataset keeps its schema (a resume by a newer fieldbci adds no column
        # the older parts lack, which readers would drop or reject).
        self.schema = pq.read_schema(existing[0]) if existing else schema_for(vary_paths)
        wanted = {f"vary.{p}" for p in vary_paths}
        have = {n for n in self.schema.names if n.startswith("vary.")}
        if wanted != have:
            from fieldbci.campaign.spec import CampaignError

            raise CampaignError(
                f"{self.path}: holds results of a campaign varying {sorted(h[5:] for h in have) or 'nothing'}, "
                f"this one varies {sorted(vary_paths) or 'nothing'}: give another --out"
            )

    def _clean_temporaries(self) -> None:
        for p in self.path.glob(".tmp-*"):
            p.unlink(missing_ok=True)  # a write the killed driver did not finish: its run is missing

    def part_files(self) -> list[Path]:
        return sorted(self.path.glob("part-*.parquet"))

    def part_path(self, run_id: str) -> Path:
        return self.path / f"part-{run_id}.parquet"

    def conform(self, row: dict[str, Any]) -> dict[str, Any]:
        out = {n: row.get(n) for n in self.schema.names}
        lost = {k: v for k, v in row.items() if k not in out}
        if lost and "extra_json" in out:
            prev = json.loads(out["extra_json"]) if out["extra_json"] else {}
            prev.update(lost)
            out["extra_json"] = json.dumps(prev, sort_keys=True, default=str)
        return out

    def write(self, row: dict[str, Any]) -> Path:
        """Write one run's row atomically; returns the part file."""
        table = pa.Table.from_pylist([self.conform(row)], schema=self.schema)
        final = self.part_path(str(row["run_id"]))
        tmp = self.path / f".tmp-{row['run_id']}-{os.getpid()}"
        with open(tmp, "wb") as f:
            pq.write_table(table, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, final)
        _fsync_dir(self.path)
        return final

    def read(self, columns: Iterable[str] | None = None) -> pa.Table:
        return read_results(self.path.parent, columns=columns)

    def statuses(self) -> dict[str, str]:
        """run_id -> status of every written row."""
        if not self.part_files():
            return {}
        t = self.read(columns=["run_id", "status"])
        return dict(zip(t.column("run_id").to_pylist(), t.column("status").to_pylist(), strict=True))


def read_results(out_dir: str | os.PathLike[str], columns: Iterable[str] | None = None) -> pa.Table:
    """The campaign's results as one Arrow table (pandas: `.to_pandas()`, polars:
    `polars.from_arrow`, DuckDB: query it by name or read_parquet the directory)."""
    path = results_dir(out_dir)
    if not path.is_dir():
        from fieldbci.errors import FieldbciError

        raise FieldbciError(f"{out_dir}: no {RESULTS_NAME} here (not a campaign output directory)")
    parts = sorted(path.glob("part-*.parquet"))
    if not parts:
        return pa.table({})
    return pq.read_table(path, columns=list(columns) if columns is not None else None)
