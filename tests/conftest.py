from __future__ import annotations

import os

# One torch (OpenMP) thread per test process, set before anything imports torch; subprocesses
# inherit it. The suite runs three workers on two cores beside trial subprocesses: a torch op
# split over two OpenMP threads then waits for a core for its second thread, and the waiting
# thread spins. Measured under that load (session 18, 5 MAGAIL iterations on tiny): 79.5 CPU s
# with two threads, 10.7 with one. The project's own run paths (fly, eval, campaigns, train)
# set one thread themselves; this covers the trainers and policies that the tests call in-process.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

from collections.abc import Callable
from pathlib import Path

import pytest
from port_helpers import free_base_port  # tests/port_helpers.py

REPO = Path(__file__).resolve().parent.parent
MISSIONS = REPO / "missions"


@pytest.fixture(scope="session")
def missions_dir() -> Path:
    return MISSIONS


@pytest.fixture
def base_port_factory() -> Callable[[], int]:
    """`base_port_factory()`: a fresh free base port each call (see `free_base_port`)."""
    return free_base_port


@pytest.fixture
def base_port() -> int:
    """A free base port for one server or trial (see `free_base_port`)."""
    return free_base_port()


# The slowest modules first (module totals of session 17's suite, slowest first). Under
# `--dist loadgroup` each test not in an xdist_group is its own unit, handed out in collection
# order to whichever worker is free, so a long test collected last would keep one worker busy
# while the others idle (the grouped modules' units are handed out first anyway: xdist orders
# units by size). Order within a module, and every other module's place, are kept.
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
        try:
            rel = Path(str(item.path)).relative_to(root).as_posix()
        except ValueError:  # collected from outside the repository: keep its place
            return len(SLOW_FIRST)
        return rank.get(rel, len(SLOW_FIRST))

    items.sort(key=key)  # stable: the rest keep pytest's order
