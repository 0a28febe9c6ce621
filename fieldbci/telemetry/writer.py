"""`FlightLog`: one MCAP file per trial, written off the hot path by a writer thread.

The caller (the 400 Hz world, the 20 Hz controllers) only snapshots its numbers and puts a
tuple on a queue (about a microsecond); a writer thread turns them into JSON messages, feeds
the `mcap` writer (zstd chunks of about 1 MiB, message indexes, CRCs, summary at close) and
closes a chunk at least every `flush_sim_s` of sim time or `flush_wall_s` of wall time, so a
process killed with SIGKILL loses only the chunk in progress (a few seconds of sim time).

log_time = publish_time = sim time in ns on every message.
"""

from __future__ import annotations

import atexit
import datetime as dt
import logging
import os
import queue
import threading
import time
import weakref
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, IndexType, Writer

from fieldbci import __version__
from fieldbci.core.frames import ned_to_geodetic
from fieldbci.core.units import period_ns, s_to_ns
from fieldbci.errors import FieldbciError
from fieldbci.mission.loader import Mission
from fieldbci.telemetry import foxglove
from fieldbci.telemetry.encoding import encode as _encode
from fieldbci.telemetry.encoding import num as _num
from fieldbci.telemetry.encoding import vec as _vec
from fieldbci.telemetry.schemas import (
    END_METADATA_NAME,
    FORMAT_VERSION,
    METADATA_NAME,
    MISSION_PHASES,
    SEVERITIES,
    TRIAL_TOPICS,
    VEHICLE_TOPICS,
    schema_bytes,
    vehicle_topic,
)
from fieldbci.telemetry.status import TrialStatus

log = logging.getLogger(__name__)

SOURCES = ("sim", "eval", "fly", "sitl", "test", "bench", "campaign")
_TRUTH_FIELDS = (
    "pos_ned_m", "vel_ned_mps", "rpy_rad", "rates_frd_radps", "motor_cmd",
    "propulsion_power_w", "on_ground",
)
_STOP = object()
_OPEN_LOGS: weakref.WeakSet[FlightLog] = weakref.WeakSet()


def _close_open_logs() -> None:
    for flight_log in list(_OPEN_LOGS):
        flight_log.close()


atexit.register(_close_open_logs)


