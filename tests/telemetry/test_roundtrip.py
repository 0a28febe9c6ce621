"""Write a synthetic trial, read it back: identical messages and metadata, and the file
passes the `mcap` package's readers (CRC validation) and a check of summary and indexes."""

from __future__ import annotations

import io
import json
import math
import struct
import zlib
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import zstandard
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Footer, Statistics
from mcap.stream_reader import StreamReader

from fieldbci import __version__
from fieldbci.mission import load_mission
from fieldbci.telemetry import FlightLog, read_log

S = 1_000_000_000
REPO = Path(__file__).resolve().parents[2]


def _trial(path: Path, chunk_size: int = 16 * 1024) -> tuple[dict[str, list[tuple[int, dict[str, Any]]]], Any]:
    """A 6 s synthetic trial at the default rates; returns what each topic must hold."""
    mission = load_mission(REPO / "missions" / "tiny.yaml")
    rng = np.random.default_rng(5)
    n = mission.n_vehicles
    expect: dict[str, list[tuple[int, dict[str, Any]]]] = {}

    def put(topic: str, t: int, msg: dict[str, Any]) -> None:
        expect.setdefault(topic, []).append((t, msg))

    with FlightLog.create(path, mission=mission, seed=42, speed=2.5, source="sim", policy_algo="bci",
                          policy_sha256="f" * 64, chunk_size=chunk_size, metadata={"runner": "roundtrip"}) as log:
        log.mission(0, "takeoff", detail="all")
        put("/mission", 0, {"phase": "takeoff", "hover_index": None, "detail": "all"})
        for i in range(300):  # 50 Hz for 6 s
            t = i * S // 50
            st = SimpleNamespace(
                pos_ned_m=rng.normal(size=(n, 3)), vel_ned_mps=rng.normal(size=(n, 3)),
                rpy_rad=rng.normal(size=(n, 3)), rates_frd_radps=rng.normal(size=(n, 3)),
                motor_cmd=rng.uniform(size=(n, 4)), propulsion_power_w=rng.uniform(100, 200, n),
                on_ground=rng.uniform(size=n) < 0.5, geodetic=rng.normal(size=(n, 3)) + [47.0, 8.0, 500.0],
            )
            for k in range(n):
                log.truth(t, k, st)
                put(f"/uav{k}/truth", t, {
                    "pos_ned_m": st.pos_ned_m[k].tolist(), "vel_ned_mps": st.vel_ned_mps[k].tolist(),
                    "rpy_rad": st.rpy_rad[k].tolist(), "rates_frd_radps": st.rates_frd_radps[k].tolist(),
                    "motor_cmd": st.motor_cmd[k].tolist(), "propulsion_power_w": float(st.propulsion_power_w[k]),
                    "on_ground": bool(st.on_ground[k]), "lat_deg": float(st.geodetic[k, 0]),
                    "lon_deg": float(st.geodetic[k, 1]), "alt_m": float(st.geodetic[k, 2]),
                })
            if i % 5 == 0:
                for k in range(n):
                    v = rng.normal(size=3)
                    log.setpoint(t, k, v, yaw_rad=0.25 * k)
                    put(f"/uav{k}/setpoint", t, {"mode": "velocity", "vel_ned_mps": v.tolist(), "yaw_rad": 0.25 * k, "pos_ned_m": None})
                    log.policy(t, k, v, obs_age_s=0.1 * k, belief_norm=float(k), compute_cycles=4.096e6)
                    put(f"/uav{k}/policy", t, {"action_ned_mps": v.tolist(), "obs_age_s": 0.1 * k, "belief_norm": float(k),
                                               "compute_cycles": 4.096e6, "obs": None})
                    fields = {"armed": True, "flight_mode": "OFFBOARD", "battery_v": 15.2 - i * 1e-3, "pos": [1.0, 2.0, 3.0]}
                    log.telemetry(t, k, fields)
                    put(f"/uav{k}/telemetry", t, fields)
            if i % 10 == 0:
                for r in range(1, n):
                    ok = bool(rng.uniform() < 0.7)
                    log.radio(t, 0, r, distance_m=3.0, sinr_db=12.5, delivered=ok, delay_s=6e-4 if ok else math.inf,
                              bits=2048, energy_j=5e-5, drop=None if ok else "burst", burst_bad=not ok,
                              extra_delay_s=1e-4)
                    put("/radio", t, {"sender": 0, "receiver": r, "distance_m": 3.0, "sinr_db": 12.5, "delivered": ok,
                                      "delay_s": 6e-4 if ok else None, "bits": 2048, "energy_j": 5e-5,
                                      "drop": None if ok else "burst", "burst_bad": not ok,
                                      "extra_delay_s": 1e-4 if ok else None})
        log.event(3 * S, None, "failsafe", "test event", severity="warning")
        put("/events", 3 * S, {"vehicle": None, "kind": "failsafe", "message": "test event", "severity": "warning"})
        log.mission(5 * S, "hover_start", hover_index=1)
        put("/mission", 5 * S, {"phase": "hover_start", "hover_index": 1, "detail": ""})
    return expect, mission


