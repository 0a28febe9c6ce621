"""`fieldbci fly --live`: a real tiny trial streams its log's topics over the Foxglove WebSocket
protocol (foxglove-sdk's server on a port the OS chose) to real WebSocket clients, one that
reads everything and one that subscribes and then never reads again (the trial must not
care). The shipped Foxglove layout names only topics that the trial's MCAP log holds. The
same trial's log also serves the schema conformance of every message and the SITL side of
the tiny assembly-plan comparison (one `fly` for the three, for the suite's time)."""

from __future__ import annotations

import json
import re
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from assembly_helpers import (
    check_headless_flies_plan,
    check_plan_differs_per_vehicle,
    headless_log,
    phase_window,
    planned,
    targets,
)
from jsonschema import Draft202012Validator
from jsonschema.exceptions import best_match
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from fieldbci.api import Trial
from fieldbci.controllers.flight import ARRIVE_TOL_M
from fieldbci.errors import FieldbciError
from fieldbci.mission.assembly import assembly_plan
from fieldbci.mission.loader import load_mission
from fieldbci.mission.slots import slot_positions_ned
from fieldbci.telemetry import read_log
from fieldbci.telemetry.mcapfile import Scan, scan_mcap
from fieldbci.telemetry.schemas import TRIAL_TOPICS
from fieldbci.telemetry.status import TrialStatus

# One xdist worker flies this module's module-scoped flight once for all its tests (`make test`
# runs `--dist loadgroup`; split over two workers the fixture flew on both).
pytestmark = pytest.mark.xdist_group("live")


ROOT = Path(__file__).resolve().parents[2]
LAYOUT = ROOT / "docs" / "foxglove-layout.json"
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]  # the SDK's name of protocol v1, and the older one
TRIAL_TIMEOUT_S = 240.0


@dataclass
class Client:
    """What one WebSocket client saw: advertised channels, messages per channel, time messages."""

    subprotocol: str | None = None
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    messages: dict[int, list[tuple[int, bytes]]] = field(default_factory=dict)
    times_ns: list[int] = field(default_factory=list)
    status: list[dict[str, Any]] = field(default_factory=list)  # the server's status messages (errors)
    error: str = ""


def _subscribe(ws: ClientConnection, channels: list[dict[str, Any]], done: set[int]) -> None:
    """Subscribe to the channels not subscribed yet: a channel advertised again (a client that
    connects while channels are being created may be told of one twice) must not be subscribed
    twice, which the server refuses (a subscription id in use), as the Foxglove app does not."""
    subs = [{"id": ch["id"], "channelId": ch["id"]} for ch in channels if ch["id"] not in done]  # id = channel id
    done.update(ch["id"] for ch in channels)
    if subs:
        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))


def _read_all(url: str, seen: Client) -> None:
    """Subscribe to every channel as it is advertised; read until the server goes away."""
    try:
        with connect(url, subprotocols=SUBPROTOCOLS, open_timeout=20) as ws:  # type: ignore[arg-type]
            seen.subprotocol = ws.subprotocol
            subscribed: set[int] = set()
            retries: dict[int, int] = {}
            due: dict[int, float] = {}  # channel id -> when to subscribe to it again
            deadline = time.monotonic() + TRIAL_TIMEOUT_S
            while time.monotonic() < deadline:
                try:
                    frame = ws.recv(timeout=30)
                except (ConnectionClosed, TimeoutError):
                    return
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "serverInfo":
                        seen.server_info = msg
                    elif msg["op"] == "status":
                        seen.status.append(msg)
                        # "Unknown channel ID: N" for a channel it had just advertised (seen under
                        # load, a client connecting while channels are created): ask again shortly,
                        # as a client that wants the channel would.
                        m = re.match(r"Unknown channel ID: (\d+)", str(msg.get("message", "")))
                        if m and int(m.group(1)) in seen.channels and retries.get(int(m.group(1)), 0) < 5:
                            cid = int(m.group(1))
                            retries[cid] = retries.get(cid, 0) + 1
                            subscribed.discard(cid)
                            due[cid] = time.monotonic() + 0.2
                    elif msg["op"] == "advertise":
                        for ch in msg["channels"]:
                            seen.channels[ch["id"]] = ch
                        _subscribe(ws, msg["channels"], subscribed)
                elif frame[0] == 1:  # message data: subscription id, log time, payload
                    sub, t_ns = struct.unpack_from("<IQ", frame, 1)
                    seen.messages.setdefault(sub, []).append((t_ns, bytes(frame[13:])))
                elif frame[0] == 2:  # time
                    seen.times_ns.append(struct.unpack_from("<Q", frame, 1)[0])
                for cid in [c for c, t in due.items() if t <= time.monotonic()]:
                    del due[cid]
                    _subscribe(ws, [seen.channels[cid]], subscribed)
    except Exception as exc:  # reported by the test, not lost in the thread
        seen.error = repr(exc)


