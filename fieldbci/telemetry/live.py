"""`LiveStream`: the flight log's topics, as they are written, over the Foxglove WebSocket protocol.

The stream is a tee of `FlightLog`: its writer thread hands every message it writes to the
MCAP file to `publish()` too, the same topic, schema, JSON bytes and log time (sim time in
ns), so the Foxglove app shows live what it shows on the log afterwards. The server is
foxglove-sdk's (Rust, its own threads); `publish()` only hands bytes to it, and each client
has a bounded backlog whose oldest messages are dropped when the client does not keep up,
so a slow or dead client loses messages, never the trial its time.

Every channel of the log is advertised when the stream is teed to it (milliseconds after the
bind, before the trial prints the address), as the MCAP file declares every channel in its
summary: a client that connects on the printed address finds them all in its first
advertisement, rather than racing their creation (foxglove-sdk answered such a client's
subscription to a channel it had just advertised with "Unknown channel ID"), and a topic with no
message yet is still listed. Like a latched ROS topic, a client that
subscribes later gets the newest message of the channel at once (and, for the 3D scene,
also its first one, the only one that holds the planned path), so a client that connects
mid-trial still sees the current mission phase, the last event and the whole scene. The
scene's first message is also sent again every `FIRST_REPEAT_NS` of sim time: a client that
fell behind early (a busy machine, a backlog over its bound) lost it with the oldest messages,
and without it the app has no path to draw. The server also broadcasts the sim time (the protocol's `time` capability), the clock the app
then shows.
"""

from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

from fieldbci.core.units import s_to_ns
from fieldbci.errors import FieldbciError
from fieldbci.telemetry.schemas import TRIAL_TOPICS, VEHICLE_TOPICS, schema_bytes

if TYPE_CHECKING:
    from foxglove.websocket import ServerListener

log = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765  # the Foxglove app's default for a WebSocket connection
DEFAULT_ADDRESS = f"{DEFAULT_HOST}:{DEFAULT_PORT}"
KEEP_FIRST_TOPICS = frozenset({"/formation"})  # first scene: the planned path, sent once
TIME_PERIOD_NS = s_to_ns(0.05)  # sim time between two `time` broadcasts
FIRST_REPEAT_NS = s_to_ns(2.0)  # sim time between two repeats of the latched first scene
BACKLOG_MESSAGES = 1024  # per client; the oldest are dropped beyond it
STOP_WAIT_S = 2.0


def live_stream(live: str | tuple[str, int] | None, log_path: object) -> LiveStream | None:
    """`Trial(live=...)`: None, "HOST:PORT" or (host, port) -> a LiveStream not started yet, or None."""
    if live is None:
        return None
    if log_path is None:
        raise FieldbciError("live: the live stream is the flight log's tee; give the trial a log_path")
    host, port = parse_address(live, "live") if isinstance(live, str) else (str(live[0]), int(live[1]))
    if not 0 <= port <= 65535:
        raise FieldbciError(f"live: port {port} is not a port: use 1..65535, or 0 for a port chosen by the OS")
    return LiveStream(host, port)


def parse_address(text: str, flag: str = "--live") -> tuple[str, int]:
    """"HOST:PORT", ":PORT" or "PORT" (host 127.0.0.1) -> (host, port); port 0: the OS chooses."""
    value = text.strip()
    host, sep, port_text = value.rpartition(":")
    if not sep:
        host, port_text = DEFAULT_HOST, value
    host = host.strip("[]") or DEFAULT_HOST  # "[::1]:8765" is how an IPv6 host is written
    if value.lower().endswith((".yaml", ".yml")):
        raise FieldbciError(f"{flag}: {text!r} is a mission file, not HOST:PORT; put --live after the mission "
                            f"or write --live={DEFAULT_ADDRESS}")
    try:
        port = int(port_text)
    except ValueError:
        raise FieldbciError(f"{flag}: expected HOST:PORT (such as {DEFAULT_ADDRESS}, port 0: chosen by the OS), "
                            f"got {text!r}") from None
    if not 0 <= port <= 65535:
        raise FieldbciError(f"{flag}: port {port} is not a port: use 1..65535, or 0 for a port chosen by the OS")
    return host, port


@dataclass(frozen=True)
class _Topic:
    name: str
    schema_name: str
    schema: bytes
    metadata: dict[str, str]


class _Listener:
    """foxglove-sdk's server callbacks (its own thread): note what to replay, nothing else."""

    def __init__(self, stream: LiveStream) -> None:
        self._stream = stream

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._stream.subscribed(int(channel.id))

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        return None


