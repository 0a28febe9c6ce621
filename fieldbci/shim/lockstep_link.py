"""The lockstep side channel of `fieldbci sitl --lockstep-port P`: one UDP socket on loopback.

A client that paces the world (a controller of its own, PX4's simulator role reversed) sends
- `G` + int64 little-endian t_ns: the world may run until sim time t_ns (-1: hold where it is);
- `R`: release, the world goes back to the wall clock.
The server answers the last client that spoke with `T` + int64 t_ns after every tick (25 ms
of sim time), once the tick's MAVLink datagrams have left: a client that has `T` for t
knows the vehicles' telemetry of t is on its way (and ends with each vehicle's ATTITUDE of t).
A client silent for CLIENT_TIMEOUT_WALL_S of wall time is dropped and the world released, so
a crashed client cannot freeze the vehicles for a ground station that is still flying them.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import struct

log = logging.getLogger(__name__)

CLIENT_TIMEOUT_WALL_S = 5.0
_T = struct.Struct("<q")
GRANT, RELEASE, TICK = b"G", b"R", b"T"


class LockstepLink:
    """The socket and the client's address; `poll` returns grant changes, `tick` reports."""

    def __init__(self, bind: str, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((bind, port))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self.port = int(self.sock.getsockname()[1])
        self.client: tuple[str, int] | None = None
        self.last_wall_s = 0.0
        self.bad = 0

    def poll(self, now_wall_s: float) -> list[int | None]:
        """Grants received since the last poll, in order (None: release)."""
        out: list[int | None] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(64)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                continue
            if data[:1] == GRANT and len(data) == 1 + _T.size:
                out.append(_T.unpack_from(data, 1)[0])
            elif data[:1] == RELEASE:
                out.append(None)
            else:
                self.bad += 1
                continue
            self.client, self.last_wall_s = addr, now_wall_s
        return out

    def timed_out(self, now_wall_s: float) -> bool:
        """The client went silent: forget it (the caller releases the world)."""
        if self.client is not None and now_wall_s - self.last_wall_s > CLIENT_TIMEOUT_WALL_S:
            log.warning("lockstep client %s silent for %.0f s: back to the wall clock", self.client,
                        now_wall_s - self.last_wall_s)
            self.client = None
            return True
        return False

    def tick(self, t_ns: int) -> None:
        if self.client is None:
            return
        with contextlib.suppress(OSError):
            self.sock.sendto(TICK + _T.pack(int(t_ns)), self.client)

    def close(self) -> None:
        self.sock.close()


def grant_datagram(t_ns: int) -> bytes:
    """What a client sends to let the world run to `t_ns`."""
    return GRANT + _T.pack(int(t_ns))


def parse_tick(data: bytes) -> int | None:
    """The sim time of a server's tick report, None if `data` is not one."""
    if data[:1] == TICK and len(data) == 1 + _T.size:
        return int(_T.unpack_from(data, 1)[0])
    return None