def _stall(url: str, stop: threading.Event, subscribed: list[str]) -> None:
    """Subscribe to every channel until the busy ones are there, then never read again until
    the trial ends (its backlog fills: the server must drop for it, not wait)."""
    # close_timeout: the server is gone by the time this closes, no need to wait for its answer
    with connect(url, subprotocols=SUBPROTOCOLS, open_timeout=20, close_timeout=1) as ws:  # type: ignore[arg-type]
        deadline = time.monotonic() + 120
        done: set[int] = set()
        while not {"/uav0/truth", "/uav3/setpoint", "/radio"} <= set(subscribed) and time.monotonic() < deadline:
            frame = ws.recv(timeout=30)
            if isinstance(frame, str) and json.loads(frame)["op"] == "advertise":
                channels = json.loads(frame)["channels"]
                _subscribe(ws, channels, done)
                subscribed.extend(ch["topic"] for ch in channels)
        stop.wait(TRIAL_TIMEOUT_S)


@dataclass
class LiveTrial:
    returncode: int
    stdout: str
    stderr: str
    log_path: Path
    seen: Client
    log_messages: dict[str, set[tuple[int, bytes]]]
    log_schemas: dict[str, str]
    stalled_on: list[str]  # the topics the client that stopped reading had subscribed to
    open_s: float  # wall time from the server's address printed to the process's exit


@pytest.fixture(scope="module")
def live_trial(tmp_path_factory: pytest.TempPathFactory) -> LiveTrial:
    log_path = tmp_path_factory.mktemp("live") / "tiny.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "fieldbci", "fly", "missions/tiny.yaml", "--speed", "10", "--base-port", "0",
         "--log", str(log_path), "--quiet", "--json", "--live", "127.0.0.1:0"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    lines: list[str] = []
    url_found = threading.Event()
    url: list[str] = []
    flying_from: list[float] = []

    def read_stderr() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            m = re.search(r"live: Foxglove WebSocket server on (ws://127\.0\.0\.1:(\d+))", line)
            if m and int(m.group(2)) > 0:
                url.append(m.group(1))
                flying_from.append(time.monotonic())
                url_found.set()

    stderr_reader = threading.Thread(target=read_stderr, daemon=True)
    stderr_reader.start()
    seen = Client()
    stop_stall = threading.Event()
    stalled_on: list[str] = []
    try:
        assert url_found.wait(60), "no live address printed:\n" + "".join(lines)
        reader = threading.Thread(target=_read_all, args=(url[0], seen), daemon=True)
        reader.start()
        staller = threading.Thread(target=_stall, args=(url[0], stop_stall, stalled_on), daemon=True)
        staller.start()
        out, _ = proc.communicate(timeout=TRIAL_TIMEOUT_S)
        open_s = time.monotonic() - flying_from[0]  # the live line to the process's exit
        stop_stall.set()
        reader.join(60)
        staller.join(60)
    finally:
        stop_stall.set()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    stderr_reader.join(10)
    scan = scan_mcap(log_path.read_bytes())
    log_messages: dict[str, set[tuple[int, bytes]]] = {}
    for cid, ch in scan.channels.items():
        log_messages[ch.topic] = set(zip(scan.log_times.get(cid, []), scan.datas.get(cid, []), strict=True))
    log_schemas = {ch.topic: scan.schemas[ch.schema_id].name for ch in scan.channels.values()}
    return LiveTrial(proc.returncode, out, "".join(lines), log_path, seen, log_messages, log_schemas, stalled_on,
                     open_s)


