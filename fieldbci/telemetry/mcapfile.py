"""A small, fast MCAP record scanner for the project's own reader, tolerant of truncation.

It walks the data section record by record (MCAP spec: opcode u8, length u64, body),
decompresses each chunk, checks its CRC and collects schemas, channels, metadata and
messages. A file cut short (a SIGKILLed writer) ends in a partial record, or a chunk whose
CRC or compression fails: everything before it is returned and `truncated` says why the scan
stopped. The `mcap` package's own reader is the independent check in the tests.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np
import zstandard
from numpy.typing import NDArray

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_METADATA, OP_DATA_END = 0x07, 0x0C, 0x0F

_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_CHUNK = struct.Struct("<QQQI")


class McapFormatError(Exception):
    """The bytes are not an MCAP file at all (as opposed to a truncated one)."""


@dataclass
class SchemaRec:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class ChannelRec:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class Scan:
    """What a scan found. Messages are grouped per channel id, in file order."""

    library: str = ""
    profile: str = ""
    schemas: dict[int, SchemaRec] = field(default_factory=dict)
    channels: dict[int, ChannelRec] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    log_times: dict[int, list[int]] = field(default_factory=lambda: defaultdict(list))
    datas: dict[int, list[bytes]] = field(default_factory=lambda: defaultdict(list))
    chunks: int = 0
    data_end: bool = False
    footer: bool = False
    truncated: bool = False
    truncation_reason: str = ""
    bytes_read: int = 0
    file_size: int = 0


def _str(buf: bytes, p: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, p)
    return buf[p + 4 : p + 4 + n].decode(), p + 4 + n


def _map(buf: bytes, p: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, p)
    end = p + 4 + n
    p += 4
    out: dict[str, str] = {}
    while p < end:
        k, p = _str(buf, p)
        v, p = _str(buf, p)
        out[k] = v
    return out, end


def _inner(scan: Scan, buf: bytes, start: int, end: int) -> None:
    """Records of the data section or of a decompressed chunk, buf[start:end]."""
    rec, msg = _REC.unpack_from, _MSG.unpack_from
    times, datas = scan.log_times, scan.datas
    p = start
    while p < end:
        op, ln = rec(buf, p)
        body = p + 9
        p = body + ln
        if op == OP_MESSAGE:
            cid, _seq, log_time, _pub = msg(buf, body)
            times[cid].append(log_time)
            datas[cid].append(buf[body + 22 : p])
        elif op == OP_SCHEMA:
            (sid,) = _U16.unpack_from(buf, body)
            name, q = _str(buf, body + 2)
            enc, q = _str(buf, q)
            (n,) = _U32.unpack_from(buf, q)
            scan.schemas[sid] = SchemaRec(sid, name, enc, buf[q + 4 : q + 4 + n])
        elif op == OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", buf, body)
            topic, q = _str(buf, body + 4)
            enc, q = _str(buf, q)
            meta, q = _map(buf, q)
            scan.channels[cid] = ChannelRec(cid, sid, topic, enc, meta)


def scan_mcap(data: bytes) -> Scan:
    """Scan a whole MCAP file held in memory. Raises McapFormatError if it is not MCAP."""
    scan = Scan(file_size=len(data))
    if len(data) < len(MAGIC) or data[: len(MAGIC)] != MAGIC:
        raise McapFormatError("not an MCAP file (bad magic)")
    dctx = zstandard.ZstdDecompressor()
    p = len(MAGIC)
    n = len(data)
    while True:
        if p + 9 > n:
            scan.truncated = True
            scan.truncation_reason = f"file ends at byte {n} without a footer"
            break
        op, ln = _REC.unpack_from(data, p)
        body, end = p + 9, p + 9 + ln
        if end > n:
            scan.truncated = True
            scan.truncation_reason = f"record at byte {p} (opcode {op:#04x}) cut off by end of file"
            break
        if op == OP_HEADER:
            scan.profile, q = _str(data, body)
            scan.library, _ = _str(data, q)
        elif op == OP_CHUNK:
            index, _ = _message_indexes(data, end)
            ok, reason = _chunk(scan, dctx, data, body, end, index)
            if not ok:
                scan.truncated = True
                scan.truncation_reason = f"chunk at byte {p}: {reason}"
                break
        elif op == OP_METADATA:
            name, q = _str(data, body)
            scan.metadata[name], _ = _map(data, q)
        elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
            _inner(scan, data, p, end)
        elif op == OP_DATA_END:
            scan.data_end = True
            scan.bytes_read = end
            # The summary section repeats what we already have; only the footer matters.
            scan.footer = n >= 8 + 29 and data[n - 8 :] == MAGIC and data[n - 37] == OP_FOOTER
            if not scan.footer:
                scan.truncated = True
                scan.truncation_reason = "data section complete but the summary/footer is missing"
            return scan
        elif op == OP_FOOTER:
            scan.footer = True
            break
        p = end
        scan.bytes_read = p
    return scan


def _message_indexes(data: bytes, p: int) -> tuple[list[tuple[int, NDArray[np.uint64]]] | None, int]:
    """The MessageIndex records right after a chunk: [(channel_id, (n, 2) log_time, offset)].

    None unless the group is complete, i.e. followed by another whole record (the writer
    puts all of a chunk's indexes right after it; a cut file may hold only some)."""
    out: list[tuple[int, NDArray[np.uint64]]] = []
    n = len(data)
    while p + 9 <= n:
        op, ln = _REC.unpack_from(data, p)
        if p + 9 + ln > n:
            return None, p
        if op != OP_MESSAGE_INDEX:
            return (out or None), p
        cid, arr_len = struct.unpack_from("<HI", data, p + 9)
        arr = np.frombuffer(data, dtype="<u8", count=arr_len // 8, offset=p + 15).reshape(-1, 2)
        out.append((cid, arr))
        p += 9 + ln
    return None, p


def _indexed(scan: Scan, inner: bytes, index: list[tuple[int, NDArray[np.uint64]]]) -> bool:
    """Messages of a chunk through its message indexes: no Python work per record header.
    Records the indexes do not cover (schemas, channels) are parsed from the gaps.
    False (nothing added) when an index entry does not point at a message of its channel."""
    index = [(cid, arr) for cid, arr in index if len(arr)]
    if not index:
        return False
    offs = np.concatenate([arr[:, 1] for _, arr in index]).astype(np.int64)
    times = np.concatenate([arr[:, 0] for _, arr in index])
    cids = np.concatenate([np.full(len(arr), cid, dtype=np.uint16) for cid, arr in index])
    if offs.max() + 31 > len(inner):
        return False
    u8 = np.frombuffer(inner, dtype=np.uint8)
    hdr = u8[offs[:, None] + np.arange(31)]  # opcode, length, channel, sequence, log time, publish time
    lens = hdr[:, 1:9].copy().view("<u8")[:, 0].astype(np.int64)
    if (hdr[:, 0] != OP_MESSAGE).any() or (hdr[:, 9:11].copy().view("<u2")[:, 0] != cids).any():
        return False
    if (hdr[:, 15:23].copy().view("<u8")[:, 0] != times).any():
        return False
    ends = offs + 9 + lens
    if ends.max() > len(inner):
        return False
    # Bytes no index covers hold the chunk's other records (schemas and channels).
    by_off = np.argsort(offs, kind="stable")
    so, se = offs[by_off], np.maximum.accumulate(ends[by_off])
    gap_starts = np.concatenate([[0], se])
    gap_ends = np.concatenate([so, [len(inner)]])
    for g0, g1 in zip(gap_starts.tolist(), gap_ends.tolist(), strict=True):
        if g1 > g0:
            _inner(scan, inner, g0, g1)
    # Channel by channel, in file order (as the record walk gives them).
    order = np.lexsort((offs, cids))
    starts_l, ends_l = (offs[order] + 31).tolist(), ends[order].tolist()
    datas = [inner[x:y] for x, y in zip(starts_l, ends_l, strict=True)]
    times_l = times[order].tolist()
    cid_sorted = cids[order]
    bounds = np.flatnonzero(np.diff(cid_sorted)) + 1
    edges = [0, *bounds.tolist(), len(order)]
    for i0, i1 in zip(edges[:-1], edges[1:], strict=True):
        cid = int(cid_sorted[i0])
        scan.log_times[cid].extend(times_l[i0:i1])
        scan.datas[cid].extend(datas[i0:i1])
    return True


def _chunk(scan: Scan, dctx: zstandard.ZstdDecompressor, data: bytes, body: int, end: int,
           index: list[tuple[int, NDArray[np.uint64]]] | None = None) -> tuple[bool, str]:
    _t0, _t1, size, crc = _CHUNK.unpack_from(data, body)
    compression, q = _str(data, body + _CHUNK.size)
    (rec_len,) = _U64.unpack_from(data, q)
    raw = data[q + 8 : q + 8 + rec_len]
    if q + 8 + rec_len > end:
        return False, "records overrun the chunk"
    try:
        if compression == "zstd":
            inner = dctx.decompress(raw, max_output_size=size)
        elif compression == "":
            inner = raw
        else:
            return False, f"unsupported compression {compression!r}"
    except zstandard.ZstdError as exc:
        return False, f"cannot decompress: {exc}"
    if len(inner) != size:
        return False, f"decompressed to {len(inner)} bytes, expected {size}"
    if crc != 0 and zlib.crc32(inner) != crc:
        return False, "CRC mismatch"
    try:
        if index is None or not _indexed(scan, inner, index):
            _inner(scan, inner, 0, len(inner))
    except (struct.error, UnicodeDecodeError) as exc:
        return False, f"malformed records: {exc}"
    scan.chunks += 1
    return True, ""
