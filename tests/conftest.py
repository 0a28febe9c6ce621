from __future__ import annotations

import random
import socket
from collections.abc import Callable
from pathlib import Path

import pytest

from fieldbci.shim.transport import LOCAL_PORT_OFFSET, pickable_port_pool

REPO = Path(__file__).resolve().parent.parent
MISSIONS = REPO / "missions"
MAX_VEHICLES = 10  # more than any shipped mission flies


@pytest.fixture(scope="session")
def missions_dir() -> Path:
    return MISSIONS


def free_base_port(n_vehicles: int = MAX_VEHICLES, host: str = "127.0.0.1") -> int:
    """A base port P whose vehicle ports (P + k, P + 40 + k for k < n_vehicles) are all free now.

    For the places that need a base before anything starts (a subprocess given `--base-port`,
    a ground station that listens first); everything else passes base port 0 and lets the
    server take what the OS gives. P is drawn at random from outside the OS's port-0 range
    (`pickable_port_pool`: no other socket's port-0 bind can take one of these ports before the
    subprocess binds it; parallel workers draw independently), and every port of the range is
    then bound at once to check it. They are released on return, as with any "free port" helper.
    """
    pool = pickable_port_pool()
    rng = random.SystemRandom()
    for _ in range(200):
        base = rng.randrange(pool.start, pool.stop - LOCAL_PORT_OFFSET - n_vehicles)
        ports = [*range(base, base + n_vehicles), *range(base + LOCAL_PORT_OFFSET, base + LOCAL_PORT_OFFSET + n_vehicles)]
        if ports[-1] > 65535:
            continue
        socks: list[socket.socket] = []
        try:
            for port in ports:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, port))
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
        return base
    raise RuntimeError("no free range of UDP ports found")


@pytest.fixture
def base_port_factory() -> Callable[[], int]:
    """`base_port_factory()`: a fresh free base port each call (see `free_base_port`)."""
    return free_base_port


@pytest.fixture
def base_port() -> int:
    """A free base port for one server or trial (see `free_base_port`)."""
    return free_base_port()


# The slowest modules first (module totals of session 17's suite, slowest first): the suite is
# spread over xdist workers that take the next module as they come free, so a long module
# started last would keep one worker busy while the others idle. Order within a module, and
# every other module's place, are kept.
SLOW_FIRST = (
    "tests/campaign/test_executors.py",
    "tests/learning/test_bci.py",
    "tests/trial/test_shipped_gap.py",
    "tests/learning/test_adversary.py",
    "tests/learning/test_shipped_family_policies.py",
    "tests/trial/test_sitl_faults.py",
    "tests/bench/test_learning_eval.py",
    "tests/scoring/test_sim_flight.py",
    "tests/trial/test_keep_clear.py",
    "tests/headless/test_headless_faults.py",
    "tests/trial/test_lockstep_trial.py",
    "tests/campaign/test_kill_resume.py",
    "tests/campaign/test_failures.py",
    "tests/learning/test_shipped_policies.py",
    "tests/bench/test_benches.py",
    "tests/headless/test_sim_batch.py",
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    rank = {path: i for i, path in enumerate(SLOW_FIRST)}
    root = Path(str(config.rootpath))

    def key(item: pytest.Item) -> int:
        rel = Path(str(item.path)).relative_to(root).as_posix()
        return rank.get(rel, len(SLOW_FIRST))

    items.sort(key=key)  # stable: the rest keep pytest's order