def test_live_stream_carries_every_advertised_topic_as_logged(live_trial: LiveTrial) -> None:
    t = live_trial
    assert t.returncode == 0, t.stderr[-3000:]
    result = json.loads(t.stdout)["result"]
    # The client that stopped reading held busy topics for the whole flight; the trial did not care.
    assert len(t.stalled_on) >= 20 and "/uav0/truth" in t.stalled_on, t.stalled_on
    assert result["completed"] is True and result["failures"] == [], result
    # Nor did its exit wait for that client (foxglove-sdk's own stop() waits ~50 s for it).
    assert t.open_s - result["wall_s"] < 25, (t.open_s, result["wall_s"])
    seen = t.seen
    assert seen.error == "", seen.error
    assert seen.subprotocol in SUBPROTOCOLS
    assert "time" in seen.server_info["capabilities"]
    topics = {ch["topic"]: cid for cid, ch in seen.channels.items()}
    n = 4  # tiny: the master and 3 followers
    expected = {*TRIAL_TOPICS, *(f"/uav{k}/{name}" for k in range(n) for name in ("truth", "location", "setpoint"))}
    assert expected <= set(topics), expected - set(topics)
    # Every channel of the log is advertised (at once, before the address is printed), as the
    # MCAP summary declares them, including topics with no message in this trial.
    assert set(topics) == set(t.log_schemas), set(topics) ^ set(t.log_schemas)
    assert all(t.log_messages[name] for name in expected), [n for n in expected if not t.log_messages[n]]
    # At least one message of each topic the log holds messages of, under the schema the log declares.
    empty = sorted(ch["topic"] for cid, ch in seen.channels.items()
                   if t.log_messages.get(ch["topic"]) and not seen.messages.get(cid))
    assert empty == [], (empty, seen.status[:5])
    for cid, ch in seen.channels.items():
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
        assert ch["schemaName"] == t.log_schemas[ch["topic"]], ch["topic"]
        # The same names and the same payloads: every message received is one the log holds.
        stray = [m for m in seen.messages[cid] if m not in t.log_messages[ch["topic"]]]
        assert stray == [], (ch["topic"], stray[:2])
    # The busy topics streamed for the whole flight, not just a replay on subscribing.
    truth_times = [ts for ts, _ in seen.messages[topics["/uav1/truth"]]]
    assert len(truth_times) > 100 and truth_times == sorted(truth_times)
    # The 3D scene: one entity per vehicle and per follower's slot, and the planned path
    # (sent once, at the start) replayed to this client that subscribed later.
    # (sent at the start, and again every 2 s of sim time for a client that fell behind)
    scenes = sorted(seen.messages[topics["/formation"]])  # by log time: the repeats are of the first
    ids = [{e["id"] for e in json.loads(d)["entities"]} for _, d in scenes]
    assert any("planned_path" in i for i in ids)
    assert {f"uav{k}" for k in range(n)} | {f"slot{k}" for k in range(1, n)} <= ids[-1]
    # Sim time as the server's clock: increasing, within the trial's log time.
    assert len(seen.times_ns) > 10 and seen.times_ns == sorted(seen.times_ns)
    log_end_ns = max(ts for msgs in t.log_messages.values() for ts, _ in msgs)
    assert 0 < seen.times_ns[-1] <= log_end_ns
    # Slot error and link state carry one number per follower.
    err = json.loads(seen.messages[topics["/slot_error"]][-1][1])
    assert len(err["slot_error_m"]) == n - 1 and err["max_m"] == max(err["slot_error_m"])
    link = json.loads(seen.messages[topics["/link"]][-1][1])
    assert len(link["delivery_ratio"]) == n - 1 and 0 < link["delivered"] <= link["sent"]


