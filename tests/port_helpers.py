"""A free base port for a trial or server started with an explicit `--base-port` (shared by
tests/conftest.py's fixtures and the tests that need the number itself)."""

from __future__ import annotations

import random
import socket

from fieldbci.shim.transport import LOCAL_PORT_OFFSET, pickable_port_pool, udp_ports_free

MAX_VEHICLES = 10  # more than any shipped mission flies


def free_base_port(n_vehicles: int = MAX_VEHICLES, host: str = "127.0.0.1") -> int:
    """A base port P whose vehicle ports (P + k, P + 40 + k for k < n_vehicles) are all free now.

    For the places that need a base before anything starts (a subprocess given `--base-port`,
    a ground station that listens first); everything else passes base port 0 and lets the
    server choose (`fieldbci.shim.transport.free_udp_ports`). P is drawn at random from outside the OS's port-0 range
    (`pickable_port_pool`: no other socket's port-0 bind can take one of these ports before the
    subprocess binds it; parallel workers draw independently), and every port of the range is
    then bound at once to check it. They are released on return, as with any "free port" helper.
    """
    pool = pickable_port_pool()
    rng = random.SystemRandom()
    for _ in range(200):
        if pool is None:  # an OS with no room outside its port-0 range: the OS's choice
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
                probe.bind((host, 0))
                base = int(probe.getsockname()[1])
        else:
            base = rng.randrange(pool.start, pool.stop - LOCAL_PORT_OFFSET - n_vehicles)
        ports = [*range(base, base + n_vehicles), *range(base + LOCAL_PORT_OFFSET, base + LOCAL_PORT_OFFSET + n_vehicles)]
        if ports[-1] > 65535:
            continue
        if udp_ports_free(host, ports):
            return base
    raise RuntimeError("no free range of UDP ports found")
