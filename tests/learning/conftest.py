from __future__ import annotations

from pathlib import Path

import pytest
import torch

from fieldbci.mission import Mission, load_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


@pytest.fixture(scope="session", autouse=True)
def _one_thread() -> None:
    # The team shares two cores.
    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def tiny() -> Mission:
    return load_mission(MISSIONS / "tiny.yaml")


@pytest.fixture(scope="session")
def spiral5() -> Mission:
    return load_mission(MISSIONS / "spiral_5.yaml")
