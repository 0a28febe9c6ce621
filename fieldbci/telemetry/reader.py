"""`read_log(path) -> FlightLogData`: a flight log as per-topic columnar numpy arrays.

Complete and truncated files both read: a truncated one (a writer killed mid-flight) gives
everything up to its last complete chunk and `truncated=True` with the reason.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fieldbci.errors import FieldbciError
from fieldbci.mission.loader import Mission, MissionError, parse_mission
from fieldbci.telemetry.mcapfile import McapFormatError, Scan, scan_mcap
from fieldbci.telemetry.schemas import END_METADATA_NAME, METADATA_NAME, vehicle_topic

_FIELD_RE: dict[str, re.Pattern[bytes]] = {}


def _field_re(key: str) -> re.Pattern[bytes]:
    # The value of a top-level field: a flat list, or a scalar up to the next , } or ].
    if key not in _FIELD_RE:
        _FIELD_RE[key] = re.compile(rb'"' + re.escape(key.encode()) + rb'"\s*:\s*(\[[^\[\]{}]*\]|[^,{}\[\]]*)')
    return _FIELD_RE[key]


class FlightLogError(FieldbciError):
    """A flight log that cannot be read or scored; the message names the file."""


@dataclass
class TopicData:
    """Messages of one topic: `t_ns` (n,) int64 log times, `messages` decoded JSON objects,
    `column(key)` a numpy array of one field across messages (cached)."""

    topic: str
    schema_name: str
    t_ns: NDArray[np.int64]
    _raw: list[bytes] = field(repr=False)
    _messages: list[dict[str, Any]] | None = field(default=None, repr=False)
    _columns: dict[str, NDArray[Any]] = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return len(self.t_ns)

    def _extract(self, key: str) -> NDArray[np.bytes_] | None:
        """Raw JSON text of field `key` of every message, found by one regex pass over all
        messages (decoding the JSON of a 10-minute log takes seconds; this, a fraction).
        None when the field is not found exactly once per message (nested objects with the
        same key, a missing field): callers then decode the JSON."""
        if self._messages is not None or not self._raw:
            return None
        found = _field_re(key).findall(b"\x1e".join(self._raw))
        if len(found) != len(self._raw):
            return None
        return np.array([v.strip() for v in found]) if found and found[0][-1:].isspace() else np.array(found)

    def _fast_vectors(self, key: str, width: int, fill: float) -> NDArray[np.float64] | None:
        vals = self._extract(key)
        if vals is None:
            return None
        null = vals == b"null"
        good = vals[~null]
        out = np.full((len(vals), width), fill)
        if len(good):
            if not all(v[:1] == b"[" for v in (good[0], good[-1])):
                return None
            flat = b",".join(good.tolist()).replace(b"[", b"").replace(b"]", b"")
            try:
                nums = np.array(flat.split(b","), dtype=np.bytes_)
                if nums.size != len(good) * width or (nums == b"null").any():
                    return None
                out[~null] = nums.astype(np.float64).reshape(len(good), width)
            except ValueError:
                return None
        return out

    def scalars(self, key: str, fill: float = np.nan) -> NDArray[np.float64]:
        """(n,) float array of a numeric or boolean field; null or missing become `fill`."""
        vals = self._extract(key)
        if vals is not None:
            null = vals == b"null"
            out = np.full(len(vals), fill)
            good = vals[~null]
            if len(good) and good[0] in (b"true", b"false"):
                out[~null] = good == b"true"
                return out
            try:
                out[~null] = good.astype(np.float64)
                return out
            except ValueError:
                pass
        raw = [m.get(key) for m in self.messages]
        return np.array([fill if v is None or isinstance(v, str | list | dict) else float(v) for v in raw], dtype=np.float64)

    @property
    def messages(self) -> list[dict[str, Any]]:
        if self._messages is None:
            # One parse of a JSON array is several times faster than a loads per message.
            self._messages = json.loads(b"[" + b",".join(self._raw) + b"]") if self._raw else []
        return self._messages

    def column(self, key: str, dtype: Any = None) -> NDArray[Any]:
        """Field `key` of every message: (n,) or (n, m) for fixed-length lists; object
        dtype where values are missing, null or ragged. `dtype` forces a conversion."""
        cache_key = f"{key}:{dtype}"
        if cache_key not in self._columns:
            vals = [m.get(key) for m in self.messages]
            try:
                arr = np.array(vals, dtype=dtype)
            except (ValueError, TypeError):
                arr = np.empty(len(vals), dtype=object)
                arr[:] = vals
            self._columns[cache_key] = arr
        return self._columns[cache_key]

    def vectors(self, key: str, width: int = 3, fill: float = np.nan) -> NDArray[np.float64]:
        """(n, width) float array of a list field; null or missing entries become `fill`."""
        fast = self._fast_vectors(key, width, fill)
        if fast is not None:
            return fast
        vals = [m.get(key) for m in self.messages]
        try:
            arr = np.array(vals, dtype=np.float64)
            if arr.shape == (len(vals), width):
                return arr
        except (ValueError, TypeError):
            pass
        out = np.full((len(vals), width), fill)
        for i, v in enumerate(vals):
            if isinstance(v, list) and len(v) == width:
                out[i] = [fill if x is None else x for x in v]
        return out


@dataclass
class FlightLogData:
    """One flight log read back. `info` is the trial metadata (the `fieldbci` record)."""

    path: Path
    metadata: dict[str, dict[str, str]]
    topics: dict[str, TopicData]
    mission: Mission | None
    truncated: bool
    truncation_reason: str
    library: str
    chunks: int
    file_size: int
    bytes_read: int

    @property
    def info(self) -> dict[str, str]:
        return self.metadata.get(METADATA_NAME, {})

    @property
    def closed_cleanly(self) -> bool:
        return END_METADATA_NAME in self.metadata and not self.truncated

    @property
    def n_vehicles(self) -> int:
        if self.mission is not None:
            return self.mission.n_vehicles
        return int(self.info.get("n_vehicles", "0") or 0)

    @property
    def message_count(self) -> int:
        return sum(len(t) for t in self.topics.values())

    def time_span_ns(self) -> tuple[int, int]:
        starts = [int(t.t_ns.min()) for t in self.topics.values() if len(t)]
        ends = [int(t.t_ns.max()) for t in self.topics.values() if len(t)]
        return (min(starts), max(ends)) if starts else (0, 0)

    def topic(self, name: str) -> TopicData:
        """A topic's data; an empty TopicData where the log has no such channel."""
        if name in self.topics:
            return self.topics[name]
        return TopicData(name, "", np.zeros(0, dtype=np.int64), [])

    def vehicle(self, k: int, name: str) -> TopicData:
        return self.topic(vehicle_topic(k, name))


