"""Ports handed out for a client to bind later (base port 0's ground-station side) lie outside
the OS's port-0 range, so no socket bound to port 0 meanwhile (another test's vehicles) can
take one before MAVSDK binds it (the race behind a `BIND_ERROR` of session 17's suite run)."""

from __future__ import annotations

import socket

from fieldbci.shim.transport import ephemeral_port_range, free_udp_ports, pickable_port_pool


def test_handed_out_ports_are_free_distinct_and_never_what_a_port_0_bind_gets() -> None:
    low, high = ephemeral_port_range()
    pool = pickable_port_pool()
    assert 1024 <= low <= high <= 65535
    assert pool.stop <= low or pool.start > high, (pool, low, high)
    assert len(pool) >= 2000
    ports = free_udp_ports("127.0.0.1", 10)
    assert len(set(ports)) == 10 and all(p in pool for p in ports), ports
    socks = []
    try:
        for p in ports:  # all free at once
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind(("127.0.0.1", p))
        for _ in range(200):  # what other sockets get meanwhile: never a port of the pool
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind(("127.0.0.1", 0))
            assert s.getsockname()[1] not in pool
    finally:
        for s in socks:
            s.close()
