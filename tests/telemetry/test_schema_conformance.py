"""Every message of a real trial's MCAP log matches the JSON Schema its channel declares.

The trial is `fieldbci fly` as a subprocess (the vehicles in their own process, MAVSDK over
UDP on ports the OS chose), so what is checked is what Foxglove would read.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from jsonschema import Draft202012Validator
from jsonschema.exceptions import best_match

from fieldbci.telemetry.mcapfile import Scan, scan_mcap

ROOT = Path(__file__).resolve().parents[2]


def _validators(scan: Scan) -> dict[int, Draft202012Validator]:
    out = {}
    for sid, rec in scan.schemas.items():
        assert rec.encoding == "jsonschema", (rec.name, rec.encoding)
        schema = json.loads(rec.data)
        Draft202012Validator.check_schema(schema)  # the schema itself is valid JSON Schema
        out[sid] = Draft202012Validator(schema)
    return out


def check_log(scan: Scan) -> tuple[dict[str, int], list[str]]:
    """(messages checked per topic, one line per message that does not match its schema)."""
    validators = _validators(scan)
    counts: dict[str, int] = {}
    errors: list[str] = []
    for cid, ch in scan.channels.items():
        assert ch.message_encoding == "json", (ch.topic, ch.message_encoding)
        v = validators[ch.schema_id]
        datas = scan.datas.get(cid, [])
        for i, raw in enumerate(datas):
            msg: Any = json.loads(raw)
            if not v.is_valid(msg):
                err = best_match(v.iter_errors(msg))
                errors.append(f"{ch.topic}[{i}] at {list(err.absolute_path) if err else '?'}: "
                              f"{err.message if err else '?'}")
        counts[ch.topic] = len(datas)
    return counts, errors


def test_every_message_of_a_real_trial_matches_its_channel_schema(tmp_path: Path) -> None:
    log = tmp_path / "tiny.mcap"
    r = subprocess.run([sys.executable, "-m", "fieldbci", "fly", "missions/tiny.yaml", "--speed", "max",
                        "--base-port", "0", "--log", str(log)], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    scan = scan_mcap(log.read_bytes())
    assert not scan.truncated and scan.footer
    counts, errors = check_log(scan)
    assert errors == [], f"{len(errors)} messages do not match their schema, first: {errors[:5]}"
    # Every channel of the trial was checked, and the busy ones carried many messages.
    assert len(counts) >= 20, counts
    for k in range(4):
        assert counts[f"/uav{k}/truth"] > 1000, counts
    assert counts["/mission"] > 5 and counts["/events"] > 5, counts
    assert sum(counts.values()) > 10_000

    # The check can fail: the same log with one truth message missing a field, another with
    # a position of two numbers, each reported once with where it is wrong.
    cid = next(c for c, ch in scan.channels.items() if ch.topic == "/uav0/truth")
    first = json.loads(scan.datas[cid][0])
    del first["pos_ned_m"]
    second = json.loads(scan.datas[cid][1])
    second["vel_ned_mps"] = [1.0, 2.0]
    scan.datas[cid][0] = json.dumps(first).encode()
    scan.datas[cid][1] = json.dumps(second).encode()
    _, planted = check_log(scan)
    assert len(planted) == 2, planted
    assert "pos_ned_m" in planted[0] and "/uav0/truth[0]" in planted[0]
    assert "/uav0/truth[1] at ['vel_ned_mps']" in planted[1]
