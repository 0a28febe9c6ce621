"""Ports handed out for a client to bind later (base port 0's ground-station side) lie outside
the OS's port-0 range, so no socket bound to port 0 meanwhile (another test's vehicles) can
take one before MAVSDK binds it (the race behind a `BIND_ERROR` of session 17's suite run)."""

from __future__ import annotations

import socket

import pytest

from fieldbci.shim.transport import ephemeral_port_range, free_udp_ports, pickable_port_pool


def test_handed_out_ports_are_free_distinct_and_never_what_a_port_0_bind_gets() -> None:
    low, high = ephemeral_port_range()
    pool = pickable_port_pool()
    assert 1024 <= low <= high <= 65535
    ports = free_udp_ports("127.0.0.1", 10)
    assert len(set(ports)) == 10, ports
    if pool is None:  # an OS whose port-0 range leaves under 2000 ports on either side
        assert min(low - 1024, 65535 - high) < 2000, (low, high)
        return
    assert pool.stop <= low or pool.start > high, (pool, low, high)
    assert len(pool) >= 2000 and all(p in pool for p in ports), (pool, ports)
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


def test_the_pool_is_the_larger_side_of_the_port_0_range_or_none(monkeypatch: pytest.MonkeyPatch) -> None:
    from fieldbci.shim import transport

    for (low, high), want in (((32768, 60999), range(10000, 32768)),  # Linux's default
                              ((1024, 60999), range(61000, 65536)),  # tuned low: above it
                              ((10500, 65000), range(1024, 10500)),  # tuned high: below it, from 1024
                              ((1024, 65535), None),  # nearly every port: port 0 after all
                              ((1024, 65000), None)):  # 535 ports above: too few
        monkeypatch.setattr(transport, "ephemeral_port_range", lambda lo=low, hi=high: (lo, hi))
        assert transport.pickable_port_pool() == want, (low, high)
    ports = transport.free_udp_ports("127.0.0.1", 3)  # still 3 free ports, the OS's
    assert len(set(ports)) == 3 and all(low <= p <= 65535 for p in ports)