def _read_bytes(path: Path) -> bytes:
    if not path.exists():
        raise FlightLogError(f"{path}: no such file")
    if path.is_dir():
        raise FlightLogError(f"{path}: is a directory, not a flight log (give the .mcap file)")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FlightLogError(f"{path}: cannot read: {exc.strerror}") from None
    if not data:
        raise FlightLogError(f"{path}: empty file (0 bytes), not a flight log")
    return data


def _mission(path: Path, meta: dict[str, str]) -> Mission:
    text = meta.get("mission_yaml")
    if not text:
        raise FlightLogError(
            f"{path}: no mission in the log's metadata (record {METADATA_NAME!r}, key "
            "'mission_yaml'); scores need the mission as flown"
        )
    try:
        return parse_mission(text, source=f"{path}:metadata/mission_yaml")
    except MissionError as exc:
        raise FlightLogError(f"{path}: the mission in the log's metadata is invalid", details=exc.details or [str(exc)]) from None


def read_log(path: str | os.PathLike[str], *, require_mission: bool = True) -> FlightLogData:
    """Read a flight log (complete or truncated). Raises FlightLogError for a missing file,
    a directory, an empty or non-MCAP file, a file cut before its first chunk, and (with
    `require_mission`) a log whose metadata lacks a valid mission."""
    p = Path(path)
    data = _read_bytes(p)
    try:
        scan: Scan = scan_mcap(data)
    except McapFormatError as exc:
        raise FlightLogError(f"{p}: {exc}; is this a flight log?") from None
    topics: dict[str, TopicData] = {}
    for cid, ch in scan.channels.items():
        schema = scan.schemas.get(ch.schema_id)
        times = np.asarray(scan.log_times.get(cid, []), dtype=np.int64)
        topics[ch.topic] = TopicData(ch.topic, schema.name if schema else "", times, scan.datas.get(cid, []))
    meta = scan.metadata.get(METADATA_NAME, {})
    if require_mission and not meta:
        raise FlightLogError(
            f"{p}: no '{METADATA_NAME}' metadata record: not written by fieldbci, or cut off before it"
        )
    mission = _mission(p, meta) if require_mission or meta.get("mission_yaml") else None
    return FlightLogData(
        path=p,
        metadata=scan.metadata,
        topics=topics,
        mission=mission,
        truncated=scan.truncated,
        truncation_reason=scan.truncation_reason,
        library=scan.library,
        chunks=scan.chunks,
        file_size=scan.file_size,
        bytes_read=scan.bytes_read,
    )
