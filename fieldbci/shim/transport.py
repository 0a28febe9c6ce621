"""UDP endpoints of the vehicles, PX4 SITL's way.

Vehicle k binds `bind:(base_port + LOCAL_PORT_OFFSET + k)` (14580 + k by default, as PX4's
offboard link does) and sends to `127.0.0.1:(base_port + k)`, where a ground station listens
with `udpin://127.0.0.1:14540+k`. It also answers every address that sends it a datagram, so
a client may instead send first (`udpout://127.0.0.1:14580+k`, pymavlink `udpout:`).
"""

from __future__ import annotations

import errno
import logging
import random
import socket

log = logging.getLogger(__name__)

LOCAL_PORT_OFFSET = 40
PEER_TIMEOUT_WALL_S = 30.0  # forget an address that sent nothing for this long
MAX_DATAGRAMS_PER_DRAIN = 256  # per socket per tick: one flooding client cannot starve the rest
MAX_DATAGRAM_BYTES = 65535
# Outgoing frames are packed into datagrams of at most this size, as PX4 does: one sendto per
# tick instead of one per message (a loopback sendto costs tens of microseconds).
MTU_BYTES = 1400


_EPHEMERAL_RANGE_FILE = "/proc/sys/net/ipv4/ip_local_port_range"
_LOWEST_PICKED_PORT = 10000


def ephemeral_port_range() -> tuple[int, int]:
    """The OS's range for port-0 binds (Linux's default 32768-60999 where it cannot be read)."""
    try:
        with open(_EPHEMERAL_RANGE_FILE, encoding="ascii") as f:
            low, high = (int(x) for x in f.read().split())
        return low, high
    except (OSError, ValueError):
        return 32768, 60999


_MIN_POOL_PORTS = 2000  # below this, draws from the pool would collide too often: port 0 instead


def pickable_port_pool() -> range | None:
    """Ports to hand out for a client to bind later: outside the ephemeral range, so that no
    other socket's bind to port 0 can take one between our check and the client's bind (the
    race that gave MAVSDK BIND_ERROR when a port-0 port was handed out, released, and taken
    by another test's vehicle socket). The larger side of the ephemeral range (below it from
    10000, or 1024 where it starts low; or above it); None where neither side has
    `_MIN_POOL_PORTS` (an OS whose port-0 range is nearly every port)."""
    low, high = ephemeral_port_range()
    below = range(_LOWEST_PICKED_PORT if low - _LOWEST_PICKED_PORT >= _MIN_POOL_PORTS else 1024, max(low, 1024))
    above = range(high + 1, 65536)
    pool = max(below, above, key=len)
    return pool if len(pool) >= _MIN_POOL_PORTS else None


def _bind_all(host: str, ports: list[int]) -> list[int]:
    """Bind UDP sockets to every one of `ports` on `host` together (0: the OS's choice), release
    them, and return the ports they got; OSError where one does not bind."""
    socks: list[socket.socket] = []
    try:
        for port in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind((host, port))
        return [int(s.getsockname()[1]) for s in socks]
    finally:
        for s in socks:
            s.close()


def udp_ports_free(host: str, ports: list[int]) -> bool:
    """Whether every one of `ports` binds on `host` now (all bound together, then released)."""
    try:
        _bind_all(host, ports)
    except OSError:
        return False
    return True


def free_udp_ports(host: str, n: int) -> list[int]:
    """`n` distinct UDP ports on `host` that are free now (bound together, then released).

    For the ground-station side of base port 0: the vehicles send there and the client binds
    them after the server started. Drawn at random (not seeded: which free port a run gets
    changes nothing in it) from `pickable_port_pool`, outside the OS's port-0 range; where the
    OS leaves no such pool, the OS's own port-0 choice (the race above is then possible again).
    """
    pool = pickable_port_pool()
    if pool is None:
        log.warning("the OS's port-0 range covers nearly every port: handing out port-0 ports")
        return _bind_all(host, [0] * n)  # n distinct port-0 ports
    rng = random.SystemRandom()
    for _ in range(200):
        ports = rng.sample(pool, n)
        if udp_ports_free(host, ports):
            return ports
    raise OSError(f"no {n} free UDP ports found on {host} in {pool.start}..{pool.stop - 1}")


class UdpEndpoint:
    def __init__(self, bind_addr: str, local_port: int, remote: tuple[str, int]) -> None:
        self.remote = remote
        self.local_port = local_port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self.sock.bind((bind_addr, local_port))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self.local_port = int(self.sock.getsockname()[1])  # the OS's choice when asked for port 0
        self.peers: dict[tuple[str, int], float] = {}
        self.datagrams_in = 0
        self.datagrams_out = 0
        self.frames_out = 0
        self.send_errors = 0
        self._pending: list[bytes] = []
        self._pending_bytes = 0

    def fileno(self) -> int:
        return self.sock.fileno()

    def receive(self, now_wall_s: float) -> list[bytes]:
        out: list[bytes] = []
        for _ in range(MAX_DATAGRAMS_PER_DRAIN):
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # ICMP port unreachable and the like: not fatal on UDP
                if exc.errno not in (errno.ECONNREFUSED, errno.ECONNRESET):
                    log.debug("recv error on port %d: %s", self.local_port, exc)
                continue
            self.datagrams_in += 1
            if addr != self.remote:
                self.peers[addr] = now_wall_s
            out.append(data)
        return out

    def forget_stale(self, now_wall_s: float) -> None:
        stale = [a for a, t in self.peers.items() if now_wall_s - t > PEER_TIMEOUT_WALL_S]
        for a in stale:
            del self.peers[a]

    def send(self, frame: bytes) -> None:
        """Queue one MAVLink frame; `flush` sends what is queued."""
        if self._pending_bytes + len(frame) > MTU_BYTES:
            self.flush()
        self._pending.append(frame)
        self._pending_bytes += len(frame)
        self.frames_out += 1

    def flush(self) -> None:
        if not self._pending:
            return
        data = b"".join(self._pending)
        self._pending.clear()
        self._pending_bytes = 0
        for addr in (self.remote, *self.peers):
            try:
                self.sock.sendto(data, addr)
                self.datagrams_out += 1
            except OSError:  # nobody listening, or a full buffer: UDP drops, so do we
                self.send_errors += 1

    def close(self) -> None:
        self.sock.close()