def _layout_paths(layout: dict[str, Any]) -> dict[str, list[str]]:
    """Panel id -> the topics or message paths it names."""
    out: dict[str, list[str]] = {}
    for pid, cfg in layout["configById"].items():
        kind = pid.split("!")[0]
        if kind == "3D":
            out[pid] = list(cfg["topics"])
        elif kind == "Plot":
            out[pid] = [p["value"] for p in cfg["paths"]]
        elif kind == "RawMessages":
            out[pid] = [cfg["topicPath"]]
        elif kind == "RosOut":
            out[pid] = [cfg["topicToRender"]]
    return out


def _resolve(msg: Any, path: str) -> Any:
    """`a.b[1].c` in a decoded message (KeyError/IndexError when it is not there)."""
    for part in path.split("."):
        name, _, index = part.partition("[")
        msg = msg[name]
        if index:
            msg = msg[int(index.rstrip("]"))]
    return msg


def test_layout_names_topics_of_the_log_and_the_stream(live_trial: LiveTrial) -> None:
    layout = json.loads(LAYOUT.read_text())
    panels = _layout_paths(layout)
    kinds = sorted(pid.split("!")[0] for pid in panels)
    assert kinds.count("3D") == 1 and kinds.count("Plot") >= 2 and "RosOut" in kinds and "RawMessages" in kinds
    live_topics = {ch["topic"] for ch in live_trial.seen.channels.values()}
    checked = 0
    for pid, paths in panels.items():
        for path in paths:
            topic, _, fields = path.partition(".")
            assert topic in live_trial.log_messages, (pid, topic)
            assert topic in live_topics, (pid, topic)
            assert live_trial.log_messages[topic], (pid, topic)
            if fields:  # a plot's message path resolves to a number in a logged message
                _, data = max(live_trial.log_messages[topic])
                assert isinstance(_resolve(json.loads(data), fields), int | float), (pid, path)
            checked += 1
    assert checked >= 8
    assert panels and all(paths for paths in panels.values())
    # Every panel the layout tree places has a config, and every config is placed.
    placed = re.findall(r'"([A-Za-z0-9]+![A-Za-z0-9]+)"', json.dumps(layout["layout"]))
    assert sorted(placed) == sorted(layout["configById"])


def test_slot_error_and_link_state_numbers() -> None:
    mission = load_mission(ROOT / "missions" / "tiny.yaml")
    channels = {t: i for i, t in enumerate(TRIAL_TOPICS)}
    status = TrialStatus(mission, channels, window=4)
    yaw = 0.7
    slots = slot_positions_ned(np.array([10.0, -5.0, -12.0]), yaw, mission.slot_offsets_frd_m())
    pos = {0: [10.0, -5.0, -12.0], 1: list(slots[0] + [3.0, 4.0, 0.0]), 2: list(slots[1]), 3: list(slots[2] + [0, 0, 2.0])}
    err = status.slot_error(pos, {0: yaw})
    assert err is not None and err["slot_error_m"] == pytest.approx([5.0, 0.0, 2.0])
    assert err["max_m"] == pytest.approx(5.0) and err["mean_m"] == pytest.approx(7.0 / 3)
    assert status.slot_error({0: pos[0], 1: pos[1]}, {0: yaw}) is None  # not every follower yet
    # Follower 1 delivered 3 of its last 4 (the oldest of 5 left the window), follower 2 none.
    for ok in (False, True, False, True, True):
        status.radio({"sender": 0, "receiver": 1, "delivered": ok, "sinr_db": 7.5})
    status.radio({"sender": 0, "receiver": 2, "delivered": False, "sinr_db": None})
    link = status.link()
    assert link["delivery_ratio"] == [0.75, 0.0, None]
    assert link["delivery_ratio_min"] == 0.0 and link["delivery_ratio_mean"] == pytest.approx(0.375)
    assert (link["sent"], link["delivered"], link["sinr_db"]) == (6, 3, [7.5, None, None])
    # Due at 5 Hz of sim time: a tick at 0.1 s after one at 0 s adds nothing.
    assert [c for c, _ in status.on_tick(0, pos, {0: yaw})] == [channels["/slot_error"], channels["/link"]]
    assert status.on_tick(100_000_000, pos, {0: yaw}) == []
    assert len(status.on_tick(200_000_000, pos, {0: yaw})) == 2