class FlightLog:
    """The MCAP flight log of one trial. Create with `FlightLog.create(...)`; a context manager.

    Thread-safe for producers (the queue is); all MCAP work happens on the writer thread.
    """

    def __init__(
        self,
        path: Path,
        stream: IO[bytes],
        mission: Mission,
        meta: dict[str, str],
        *,
        chunk_size: int,
        flush_sim_s: float,
        flush_wall_s: float,
        location_hz: float,
        scene_hz: float,
    ) -> None:
        self.path = path
        self.flown_mission = mission  # `mission` is the phase-logging method
        self.n_vehicles = mission.n_vehicles
        self.metadata = dict(meta)
        self._stream = stream
        self._writer = Writer(
            stream,
            chunk_size=chunk_size,
            compression=CompressionType.ZSTD,
            index_types=IndexType.ALL,
            repeat_channels=True,
            repeat_schemas=True,
            use_statistics=True,
            use_summary_offsets=True,
            enable_crcs=True,
        )
        self._writer.start(profile="", library=f"fieldbci/{__version__}")
        # Metadata goes first, outside any chunk: a truncated file still carries the mission.
        self._writer.add_metadata(METADATA_NAME, meta)
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        schema_ids: dict[str, int] = {}
        for name, (sname, schema) in {**VEHICLE_TOPICS, **TRIAL_TOPICS}.items():
            schema_ids[name] = self._writer.register_schema(
                sname, SchemaEncoding.JSONSchema, schema_bytes(schema)
            )
        for k in range(self.n_vehicles):
            for name in VEHICLE_TOPICS:
                self._register(vehicle_topic(k, name), schema_ids[name], {"vehicle": str(k)})
        for topic in TRIAL_TOPICS:
            self._register(topic, schema_ids[topic], {})
        self._truth_ch = [self._channels[vehicle_topic(k, "truth")] for k in range(self.n_vehicles)]
        self._loc_ch = [self._channels[vehicle_topic(k, "location")] for k in range(self.n_vehicles)]
        self._topic_ch = {
            name: [self._channels[vehicle_topic(k, name)] for k in range(self.n_vehicles)]
            for name in ("telemetry", "setpoint", "policy")
        }
        self._radio_ch = self._channels["/radio"]
        self._mission_ch = self._channels["/mission"]
        self._event_ch = self._channels["/events"]
        self._scene_ch = self._channels["/formation"]
        self._status = TrialStatus(mission, self._channels)  # /slot_error, /link, /log
        self._tee: Any | None = None  # a live stream (fieldbci.telemetry.live), once attached

        self._flush_sim_ns = s_to_ns(flush_sim_s)
        self._flush_wall_s = flush_wall_s
        self._loc_period_ns = period_ns(location_hz) if location_hz > 0 else 0
        self._scene_period_ns = period_ns(scene_hz) if scene_hz > 0 else 0
        self._next_loc_ns = [0] * self.n_vehicles
        self._next_scene_ns = 0
        self._scene = foxglove.FormationScene(mission)
        self._latest_pos: dict[int, list[float]] = {}
        self._latest_yaw: dict[int, float] = {}
        self._tick_ns: int | None = None
        self._rows_of: tuple[Any, ...] | None = None
        self._rows: list[Any] = []
        self._rows_multi = True

        self._snap_key: tuple[int, int] | None = None
        self._snap: tuple[Any, ...] = ()
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._closed = False
        self._warned_closed = False
        self._lock = threading.Lock()
        self.messages_written = 0
        self.writer_cpu_s = 0.0  # CPU time of the writer thread, set when it ends
        self._thread = threading.Thread(target=self._run, name=f"flightlog:{path.name}", daemon=True)
        self._thread.start()
        _OPEN_LOGS.add(self)

    # ---- construction -------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        path: str | os.PathLike[str],
        *,
        mission: Mission,
        seed: int | None,
        speed: float = 1.0,
        source: str = "sim",
        policy_algo: str = "expert",
        policy_sha256: str = "",
        metadata: Mapping[str, str] | None = None,
        chunk_size: int = 1 << 20,
        flush_sim_s: float = 2.0,
        flush_wall_s: float = 1.0,
        location_hz: float = 5.0,
        scene_hz: float = 2.0,
    ) -> FlightLog:
        """Open `path` (parents created) and write the header and the trial's metadata.

        `seed`: the trial's RNG seed; `speed`: sim-time / wall-time factor asked for
        (0 = as fast as possible); `source`: sim | eval | fly | sitl | test | bench;
        `policy_algo`, `policy_sha256`: the followers' policy and its checkpoint hash
        ("" for a policy without a checkpoint, such as the expert); `metadata`: extra
        string pairs stored beside the standard keys.
        """
        p = Path(path)
        if p.is_dir():
            raise FieldbciError(f"{p}: is a directory; give a file name for the flight log")
        if source not in SOURCES:
            raise FieldbciError(f"flight log source must be one of {', '.join(SOURCES)}, got {source!r}")
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            stream = open(p, "wb")  # noqa: SIM115 - owned by the log, closed in close()
        except OSError as exc:
            raise FieldbciError(f"{p}: cannot create flight log: {exc.strerror}") from None
        meta = {
            "format_version": FORMAT_VERSION,
            "package_version": __version__,
            "source": source,
            "mission_name": mission.name,
            "mission_source": mission.source,
            "mission_sha256": mission.sha256,
            "mission_yaml": mission.yaml_text,
            "n_vehicles": str(mission.n_vehicles),
            "n_followers": str(mission.n_followers),
            "seed": "" if seed is None else str(int(seed)),
            "speed": repr(float(speed)),
            "policy_algo": policy_algo,
            "policy_sha256": policy_sha256,
            "created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            "time_base": "sim time, ns since the start of the trial",
        }
        for key, value in (metadata or {}).items():
            meta.setdefault(str(key), str(value))
        return cls(
            p, stream, mission, meta, chunk_size=chunk_size, flush_sim_s=flush_sim_s,
            flush_wall_s=flush_wall_s, location_hz=location_hz, scene_hz=scene_hz,
        )

    def _register(self, topic: str, schema_id: int, meta: dict[str, str]) -> None:
        cid = self._writer.register_channel(topic, MessageEncoding.JSON, schema_id, meta)
        self._channels[topic] = cid
        self._seq[cid] = 0

    def tee(self, stream: Any) -> None:
        """Hand each message written from now on to `stream.publish(cid, t_ns, data)` too (writer thread)."""
        stream.declare(dict(self._channels))
        self._tee = stream

    # ---- producer API (hot path: snapshot, enqueue, return) -------------------------------
    def _check(self, k: int | None) -> bool:
        """True when the message should be queued. After close() messages are dropped (a
        task still running at shutdown must not crash the trial), with one warning."""
        if self._error is not None:
            raise RuntimeError(f"flight log writer failed: {self._error!r}") from self._error
        if k is not None and not 0 <= k < self.n_vehicles:
            raise ValueError(f"vehicle index {k} outside 0..{self.n_vehicles - 1}")
        if self._closed:
            if not self._warned_closed:
                self._warned_closed = True
                log.warning("flight log %s is closed; dropping messages written after close()", self.path)
            return False
        return True

    def truth(self, t_ns: int, k: int, state: Any) -> None:
        """Ground truth of vehicle k. `state` has arrays over vehicles (row k is taken) or
        one vehicle's values: pos_ned_m, vel_ned_mps, rpy_rad, rates_frd_radps, motor_cmd,
        propulsion_power_w, on_ground and optionally geodetic [lat_deg, lon_deg, alt_m]."""
        if not self._check(k):
            return
        key = (id(state), int(t_ns))
        if key != self._snap_key:
            # One copy of the whole state per tick, shared by the n_vehicles calls of that tick.
            snap: list[Any] = [np.array(getattr(state, f), dtype=np.float64) for f in _TRUTH_FIELDS]
            geo = getattr(state, "geodetic", None)
            snap.append(None if geo is None else np.array(geo, dtype=np.float64))
            self._snap = tuple(snap)
            self._snap_key = key
        self._queue.put((0, int(t_ns), k, self._snap))

    def telemetry(self, t_ns: int, k: int, fields: Mapping[str, Any]) -> None:
        """What MAVSDK gave vehicle k's controller (scalars, strings, bools, lists)."""
        if not self._check(k):
            return
        self._queue.put((1, int(t_ns), self._topic_ch["telemetry"][k], dict(fields)))

    def setpoint(
        self,
        t_ns: int,
        k: int,
        vel_ned_mps: Sequence[float] | np.ndarray | None,
        yaw_rad: float | None = None,
        pos_ned_m: Sequence[float] | np.ndarray | None = None,
        mode: str = "velocity",
        yaw_rate_radps: float | None = None,
    ) -> None:
        """What vehicle k's controller commanded at this control step (master too);
        `yaw_rate_radps`: the commanded yaw rate, logged where the controller has one."""
        if not self._check(k):
            return
        msg = {"mode": mode, "vel_ned_mps": _vec(vel_ned_mps), "yaw_rad": _num(yaw_rad), "pos_ned_m": _vec(pos_ned_m)}
        if yaw_rate_radps is not None:
            msg["yaw_rate_radps"] = _num(yaw_rate_radps)
        self._queue.put((1, int(t_ns), self._topic_ch["setpoint"][k], msg))

    def policy(
        self,
        t_ns: int,
        k: int,
        action_ned_mps: Sequence[float] | np.ndarray,
        *,
        obs_age_s: float | None,
        belief_norm: float | None,
        compute_cycles: float,
        obs: Mapping[str, Any] | None = None,
    ) -> None:
        """One policy step of vehicle k (master too: its guidance is its policy)."""
        if not self._check(k):
            return
        msg = {
            "action_ned_mps": _vec(action_ned_mps),
            "obs_age_s": _num(obs_age_s),
            "belief_norm": _num(belief_norm),
            "compute_cycles": float(compute_cycles),
            "obs": None if obs is None else dict(obs),
        }
        self._queue.put((1, int(t_ns), self._topic_ch["policy"][k], msg))

    def radio(
        self,
        t_ns: int,
        sender: int,
        receiver: int,
        *,
        distance_m: float,
        sinr_db: float,
        delivered: bool,
        delay_s: float,
        bits: int,
        energy_j: float,
        drop: str | None = None,
        burst_bad: bool | None = None,
        extra_delay_s: float = 0.0,
    ) -> None:
        """One transmission on one link (a broadcast to N followers is N messages).

        `delay_s` is send to arrival, `extra_delay_s` its part beyond eq. 8 (latency and jitter);
        `drop` the cause of a loss (`outage`, `extra_loss`, `burst`; None: the eq. 6-7 outage
        when not delivered), `burst_bad` the link's burst state (None without a burst model)."""
        if not (self._check(sender) and self._check(receiver)):
            return
        ok = bool(delivered)
        if not ok and drop is None:
            drop = "outage"
        msg = {
            "sender": int(sender),
            "receiver": int(receiver),
            "distance_m": float(distance_m),
            "sinr_db": _num(sinr_db),
            "delivered": ok,
            "delay_s": _num(delay_s) if ok else None,
            "bits": int(bits),
            "energy_j": float(energy_j),
            "drop": None if ok else str(drop),
            "burst_bad": None if burst_bad is None else bool(burst_bad),
            "extra_delay_s": _num(extra_delay_s) if ok else None,
        }
        self._queue.put((1, int(t_ns), self._radio_ch, msg))

    def mission(self, t_ns: int, phase: str, *, hover_index: int | None = None, detail: str = "") -> None:
        """A mission phase change; `phase` is one of schemas.MISSION_PHASES."""
        if not self._check(None):
            return
        if phase not in MISSION_PHASES:
            raise ValueError(f"unknown mission phase {phase!r}; one of {', '.join(MISSION_PHASES)}")
        msg = {"phase": phase, "hover_index": None if hover_index is None else int(hover_index), "detail": detail}
        self._queue.put((1, int(t_ns), self._mission_ch, msg))

    def event(self, t_ns: int, k: int | None, kind: str, message: str, severity: str = "info") -> None:
        """Arm, mode change, failsafe, warning, error... of vehicle k (None: the whole trial)."""
        if not self._check(k):
            return
        if severity not in SEVERITIES:
            raise ValueError(f"unknown severity {severity!r}; one of {', '.join(SEVERITIES)}")
        msg = {"vehicle": None if k is None else int(k), "kind": kind, "message": message, "severity": severity}
        self._queue.put((1, int(t_ns), self._event_ch, msg))

    def flush(self) -> None:
        """Ask the writer thread to close the chunk in progress and flush the file."""
        if self._check(None):
            self._queue.put((2, 0, 0, None))

    def close(self) -> None:
        """Drain the queue, write the summary and indexes, close the file. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._queue.put(_STOP)
        self._thread.join()
        _OPEN_LOGS.discard(self)
        try:
            if self._error is None:
                self._emit_scene()
                self._writer.add_metadata(
                    END_METADATA_NAME,
                    {
                        "closed_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
                        "messages": str(self.messages_written),
                    },
                )
                self._writer.finish()
        finally:
            self._stream.close()
        if self._error is not None:
            raise RuntimeError(f"flight log writer failed: {self._error!r}") from self._error

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- writer thread ---------------------------------------------------------------------
    def _add(self, cid: int, t_ns: int, msg: Mapping[str, Any]) -> None:
        seq = self._seq[cid]
        self._seq[cid] = seq + 1
        data = _encode(msg)
        self._writer.add_message(cid, t_ns, data, t_ns, seq & 0xFFFFFFFF)
        self.messages_written += 1
        if self._tee is not None:
            self._tee.publish(cid, t_ns, data)

    def _run(self) -> None:
        last_flush_wall = time.monotonic()
        last_flush_sim = 0
        max_t = 0
        cpu0 = time.thread_time()
        try:
            while True:
                try:
                    item = self._queue.get(timeout=0.25)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    return
                if item is not None:
                    op, t_ns, a, payload = item
                    if op == 0:
                        self._write_truth(t_ns, a, payload)
                    elif op == 1:
                        self._add(a, t_ns, payload)
                        for cid, msg in self._status.on_message(a, t_ns, payload):
                            self._add(cid, t_ns, msg)
                    else:
                        last_flush_wall = 0.0  # forced flush below
                    max_t = max(max_t, t_ns)
                now = time.monotonic()
                if max_t - last_flush_sim >= self._flush_sim_ns or now - last_flush_wall >= self._flush_wall_s:
                    self._writer.flush()
                    last_flush_wall, last_flush_sim = now, max_t
        except BaseException as exc:  # surfaced to the producer on its next call
            log.exception("flight log writer thread failed")
            self._error = exc
        finally:
            self.writer_cpu_s = time.thread_time() - cpu0

    def _write_truth(self, t_ns: int, k: int, snap: tuple[Any, ...]) -> None:
        if snap is not self._rows_of:
            # Python lists of the whole tick once, shared by the n_vehicles messages of it.
            pos, vel, rpy, rates, motor, power, ground, geo = snap
            if geo is None:
                geo = ned_to_geodetic(self.flown_mission.home, pos)
            cols = [pos, vel, rpy, rates, motor, power, ground.astype(bool), geo]
            self._rows = [c.tolist() for c in cols] if pos.ndim == 2 else [[c.tolist()] for c in cols]
            self._rows_multi = pos.ndim == 2
            self._rows_of = snap
        r = k if self._rows_multi else 0
        pos_l, vel_l, rpy_l, rates_l, motor_l, power_l, ground_l, geo_l = (c[r] for c in self._rows)
        msg = {
            "pos_ned_m": pos_l,
            "vel_ned_mps": vel_l,
            "rpy_rad": rpy_l,
            "rates_frd_radps": rates_l,
            "motor_cmd": motor_l,
            "propulsion_power_w": power_l,
            "on_ground": ground_l,
            "lat_deg": geo_l[0],
            "lon_deg": geo_l[1],
            "alt_m": geo_l[2],
        }
        # A new tick means the previous one is complete: time for the formation scene?
        if self._tick_ns is not None and t_ns > self._tick_ns:
            if self._tick_ns >= self._next_scene_ns:
                self._emit_scene()
            for cid, status in self._status.on_tick(self._tick_ns, self._latest_pos, self._latest_yaw):
                self._add(cid, self._tick_ns, status)
        self._tick_ns = t_ns if self._tick_ns is None else max(self._tick_ns, t_ns)
        self._add(self._truth_ch[k], t_ns, msg)
        self._latest_pos[k] = msg["pos_ned_m"]
        self._latest_yaw[k] = msg["rpy_rad"][2]
        if self._loc_period_ns and t_ns >= self._next_loc_ns[k]:
            self._next_loc_ns[k] = (t_ns // self._loc_period_ns + 1) * self._loc_period_ns
            self._add(self._loc_ch[k], t_ns, foxglove.location_fix(t_ns, k, msg["lat_deg"], msg["lon_deg"], msg["alt_m"]))

    def _emit_scene(self) -> None:
        if not self._scene_period_ns or self._tick_ns is None or not self._latest_pos:
            return
        t = self._tick_ns
        self._next_scene_ns = (t // self._scene_period_ns + 1) * self._scene_period_ns
        self._add(self._scene_ch, t, self._scene.update(t, self._latest_pos, self._latest_yaw))