@pytest.fixture(scope="module")
def trial(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, list[tuple[int, dict[str, Any]]]], Any]:
    path = tmp_path_factory.mktemp("rt") / "trial.mcap"
    expect, mission = _trial(path)
    return path, expect, mission


def test_roundtrip_identical_messages_and_metadata(trial: Any) -> None:
    path, expect, mission = trial
    data = read_log(path)
    assert not data.truncated and data.closed_cleanly
    for topic, msgs in expect.items():
        got = data.topic(topic)
        assert [int(t) for t in got.t_ns] == [t for t, _ in msgs], topic
        assert got.messages == [m for _, m in msgs], topic
    info = data.info
    assert info["mission_yaml"] == mission.yaml_text
    assert info["seed"] == "42" and float(info["speed"]) == 2.5 and info["source"] == "sim"
    assert info["policy_algo"] == "bci" and info["policy_sha256"] == "f" * 64
    assert info["package_version"] == __version__ and info["n_vehicles"] == "4"
    assert info["runner"] == "roundtrip"
    assert data.mission is not None and data.mission.sha256 == mission.sha256
    # Derived Foxglove topics: location at 5 Hz per vehicle from truth, the scene at 2 Hz.
    loc = data.topic("/uav2/location")
    assert loc.schema_name == "foxglove.LocationFix" and len(loc) == 30
    assert loc.messages[0]["latitude"] == expect["/uav2/truth"][0][1]["lat_deg"]
    scene = data.topic("/formation")
    assert scene.schema_name == "foxglove.SceneUpdate"
    assert 12 <= len(scene) <= 13
    ents = scene.messages[0]["entities"]
    # One entity per vehicle and per follower's slot (4 vehicles: the master and 3 followers).
    assert {e["id"] for e in ents} == {"planned_path", *(f"uav{k}" for k in range(4)), *(f"slot{k}" for k in range(1, 4))}
    assert all(e["frame_id"] == "home_enu" for e in ents)
    v0 = expect["/uav0/truth"][0][1]["pos_ned_m"]
    assert ents[1]["spheres"][0]["pose"]["position"] == {"x": v0[1], "y": v0[0], "z": -v0[2]}  # NED -> ENU


def test_mcap_package_reads_with_crc_validation(trial: Any) -> None:
    path, expect, _ = trial
    total = sum(len(v) for v in expect.values())
    raw = path.read_bytes()
    # Sequential reader with chunk and data-section CRC validation.
    records = list(StreamReader(io.BytesIO(raw), validate_crcs=True).records)
    assert isinstance(records[-1], Footer)
    # Indexed reader (uses the chunk indexes of the summary), CRCs validated per chunk.
    by_topic: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    reader = SeekingReader(io.BytesIO(raw), validate_crcs=True)
    for schema, channel, message in reader.iter_messages(log_time_order=False):
        assert schema is not None and schema.encoding == "jsonschema" and channel.message_encoding == "json"
        assert message.log_time == message.publish_time
        by_topic.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    for topic, msgs in expect.items():
        assert by_topic[topic] == msgs, topic
    assert sum(len(v) for k, v in by_topic.items() if k in expect) == total
    meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert meta["fieldbci"]["seed"] == "42"
    nonseek = sum(1 for _ in NonSeekingReader(io.BytesIO(raw), validate_crcs=True).iter_messages())
    assert nonseek == sum(len(v) for v in by_topic.values())