class LiveStream:
    """A Foxglove WebSocket server carrying a flight log's topics. `start()`, then `FlightLog.tee(...)`."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *, name: str = "fieldbci") -> None:
        self.host = host
        self.requested_port = port
        self.name = name
        self._server: Any | None = None
        self._port: int | None = None  # bound, kept after stop() for messages
        self._context: Any | None = None
        self._topics: dict[int, _Topic] = {}  # the log's channel id -> what it carries
        self._channels: dict[int, Any] = {}  # the log's channel id -> foxglove Channel, once advertised
        self._log_cid: dict[int, int] = {}  # foxglove channel id -> the log's channel id
        self._newest: dict[int, tuple[int, bytes]] = {}
        self._first: dict[int, tuple[int, bytes]] = {}
        self._replay: queue.SimpleQueue[int] = queue.SimpleQueue()
        self._next_time_ns = 0
        self._next_first_ns = 0
        self.published = 0
        self.replayed = 0

    @property
    def port(self) -> int:
        """The bound port (the OS's choice when asked for 0)."""
        if self._port is None:
            raise RuntimeError("live stream not started")
        return self._port

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def start(self) -> LiveStream:
        """Bind and listen; FieldbciError (exit 2) when the address cannot be had."""
        if self._server is not None:
            return self
        import foxglove  # the Rust server loads only for a live trial
        from foxglove.websocket import Capability

        self._context = foxglove.Context()  # our own: nothing else logged in this process leaks out
        try:
            self._server = foxglove.start_server(
                name=self.name, host=self.host, port=self.requested_port, context=self._context,
                capabilities=[Capability.Time], server_listener=cast("ServerListener", _Listener(self)),
                message_backlog_size=BACKLOG_MESSAGES,
            )
        except RuntimeError as exc:
            reason = str(exc).removeprefix("FoxgloveError: ")
            raise FieldbciError(f"--live: cannot listen on {self.host}:{self.requested_port}: {reason}") from None
        self._port = int(self._server.port)
        log.debug("live: bound %s; its address is announced once the log's channels are advertised", self.url)
        return self

    def stop(self) -> None:
        """Stop serving. foxglove-sdk's stop() waits for every client to close, and one that
        stopped reading (a frozen app) holds it about 50 s: wait STOP_WAIT_S, then let it end
        on its own thread, so the trial's exit does not wait for a client."""
        server, self._server = self._server, None
        if server is None:
            return
        stopper = threading.Thread(target=server.stop, name="live-stop", daemon=True)
        stopper.start()
        stopper.join(STOP_WAIT_S)
        if stopper.is_alive():
            log.warning("live: a client is not closing; the server on port %d stops when it does", self._port)

    # ---- the flight log's side (its writer thread) ------------------------------------------
    def declare(self, channels: dict[str, int]) -> None:
        """The log's channel id of each topic: every one is advertised now, then the address is
        announced (a client that reads it finds the whole channel list at once)."""
        for topic, cid in channels.items():
            parts = topic.split("/")  # "/uav{k}/<name>" or a trial topic
            if topic in TRIAL_TOPICS:
                (schema_name, schema), meta = TRIAL_TOPICS[topic], {}
            else:
                (schema_name, schema), meta = VEHICLE_TOPICS[parts[2]], {"vehicle": parts[1].removeprefix("uav")}
            self._topics[cid] = _Topic(topic, schema_name, schema_bytes(schema), meta)
        if self._server is None:
            return
        for cid in self._topics:
            if cid not in self._channels:
                self._advertise(cid)
        log.info("live: %d channels advertised on %s", len(self._channels), self.url)

    def publish(self, cid: int, t_ns: int, data: bytes) -> None:
        """One message as the log wrote it: `data` its JSON bytes, `t_ns` its log time. Never
        raises: a failing stream is stopped, with one error logged, and the trial goes on."""
        if self._server is None:
            return
        try:
            self._publish(cid, t_ns, data)
        except Exception:
            log.exception("live stream failed; stopping it (the trial and its log go on)")
            self.stop()

    def _publish(self, cid: int, t_ns: int, data: bytes) -> None:
        assert self._server is not None
        ch = self._channels.get(cid)
        if ch is None:  # declared while the server was not started: advertised with its first message
            ch = self._advertise(cid)
        if cid not in self._newest and self._topics[cid].name in KEEP_FIRST_TOPICS:
            self._first[cid] = (t_ns, data)
        while not self._replay.empty():  # before this message: a replay is of older ones
            self._replay_channel(self._replay.get_nowait())
        ch.log(data, log_time=t_ns)
        self._newest[cid] = (t_ns, data)
        self.published += 1
        if t_ns >= self._next_time_ns:
            self._server.broadcast_time(t_ns)
            self._next_time_ns = t_ns + TIME_PERIOD_NS
        if t_ns >= self._next_first_ns:
            for fcid, (t0_ns, first) in self._first.items():
                if fcid != cid:  # the first scene itself was just sent
                    self._channels[fcid].log(first, log_time=t0_ns)
                    self.replayed += 1
            self._next_first_ns = t_ns + FIRST_REPEAT_NS

    def subscribed(self, foxglove_channel_id: int) -> None:
        """A client subscribed (server thread): replay that channel's latched messages soon."""
        self._replay.put(foxglove_channel_id)

    def _advertise(self, cid: int) -> Any:
        import foxglove

        t = self._topics[cid]
        schema = foxglove.Schema(name=t.schema_name, encoding="jsonschema", data=t.schema)
        ch = foxglove.Channel(t.name, schema=schema, message_encoding="json", context=self._context,
                              metadata=t.metadata)
        self._channels[cid] = ch
        self._log_cid[ch.id()] = cid
        return ch

    def _replay_channel(self, foxglove_channel_id: int) -> None:
        cid = self._log_cid.get(foxglove_channel_id)
        if cid is None:
            return
        ch = self._channels[cid]
        first, newest = self._first.get(cid), self._newest.get(cid)
        for item in (first, newest if newest != first else None):
            if item is not None:
                ch.log(item[1], log_time=item[0])
                self.replayed += 1