def test_bad_live_address_exit_2_before_anything_starts(tmp_path: Path) -> None:
    log_path = tmp_path / "never.mcap"
    base = [sys.executable, "-m", "fieldbci", "fly", "missions/tiny.yaml", "--base-port", "0", "--log", str(log_path)]
    r = subprocess.run([*base, "--live", "localhost:http"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--live" in r.stderr and "HOST:PORT" in r.stderr and "Traceback" not in r.stderr
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = subprocess.run([*base, "--live", f"127.0.0.1:{port}"], cwd=ROOT, capture_output=True, text=True,
                           timeout=60)
    assert r.returncode == 2, r.stderr
    assert f"--live: cannot listen on 127.0.0.1:{port}" in r.stderr and "Traceback" not in r.stderr
    assert not log_path.exists()  # the port is checked before the log is opened
    # The Python API: the stream is the log's tee, so it needs a log; a port is a port.
    with pytest.raises(FieldbciError, match="log_path"):
        Trial(ROOT / "missions" / "tiny.yaml", live="127.0.0.1:0")
    with pytest.raises(FieldbciError, match="port 70000"):
        Trial(ROOT / "missions" / "tiny.yaml", log_path=log_path, live=("127.0.0.1", 70000))
    assert Trial(ROOT / "missions" / "tiny.yaml", log_path=log_path, live=":0").live is not None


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


def test_every_message_of_a_real_trial_matches_its_channel_schema(live_trial: LiveTrial) -> None:
    """Every message of the live trial's MCAP log (`fieldbci fly` as a subprocess: the vehicles
    in their own process, MAVSDK over UDP) matches the JSON Schema its channel declares, so
    what Foxglove reads is what the schemas say (until session 17 a second `fly` of the same
    trial in tests/telemetry/test_schema_conformance.py)."""
    assert live_trial.returncode == 0, live_trial.stderr[-3000:]
    scan = scan_mcap(live_trial.log_path.read_bytes())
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


def test_tiny_headless_and_sitl_logs_command_the_same_assembly(live_trial: LiveTrial, tmp_path: Path) -> None:
    """The assembly plan both ways on tiny.yaml (tests/headless/test_same_assembly_plan.py):
    the headless runner's log flies the plan, and the live trial's SITL log (the same mission,
    expert, seed 0, in lockstep) commands the same targets, and its vehicles climbed to them."""
    assert live_trial.returncode == 0, live_trial.stderr[-3000:]
    mission = load_mission(ROOT / "missions" / "tiny.yaml")
    plan = assembly_plan(mission)
    head = headless_log(mission, tmp_path / "headless.mcap")
    check_headless_flies_plan(head, plan)
    check_plan_differs_per_vehicle(mission, plan)
    sitl = read_log(live_trial.log_path)
    h_win = phase_window(head, "assemble", "cruise_start")
    s_win = phase_window(sitl, "assemble", "cruise_start")
    events = sitl.topic("/events").messages
    for k in range(mission.n_vehicles):
        # The takeoff altitude each SITL controller asked its vehicle for.
        asked = [e["message"] for e in events if e.get("vehicle") == k and e["kind"] == "takeoff"]
        assert asked == [f"takeoff to {plan.takeoff_alt_m(k):.1f} m"], asked
        h, s = targets(head, k, h_win), targets(sitl, k, s_win)
        assert h.shape == s.shape == planned(plan, k).shape, (k, h, s)
        np.testing.assert_allclose(h, s, atol=1e-4)  # MCAP floats: the same numbers both ways
    # And the SITL vehicles climbed to those layers: when the assembly begins each one is
    # at its layer, to the arrival tolerance the controllers wait for.
    for k in range(mission.n_vehicles):
        tr = sitl.vehicle(k, "truth")
        alt = -tr.vectors("pos_ned_m")[tr.t_ns < s_win[0], 2]
        assert alt[-1] == pytest.approx(plan.takeoff_alt_m(k), abs=ARRIVE_TOL_M + 1.0), k  # truth: plus the nav error