def test_summary_and_indexes(trial: Any) -> None:
    path, _, _ = trial
    raw = path.read_bytes()
    data = read_log(path)
    summary = SeekingReader(io.BytesIO(raw)).get_summary()
    assert summary is not None
    stats: Statistics | None = summary.statistics
    assert stats is not None
    assert stats.message_count == data.message_count
    assert stats.chunk_count == data.chunks == len(summary.chunk_indexes) > 10  # ~16 KiB chunks
    # Five topics per vehicle, then the trial's: radio, mission, events, formation, slot_error, link, log.
    assert stats.channel_count == len(summary.channels) == 4 * 5 + 7
    topics = {c.topic: c for c in summary.channels.values()}
    for name, t in data.topics.items():
        assert stats.channel_message_counts.get(topics[name].id, 0) == len(t), name
    t0, t1 = data.time_span_ns()
    assert (stats.message_start_time, stats.message_end_time) == (t0, t1)
    assert {s.name for s in summary.schemas.values()} >= {"fieldbci.Truth", "foxglove.LocationFix", "foxglove.SceneUpdate"}
    # Every chunk index points at a chunk record; every message index entry at a message of
    # that channel with that log time, inside the decompressed chunk.
    n_indexed = 0
    for ci in summary.chunk_indexes:
        op, length = struct.unpack_from("<BQ", raw, ci.chunk_start_offset)
        assert op == 0x06 and 9 + length == ci.chunk_length
        body = ci.chunk_start_offset + 9
        t_start, t_end, usize, crc = struct.unpack_from("<QQQI", raw, body)
        assert (t_start, t_end) == (ci.message_start_time, ci.message_end_time)
        (clen,) = struct.unpack_from("<I", raw, body + 28)
        q = body + 32 + clen
        (rlen,) = struct.unpack_from("<Q", raw, q)
        inner = zstandard.ZstdDecompressor().decompress(raw[q + 8 : q + 8 + rlen], max_output_size=usize)
        assert zlib.crc32(inner) == crc and usize == ci.uncompressed_size
        for cid, off in ci.message_index_offsets.items():
            op, _ = struct.unpack_from("<BQ", raw, off)
            assert op == 0x07
            ch, arr_len = struct.unpack_from("<HI", raw, off + 9)
            assert ch == cid
            for j in range(arr_len // 16):
                log_time, moff = struct.unpack_from("<QQ", raw, off + 15 + 16 * j)
                mop, _, mch, _, mtime = struct.unpack_from("<BQHIQ", inner, moff)
                assert (mop, mch, mtime) == (0x05, cid, log_time)
                n_indexed += 1
    assert n_indexed == data.message_count
    names = [mi.name for mi in summary.metadata_indexes]
    assert names == ["fieldbci", "fieldbci.end"]
    for mi in summary.metadata_indexes:
        assert struct.unpack_from("<B", raw, mi.offset)[0] == 0x0C


def test_non_finite_values_become_null(tmp_path: Path) -> None:
    mission = load_mission(REPO / "missions" / "tiny.yaml")
    with FlightLog.create(tmp_path / "nan.mcap", mission=mission, seed=None) as log:
        log.telemetry(0, 1, {"x": math.nan, "v": [1.0, math.inf]})
        log.policy(0, 1, [0.0, 0.0, 0.0], obs_age_s=math.inf, belief_norm=None, compute_cycles=1.0)
    data = read_log(tmp_path / "nan.mcap")
    assert data.topic("/uav1/telemetry").messages == [{"x": None, "v": [1.0, None]}]
    assert data.topic("/uav1/policy").messages[0]["obs_age_s"] is None
    assert data.info["seed"] == ""


def test_writer_checks_and_late_messages(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    mission = load_mission(REPO / "missions" / "tiny.yaml")
    log = FlightLog.create(tmp_path / "late.mcap", mission=mission, seed=1)
    with pytest.raises(ValueError, match="vehicle index 4"):
        log.setpoint(0, 4, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="unknown mission phase"):
        log.mission(0, "cruise")
    log.event(0, 1, "arm", "armed")
    log.close()
    log.close()  # idempotent
    log.event(1, 1, "late", "after close")  # a task still running at shutdown: dropped, warned
    assert "closed" in caplog.text
    data = read_log(tmp_path / "late.mcap")
    assert data.topic("/events").messages == [{"vehicle": 1, "kind": "arm", "message": "armed", "severity": "info"}]
    assert log.messages_written == data.message_count == int(data.metadata["fieldbci.end"]["messages"])
